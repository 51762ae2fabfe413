"""The tuner's state without any GUI: current settings vs. the loaded preset, validation of every
browser value, playback clock, and the text that summarises a simulated run.

Everything a browser sends goes through one of the `check_*`/`TunerState.set_*` functions here;
they raise InputError (a ValueError) with a message fit for a notification and change nothing.
"""
from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from reflexcore import pathway
from reflexcore.names import COORDS, TRANSLATIONAL
from reflexcore.pathway import PARAM_INDEX, PARAM_NAMES, PARAMS, TARGETS, fmt_number
from reflexcore.preset import Objective, Preset, PresetError, dumps_preset, loads_preset

from .validation import (MAX_PRESET_BYTES, SPEED_RANGE, InputError, check_choice, check_int,  # noqa: F401
                         check_number, check_param, check_position, check_speed, check_velocity, position_range,
                         short_repr, velocity_range)

PREVIEW_HORIZON = 10.0   # s: simulated seconds summarised right after a change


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


# --- run summary ------------------------------------------------------------------------------------

VERBS = {"walk": "walks", "run": "runs", "hop": "hops"}


@dataclass
class RunSummary:
    """What one simulated run did, in numbers and words (horizon: simulated seconds asked for)."""
    horizon: float
    status: str             # 'done' | 'fell' | 'diverged'
    t_end: float            # s simulated
    distance: float         # m (objective's d)
    J: float
    j_vel: float
    j_act: float
    gait: dict | None = None  # reflexcore.gait GaitSummary.to_dict(), None if unavailable
    text: str = ""

    @property
    def gait_class(self) -> str:
        if self.status in ("fell", "diverged"):
            return "fall"
        return (self.gait or {}).get("gait_class") or "?"


def describe(status: str, t_end: float, gait: Mapping | None, J: float | None = None) -> str:
    """One line in words: 'falls at t = 3.20 s', 'walks at 1.18 m/s (walk)', then J."""
    if status == "fell":
        s = f"falls at t = {t_end:.2f} s"
    elif status == "diverged":
        s = f"simulation diverged at t = {t_end:.2f} s"
    else:
        g = gait or {}
        cls = g.get("gait_class") or "?"
        v = g.get("mean_velocity")
        vs = f"{v:.2f} m/s" if isinstance(v, (int, float)) and math.isfinite(v) else "? m/s"
        if cls in VERBS:
            s = f"{VERBS[cls]} at {vs}"
        elif cls == "stand":
            s = f"stands ({vs})"
        elif cls == "irregular":
            s = f"moves irregularly at {vs}"
        else:
            s = f"survives {t_end:.1f} s ({vs})"
        s += f" · {cls}"
    if J is not None and math.isfinite(J):
        s += f" · J = {J:.4g}"
    return s


def summarise(rollout, objective: Objective, horizon: float) -> RunSummary:
    """RunSummary of a finished rollout scored with `objective` (its t_max should equal the horizon
    simulated, so that the effort window matches the kernel's); gait via reflexcore.gait if present."""
    from reflexcore.objective import cost_terms

    j, jv, ja = cost_terms(rollout.distance, rollout.t_sim, rollout.effort, objective)
    gait = None
    if rollout.status not in ("fell", "diverged") and len(rollout.time) >= 2:
        try:
            from reflexcore import gait as gait_mod
            g = gait_mod.analyze(rollout.time, rollout.coords, rollout.grf, rollout.com, rollout.body_weight,
                                 rollout.fell)
            gait = g.to_dict()
        except Exception as e:  # noqa: BLE001 - a summary must never take the server down
            gait = {"gait_class": "?", "error": str(e)}
    text = describe(rollout.status, rollout.t_sim, gait, float(j))
    return RunSummary(horizon=horizon, status=rollout.status, t_end=float(rollout.t_sim),
                      distance=float(rollout.distance), J=float(j), j_vel=float(jv), j_act=float(ja),
                      gait=gait, text=text)


# --- settings vs. preset ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Snapshot:
    """Everything one simulation needs, copied out of TunerState under its lock (SI units)."""
    generation: int
    params: np.ndarray       # (71,)
    coords: np.ndarray       # (9,) rad / m
    velocities: np.ndarray   # (9,) rad/s / m/s
    objective: Objective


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

    Thread-safe: every method takes the state's lock. `generation` increases on every change that
    restarts the simulation; a rollout computed for an older generation is stale.
    """

    def __init__(self, preset: Preset):
        self.lock = threading.RLock()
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
        self.generation += 1

    def load(self, preset: Preset) -> None:
        """Make `preset` the reference and copy its params, initial state and objective."""
        with self.lock:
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
        with self.lock:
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
        with self.lock:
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
        with self.lock:
            self.params = np.array(a, float)
            self.generation += 1

    def set_position(self, coord: Any, value: Any) -> bool:
        """Validate and set one initial position (deg, m for pelvis_tx/ty); True if changed."""
        v = check_position(coord, value)
        with self.lock:
            if self.positions[coord] == v:
                return False
            self.positions[coord] = v
            self.generation += 1
            return True

    def set_velocity(self, coord: Any, value: Any) -> bool:
        """Validate and set one initial velocity (deg/s, m/s for pelvis_tx/ty); True if changed."""
        v = check_velocity(coord, value)
        with self.lock:
            if self.velocities[coord] == v:
                return False
            self.velocities[coord] = v
            self.generation += 1
            return True

    def reset_target(self, target: Any) -> list[str]:
        """Reset the parameters of one target muscle (c, kL, kF of every source) to the preset's;
        returns their names."""
        t = check_choice(target, TARGETS, "muscle")
        with self.lock:
            names = target_params(t)
            for n in names:
                i = PARAM_INDEX[n]
                self.params[i] = self.preset.params[i]
            self.generation += 1
            return names

    def reset_all(self) -> None:
        """Back to the loaded preset: parameters, initial state and objective."""
        with self.lock:
            self._load(self.preset)

    def restart(self) -> None:
        """Restart the simulation without changing settings (new generation)."""
        with self.lock:
            self.generation += 1

    # -- queries --
    def diff(self) -> Diff:
        with self.lock:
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
        with self.lock:
            q = np.array([v if c in TRANSLATIONAL else math.radians(v) for c, v in
                          ((c, self.positions[c]) for c in COORDS)])
            qd = np.array([v if c in TRANSLATIONAL else math.radians(v) for c, v in
                           ((c, self.velocities[c]) for c in COORDS)])
            return Snapshot(self.generation, self.params.copy(), q, qd, self.objective)

    def value(self, name: str) -> float:
        with self.lock:
            return float(self.params[PARAM_INDEX[name]])


def target_params(target: str) -> list[str]:
    """Names of the parameters of one target muscle, in vector order (c first)."""
    return [p.name for p in PARAMS if p.target == target]


def param_label(name: str) -> str:
    """Slider label of a parameter: its exact name (as in preset files), unique on the page."""
    return name


# --- playback clock -------------------------------------------------------------------------------

class Playback:
    """Where playback of the recorded run is (simulated s), whether it plays, and how fast.

    The record grows while the simulation runs; `advance` never passes its end: it waits there while
    the run is still going and stops with a message when the run has ended (done, fell, diverged).
    """

    def __init__(self, record_dt: float = 0.01):
        self.record_dt = record_dt
        self.t = 0.0
        self.playing = False
        self.speed = 1.0
        self.message = ""
        self.waiting = False

    def set_speed(self, value: Any) -> float:
        self.speed = check_speed(value)
        return self.speed

    def play(self) -> None:
        self.playing = True
        self.message = ""

    def pause(self) -> None:
        self.playing = False
        self.waiting = False

    def reset(self) -> None:
        """Back to t = 0, paused."""
        self.t = 0.0
        self.playing = False
        self.waiting = False
        self.message = ""

    def restart(self) -> None:
        """A new simulation started: back to t = 0, keep playing if it was."""
        self.t = 0.0
        self.message = ""
        self.waiting = False

    def step(self, avail_end: float) -> None:
        """Pause and move one record sample forward (not past the record's end)."""
        self.playing = False
        self.t = min(self.t + self.record_dt, max(avail_end, 0.0))

    def advance(self, wall_dt: float, avail_end: float | None, ended: bool, end_text: str = "") -> bool:
        """Move the clock by speed * wall_dt; returns True if it stopped at the end of an ended run.

        avail_end: last recorded time (None: nothing recorded yet); ended: the run is over, so the
        record will not grow; end_text: the message shown when stopping there."""
        if not self.playing:
            return False
        if avail_end is None:
            self.waiting = True
            return False
        t = self.t + self.speed * max(0.0, wall_dt)
        if t >= avail_end - 1e-9:
            self.t = avail_end
            if ended:
                self.playing = False
                self.waiting = False
                self.message = end_text
                return True
            self.waiting = True
            return False
        self.waiting = False
        self.t = t
        return False


def end_text(status: str, t_end: float) -> str:
    """Message shown when playback stops at the end of a run."""
    if status == "fell":
        return f"Fell at t = {t_end:.2f} s: playback stopped."
    if status == "diverged":
        return f"Simulation diverged at t = {t_end:.2f} s: playback stopped."
    return f"Reached the end of the run (t = {t_end:.2f} s)."


def sample_index(time: np.ndarray, t: float) -> tuple[int, int, float]:
    """(i, j, w): the record samples around t and the weight of j, for linear interpolation."""
    n = len(time)
    if n == 0:
        raise ValueError("empty record")
    if n == 1 or t <= time[0]:
        return 0, 0, 0.0
    if t >= time[-1]:
        return n - 1, n - 1, 0.0
    j = int(np.searchsorted(time, t, side="right"))
    i = j - 1
    dt = time[j] - time[i]
    return i, j, float((t - time[i]) / dt) if dt > 0 else 0.0
