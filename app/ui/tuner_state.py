"""The tuner's settings without any GUI: reflex parameters, initial state and objective vs. the
preset they came from, the Optimise tab's form, and the objectives a user can pick.

Every setter validates (app.ui.validation) and raises InputError, changing nothing, if refused.
Not thread-safe on its own: TunerApp calls it under its lock.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from reflexcore import pathway
from reflexcore.names import COORDS, TRANSLATIONAL
from reflexcore.pathway import PARAM_INDEX, PARAM_NAMES, PARAMS, TARGETS, fmt_number, short_repr
from reflexcore.objective import TABLE3
from reflexcore.physics import LEGACY, LIMITS, Physics, PhysicsError
from reflexcore.preset import Objective, Preset, PresetError, dumps_preset, loads_preset
from reflexcore.simulator import DEFAULT_TIMESTEP

from .push import Push
from .validation import (MAX_PRESET_BYTES, InputError, check_choice, check_int, check_number, check_param,
                         check_position, check_velocity)

# --- objectives of the paper's Table 3 ------------------------------------------------------------

OWN_OBJECTIVE = "Preset's own"
# the paper's Table 3 rows (reflexcore.objective.TABLE3) under the names the page shows
TABLE3_LABELS = {"Walk Fwd": "walk_fwd", "Walk Bkw": "walk_bkw", "Hop Fwd": "hop_fwd", "Hop Bkw": "hop_bkw",
                 "Run": "run"}
OBJECTIVE_CHOICES: tuple[str, ...] = (OWN_OBJECTIVE, *TABLE3_LABELS)
# the time steps the tuner simulates at (s): the default (the rows' step), and two finer ones where a gait of the physics also
# lasts (docs/results.md, "Time steps"; the fine-step hop of "Hops at the finer time steps" needs 0.5 ms)
TIMESTEP_CHOICES = {"1 ms": DEFAULT_TIMESTEP, "0.5 ms": DEFAULT_TIMESTEP / 2, "0.25 ms": DEFAULT_TIMESTEP / 4}
# how the joint limits are integrated: every choice reflexcore.physics.Physics.limits knows (the same equations;
# 'implicit', solved with the Hunt-Crossley contact, is where hop_bkw hops at 1 ms)
LIMITS_CHOICES: tuple[str, ...] = LIMITS


def objective_for_choice(choice: str, own: Objective, t_max: float | None = None) -> Objective:
    """The Objective of a Table 3 row (or the preset's own), with t_max replaced when given."""
    check_choice(choice, OBJECTIVE_CHOICES, "objective")
    t = own.t_max if t_max is None else t_max
    base = own if choice == OWN_OBJECTIVE else TABLE3[TABLE3_LABELS[choice]]
    return dataclasses.replace(base, t_max=t)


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
    physics: Physics = LEGACY  # contact, activation dynamics and start the preset was found on
    timestep: float = DEFAULT_TIMESTEP  # s


@dataclass
class Diff:
    """Where the current settings differ from the loaded preset."""
    params: list[str] = field(default_factory=list)
    positions: list[str] = field(default_factory=list)
    velocities: list[str] = field(default_factory=list)
    objective: list[str] = field(default_factory=list)
    physics: list[str] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.params or self.positions or self.velocities or self.objective or self.physics)

    def text(self) -> str:
        parts = []
        if self.params:
            parts.append(f"{len(self.params)} parameter{'s' if len(self.params) != 1 else ''}")
        if self.positions or self.velocities:
            parts.append(f"{len(self.positions) + len(self.velocities)} initial value"
                         f"{'s' if len(self.positions) + len(self.velocities) != 1 else ''}")
        if self.objective:
            parts.append(f"objective ({', '.join(self.objective)})")
        if self.physics:
            parts.append(f"physics ({', '.join(self.physics)})")
        return ", ".join(parts)


@dataclass(frozen=True)
class Settings:
    """What undo and redo restore."""
    params: np.ndarray
    positions: dict
    velocities: dict
    objective: Objective
    limits: str  # Physics.limits


COALESCE_S = 1.0  # s: edits of one field closer than this are one undo step
MAX_UNDO = 200


class TunerState:
    """Current reflex parameters, initial state and objective, and the preset they started from.

    `generation` increases on every change that restarts the simulation; a rollout computed for an
    older generation is stale.
    """

    def __init__(self, preset: Preset):
        self.generation = 0
        self.v_tgt_memory = 1.2  # m/s: v_tgt offered when sv is set to 0
        self.timestep = DEFAULT_TIMESTEP  # s: kept across presets (none records one), not in undo or the diff
        self._load(preset)

    # -- loading / export --
    def _load(self, preset: Preset) -> None:
        self.preset = preset
        self.name = preset.name
        self.params = np.array(preset.params, float)
        self.positions = dict(preset.init_positions)
        self.velocities = dict(preset.init_velocities)
        self.objective = preset.objective
        self.limits = preset.physics.limits  # the one physics field the page edits (LIMITS_CHOICES)
        self.push: Push | None = None
        self.undo_stack: list[Settings] = []
        self.redo_stack: list[Settings] = []
        self._last_edit: tuple[str, float] | None = None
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
        d = self.diff()
        new_name = name or self.name
        if d:
            # provenance: what was changed, and a description that no longer claims the source's results
            meta["tuned_from"] = self.preset.name
            meta["changed"] = d.params + [f"initial.{c}" for c in d.positions] + \
                [f"initial_velocity.{c}" for c in d.velocities] + [f"objective.{k}" for k in d.objective] + \
                [f"physics.{k}" for k in d.physics]
            if description is None:
                description = f"{new_name}: tuned in the browser from {self.preset.name} ({d.text()} changed)"
        try:
            # replace: fields of the preset this page does not edit (e.g. its contact) are kept
            return dataclasses.replace(
                self.preset, name=new_name,
                description=self.preset.description if description is None else description,
                params=self.params.copy(), init_positions=dict(self.positions),
                init_velocities=dict(self.velocities), objective=self.objective, physics=self.physics(), meta=meta)
        except PresetError as e:
            raise InputError(str(e)) from None

    def export_text(self, name: str | None = None) -> str:
        """TOML text of the current settings (loads back to the same values exactly)."""
        return dumps_preset(self.current_preset(name))

    # -- undo / redo --
    def _settings(self) -> Settings:
        return Settings(self.params.copy(), dict(self.positions), dict(self.velocities), self.objective, self.limits)

    def _remember(self, what: str) -> None:
        """Keep the settings before an edit for undo; edits of one field in a row (a slider drag)
        within COALESCE_S share one undo step."""
        now = time.monotonic()
        last, self._last_edit = self._last_edit, (what, now)
        if last is not None and last[0] == what and now - last[1] < COALESCE_S and self.undo_stack:
            return
        self.undo_stack.append(self._settings())
        del self.undo_stack[:-MAX_UNDO]
        self.redo_stack.clear()

    def _restore(self, st: Settings) -> None:
        self.params = st.params.copy()
        self.positions = dict(st.positions)
        self.velocities = dict(st.velocities)
        self.objective = st.objective
        self.limits = st.limits
        self._last_edit = None
        self.generation += 1

    def undo(self) -> None:
        """Back to the settings before the last edit; InputError if there is none."""
        if not self.undo_stack:
            raise InputError("nothing to undo")
        self.redo_stack.append(self._settings())
        self._restore(self.undo_stack.pop())

    def redo(self) -> None:
        if not self.redo_stack:
            raise InputError("nothing to redo")
        self.undo_stack.append(self._settings())
        self._restore(self.redo_stack.pop())

    # -- edits --
    def set_objective(self, field_name: Any, value: Any) -> bool:
        """Validate and set one field of the objective (w_vel, w_act, sv, v_tgt, t_max), checked as a
        preset file's [objective]; sv = +-1 drops v_tgt, sv = 0 needs one. True if it changed."""
        fields = ("w_vel", "w_act", "sv", "v_tgt", "t_max")
        f = check_choice(field_name, fields, "objective field")
        o = self.objective
        if f == "sv":
            sv = check_int(int(check_choice(value, ("-1", "0", "1"), "objective.sv"))
                           if isinstance(value, str) else value, -1, 1, "objective.sv")
            new = dict(sv=sv, v_tgt=(o.v_tgt if o.v_tgt is not None else self.v_tgt_memory) if sv == 0 else None)
        elif f == "v_tgt":
            v = check_number(value, -10.0, 10.0, "objective.v_tgt", "m/s")
            if o.sv != 0:
                raise InputError(f"objective.v_tgt applies only with sv = 0 (now sv = {o.sv})")
            new = dict(v_tgt=v)
        elif f == "t_max":
            new = dict(t_max=check_number(value, 0.0, 600.0, "objective.t_max", "s", lo_open=True))
        else:
            new = {f: check_number(value, 0.0, 1e9, f"objective.{f}")}
        try:
            obj = dataclasses.replace(o, **new)
        except PresetError as e:
            raise InputError(str(e)) from None
        if obj == o:
            return False
        if obj.v_tgt is not None:
            self.v_tgt_memory = obj.v_tgt
        self._remember(f"objective.{f}")
        self.objective = obj
        self.generation += 1
        return True

    def set_param(self, name: Any, value: Any) -> bool:
        """Validate and set one reflex parameter; True if it changed (the simulation restarts)."""
        v = check_param(name, value)
        i = PARAM_INDEX[name]
        if self.params[i] == v:
            return False
        self._remember(name)
        self.params[i] = v
        self.generation += 1
        return True

    def set_params(self, x: Any) -> None:
        """Set all 71 parameters at once (e.g. an optimiser's best); InputError if any is refused."""
        try:
            a = pathway.validate_vector(x)
        except (pathway.ParameterError, ValueError, TypeError) as e:
            raise InputError(str(e)) from None
        self._remember("params")
        self.params = np.array(a, float)
        self.generation += 1

    def set_position(self, coord: Any, value: Any) -> bool:
        """Validate and set one initial position (deg, m for pelvis_tx/ty); True if changed."""
        v = check_position(coord, value)
        if self.positions[coord] == v:
            return False
        self._remember(f"position.{coord}")
        self.positions[coord] = v
        self.generation += 1
        return True

    def set_velocity(self, coord: Any, value: Any) -> bool:
        """Validate and set one initial velocity (deg/s, m/s for pelvis_tx/ty); True if changed."""
        v = check_velocity(coord, value)
        if self.velocities[coord] == v:
            return False
        self._remember(f"velocity.{coord}")
        self.velocities[coord] = v
        self.generation += 1
        return True

    def reset_target(self, target: Any) -> list[str]:
        """Reset the parameters of one target muscle (c, kL, kF of every source) to the preset's;
        returns their names."""
        t = check_choice(target, TARGETS, "muscle")
        names = target_params(t)
        self._remember(f"reset.{t}")
        for n in names:
            i = PARAM_INDEX[n]
            self.params[i] = self.preset.params[i]
        self.generation += 1
        return names

    def reset_all(self, preset: Preset | None = None) -> None:
        """Back to the loaded preset (or to `preset`, e.g. the same preset read again from its file):
        parameters, initial state and objective. Undoable: the settings before are one undo step."""
        self._remember("reset")
        undo = self.undo_stack
        self._load(self.preset if preset is None else preset)
        self.undo_stack = undo

    def set_push(self, push: Push | None) -> None:
        """Apply `push` to the run (None: no push); the simulation restarts."""
        self.push = push
        self.generation += 1

    def restart(self) -> None:
        """Restart the simulation without changing settings (new generation)."""
        self.generation += 1

    def set_timestep(self, choice: Any) -> bool:
        """Simulate at one of TIMESTEP_CHOICES (its label); True if that changed the step."""
        dt = TIMESTEP_CHOICES[check_choice(choice, tuple(TIMESTEP_CHOICES), "time step")]
        if dt == self.timestep:
            return False
        self.timestep = dt
        self.generation += 1
        return True

    def timestep_label(self) -> str:
        return next(k for k, v in TIMESTEP_CHOICES.items() if v == self.timestep)

    def set_limits(self, choice: Any) -> bool:
        """Integrate the joint limits 'explicit' or 'implicit' (LIMITS_CHOICES; implicit needs the preset's
        contact to be Hunt-Crossley); True if that changed them. Undoable, and exported with the preset."""
        lim = check_choice(choice, LIMITS_CHOICES, "physics.limits")
        if lim == self.limits:
            return False
        try:  # Physics itself says which contact a choice needs
            dataclasses.replace(self.preset.physics, limits=lim)
        except PhysicsError:
            raise InputError(f"physics.limits = '{lim}' needs the Hunt-Crossley contact; {self.preset.name} runs on "
                             f"contact = '{self.preset.physics.contact}' (allowed: {self.preset.physics.limits})") from None
        self._remember("physics.limits")
        self.limits = lim
        self.generation += 1
        return True

    def physics(self) -> Physics:
        """The physics the page simulates: the preset's, with the page's choice of limits."""
        return dataclasses.replace(self.preset.physics, limits=self.limits)

    # -- queries --
    def diff(self) -> Diff:
        p = self.preset
        return Diff(
            params=[n for n, a, b in zip(PARAM_NAMES, self.params, p.params) if a != b],
            positions=[c for c in COORDS if self.positions[c] != p.init_positions[c]],
            velocities=[c for c in COORDS if self.velocities[c] != p.init_velocities[c]],
            objective=sorted(k for k in set(self.objective.to_dict()) | set(p.objective.to_dict())
                             if self.objective.to_dict().get(k) != p.objective.to_dict().get(k)),
            physics=["limits"] if self.limits != p.physics.limits else [],
        )

    @property
    def dirty(self) -> bool:
        return bool(self.diff())

    def changes_markdown(self) -> str:
        """The settings that differ from the preset, with both values (a table)."""
        d = self.diff()
        if not d:
            return ""
        p = self.preset
        rows = [(n, fmt_number(float(p.params[PARAM_INDEX[n]])), fmt_number(self.value(n))) for n in d.params]
        rows += [(f"initial {c}", fmt_number(p.init_positions[c]), fmt_number(self.positions[c])) for c in d.positions]
        rows += [(f"initial velocity {c}", fmt_number(p.init_velocities[c]), fmt_number(self.velocities[c]))
                 for c in d.velocities]
        po, so = p.objective.to_dict(), self.objective.to_dict()
        rows += [(f"objective.{k}", fmt_number(po[k]) if k in po else "–", fmt_number(so[k]) if k in so else "–")
                 for k in d.objective]
        rows += [("physics.limits", p.physics.limits, self.limits) for _ in d.physics]
        return "| changed | preset | now |\n|---|---|---|\n" + "\n".join(f"| {a} | {b} | {c} |" for a, b, c in rows)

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
        return Snapshot(self.generation, self.params.copy(), q, qd, self.objective, self.push, self.physics(),
                        self.timestep)

    def value(self, name: str) -> float:
        return float(self.params[PARAM_INDEX[name]])


def target_params(target: str) -> list[str]:
    """Names of the parameters of one target muscle, in vector order (c first)."""
    return [p.name for p in PARAMS if p.target == target]


def param_label(name: str) -> str:
    """Slider label of a parameter: its exact name (as in preset files), unique on the page."""
    return name


