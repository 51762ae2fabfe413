"""The tuner's settings without any GUI: reflex parameters, initial state and objective vs. the
preset they came from, the Optimise tab's form, and the objectives a user can pick.

Every setter validates (app.ui.validation) and raises InputError, changing nothing, if refused.
Not thread-safe on its own: TunerApp calls it under its lock.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from reflexcore import pathway
from reflexcore.names import COORDS, TRANSLATIONAL
from reflexcore.pathway import PARAM_INDEX, PARAM_NAMES, PARAMS, TARGETS
from reflexcore.preset import Objective, Preset, PresetError, dumps_preset, loads_preset

from .push import Push
from .validation import (MAX_PRESET_BYTES, InputError, check_choice, check_int, check_number, check_param,
                         check_position, check_velocity, short_repr)

# --- objectives of the paper's Table 3 ------------------------------------------------------------

OWN_OBJECTIVE = "Preset's own"
TABLE3: dict[str, dict] = {
    "Walk Fwd": dict(w_vel=100.0, v_tgt=1.2, sv=0, w_act=1000.0),
    "Walk Bkw": dict(w_vel=100.0, v_tgt=-1.2, sv=0, w_act=1000.0),
    "Hop Fwd": dict(w_vel=100.0, v_tgt=None, sv=1, w_act=0.0),
    "Hop Bkw": dict(w_vel=100.0, v_tgt=None, sv=-1, w_act=0.0),
    "Run": dict(w_vel=100.0, v_tgt=None, sv=1, w_act=0.0),
}
OBJECTIVE_CHOICES: tuple[str, ...] = (OWN_OBJECTIVE, *TABLE3)


def objective_for_choice(choice: str, own: Objective, t_max: float | None = None) -> Objective:
    """The Objective of a Table 3 row (or the preset's own), with t_max replaced when given."""
    check_choice(choice, OBJECTIVE_CHOICES, "objective")
    t = own.t_max if t_max is None else t_max
    if choice == OWN_OBJECTIVE:
        return dataclasses.replace(own, t_max=t)
    return Objective(t_max=t, **TABLE3[choice])


@dataclass
class OptimizeForm:
    """Validated settings of the Optimise tab (duration = simulated s per candidate)."""
    objective: str = OWN_OBJECTIVE
    generations: int = 100
    popsize: int = 16
    sigma: float = 0.2
    seed: int = 1
    duration: float = 10.0

    LIMITS = {"generations": (1, 100_000), "popsize": (2, 512), "seed": (0, 2**31 - 1)}

    def set(self, field_name: str, value: Any) -> Any:
        """Validate and assign one field; InputError (nothing changes) if the value is refused."""
        v = self.check(field_name, value)
        setattr(self, field_name, v)
        return v

    @classmethod
    def check(cls, field_name: Any, value: Any) -> Any:
        """The accepted value of one field (InputError naming the field and range if refused)."""
        if not isinstance(field_name, str):
            raise InputError(f"unknown optimisation setting {short_repr(field_name)}")
        if field_name == "objective":
            v = check_choice(value, OBJECTIVE_CHOICES, "objective")
        elif field_name in cls.LIMITS:
            lo, hi = cls.LIMITS[field_name]
            v = check_int(value, lo, hi, field_name)
        elif field_name == "sigma":
            v = check_number(value, 0.0, 2.0, "sigma", lo_open=True)
        elif field_name == "duration":
            v = check_number(value, 0.0, 600.0, "duration", "s", lo_open=True)
        else:
            raise InputError(f"unknown optimisation setting {short_repr(field_name)}")
        return v


# --- settings vs. preset ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Snapshot:
    """Everything one simulation needs, copied out of TunerState (SI units)."""
    generation: int
    params: np.ndarray       # (71,)
    coords: np.ndarray       # (9,) rad / m
    velocities: np.ndarray   # (9,) rad/s / m/s
    objective: Objective
    push: Push | None = None  # a push applied during the run (app.ui.push)


@dataclass
class Diff:
    """Where the current settings differ from the loaded preset."""
    params: list[str] = field(default_factory=list)
    positions: list[str] = field(default_factory=list)
    velocities: list[str] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.params or self.positions or self.velocities)

    def text(self) -> str:
        parts = []
        if self.params:
            parts.append(f"{len(self.params)} parameter{'s' if len(self.params) != 1 else ''}")
        if self.positions or self.velocities:
            parts.append(f"{len(self.positions) + len(self.velocities)} initial value"
                         f"{'s' if len(self.positions) + len(self.velocities) != 1 else ''}")
        return ", ".join(parts)


class TunerState:
    """Current reflex parameters, initial state and objective, and the preset they started from.

    `generation` increases on every change that restarts the simulation; a rollout computed for an
    older generation is stale.
    """

    def __init__(self, preset: Preset):
        self.generation = 0
        self._load(preset)

    # -- loading / export --
    def _load(self, preset: Preset) -> None:
        self.preset = preset
        self.name = preset.name
        self.params = np.array(preset.params, float)
        self.positions = dict(preset.init_positions)
        self.velocities = dict(preset.init_velocities)
        self.objective = preset.objective
        self.push: Push | None = None
        self.generation += 1

    def load(self, preset: Preset) -> None:
        """Make `preset` the reference and copy its params, initial state and objective."""
        self._load(preset)

    def import_text(self, text: Any, source: str = "upload") -> Preset:
        """Parse preset TOML text (bytes or str) validated like the CLI and load it; InputError with
        the PresetError message if refused (nothing changes then)."""
        preset = self.parse_text(text, source)
        self.load(preset)
        return preset

    @staticmethod
    def parse_text(text: Any, source: str = "upload") -> Preset:
        """The Preset in TOML text (bytes or str), validated like the CLI; InputError naming the
        field if refused. Loads nothing."""
        if isinstance(text, (bytes, bytearray)):
            if len(text) > MAX_PRESET_BYTES:
                raise InputError(f"{source}: file too large ({len(text)} bytes > {MAX_PRESET_BYTES})")
            try:
                text = bytes(text).decode("utf-8")
            except UnicodeDecodeError as e:
                raise InputError(f"{source}: not UTF-8 text ({e})") from None
        if not isinstance(text, str):
            raise InputError(f"{source}: expected text, got {type(text).__name__}")
        if len(text) > MAX_PRESET_BYTES:
            raise InputError(f"{source}: file too large")
        try:
            preset = loads_preset(text, source=source)
        except PresetError as e:
            raise InputError(" ".join(str(e).split())) from None
        except (RecursionError, ValueError, TypeError) as e:  # a parser gap: still a one-line refusal
            raise InputError(f"{source}: not a valid preset ({type(e).__name__}: {short_repr(str(e), 200)})") from None
        return preset

    def current_preset(self, name: str | None = None, description: str | None = None) -> Preset:
        """The current settings as a Preset (validated by Preset itself)."""
        meta = dict(self.preset.meta)
        if self.diff():
            meta["tuned_from"] = self.preset.name
        try:
            return Preset(name=name or self.name,
                          description=self.preset.description if description is None else description,
                          params=self.params.copy(), init_positions=dict(self.positions),
                          init_velocities=dict(self.velocities), objective=self.objective, meta=meta)
        except PresetError as e:
            raise InputError(str(e)) from None

    def export_text(self, name: str | None = None) -> str:
        """TOML text of the current settings (loads back to the same values exactly)."""
        return dumps_preset(self.current_preset(name))

    # -- edits --
    def set_param(self, name: Any, value: Any) -> bool:
        """Validate and set one reflex parameter; True if it changed (the simulation restarts)."""
        v = check_param(name, value)
        i = PARAM_INDEX[name]
        if self.params[i] == v:
            return False
        self.params[i] = v
        self.generation += 1
        return True

    def set_params(self, x: Any) -> None:
        """Set all 71 parameters at once (e.g. an optimiser's best); InputError if any is refused."""
        try:
            a = pathway.validate_vector(x)
        except (pathway.ParameterError, ValueError, TypeError) as e:
            raise InputError(str(e)) from None
        self.params = np.array(a, float)
        self.generation += 1

    def set_position(self, coord: Any, value: Any) -> bool:
        """Validate and set one initial position (deg, m for pelvis_tx/ty); True if changed."""
        v = check_position(coord, value)
        if self.positions[coord] == v:
            return False
        self.positions[coord] = v
        self.generation += 1
        return True

    def set_velocity(self, coord: Any, value: Any) -> bool:
        """Validate and set one initial velocity (deg/s, m/s for pelvis_tx/ty); True if changed."""
        v = check_velocity(coord, value)
        if self.velocities[coord] == v:
            return False
        self.velocities[coord] = v
        self.generation += 1
        return True

    def reset_target(self, target: Any) -> list[str]:
        """Reset the parameters of one target muscle (c, kL, kF of every source) to the preset's;
        returns their names."""
        t = check_choice(target, TARGETS, "muscle")
        names = target_params(t)
        for n in names:
            i = PARAM_INDEX[n]
            self.params[i] = self.preset.params[i]
        self.generation += 1
        return names

    def reset_all(self) -> None:
        """Back to the loaded preset: parameters, initial state and objective."""
        self._load(self.preset)

    def set_push(self, push: Push | None) -> None:
        """Apply `push` to the run (None: no push); the simulation restarts."""
        self.push = push
        self.generation += 1

    def restart(self) -> None:
        """Restart the simulation without changing settings (new generation)."""
        self.generation += 1

    # -- queries --
    def diff(self) -> Diff:
        p = self.preset
        return Diff(
            params=[n for n, a, b in zip(PARAM_NAMES, self.params, p.params) if a != b],
            positions=[c for c in COORDS if self.positions[c] != p.init_positions[c]],
            velocities=[c for c in COORDS if self.velocities[c] != p.init_velocities[c]],
        )

    @property
    def dirty(self) -> bool:
        return bool(self.diff())

    def dirty_text(self) -> str:
        """Marker text: whether the settings still equal the loaded preset."""
        d = self.diff()
        if not d:
            return f"✓ matches preset **{self.preset.name}**"
        return f"● modified from **{self.preset.name}** ({d.text()})"

    def snapshot(self) -> Snapshot:
        q = np.array([v if c in TRANSLATIONAL else math.radians(v) for c, v in
                      ((c, self.positions[c]) for c in COORDS)])
        qd = np.array([v if c in TRANSLATIONAL else math.radians(v) for c, v in
                       ((c, self.velocities[c]) for c in COORDS)])
        return Snapshot(self.generation, self.params.copy(), q, qd, self.objective, self.push)

    def value(self, name: str) -> float:
        return float(self.params[PARAM_INDEX[name]])


def target_params(target: str) -> list[str]:
    """Names of the parameters of one target muscle, in vector order (c first)."""
    return [p.name for p in PARAMS if p.target == target]


def param_label(name: str) -> str:
    """Slider label of a parameter: its exact name (as in preset files), unique on the page."""
    return name


