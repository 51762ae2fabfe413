"""How a preset's gait depends on the integration time step: a gait of the physics lasts, in its class and
at about its speed, at every step between the default and half of it; a trajectory of one step size falls
at some of them even where it lasts at 1, 0.5 and 0.25 ms."""
from __future__ import annotations

import numpy as np

from .preset import Preset, objective_for
from .simulator import DEFAULT_TIMESTEP, simulate
from .summary import summarize


def sweep_steps(n: int) -> np.ndarray:
    """(n,) time steps (s) evenly from the default step (1 ms) down to half of it: n = 11 gives 1, 0.95, ..., 0.5 ms."""
    if not 2 <= n <= 101:
        raise ValueError(f"n = {n} out of range [2, 101]")
    return DEFAULT_TIMESTEP * np.linspace(1.0, 0.5, n)


def step_sweep(preset: Preset, steps, t_end: float | None = None) -> list[dict]:
    """One run of the preset per time step of `steps` (s), t_end seconds (default its t_max): per step its
    timestep (s), t_sim (s), fell, velocity over whole strides (m/s; None without one) and gait class."""
    obj = objective_for(preset, t_end)
    rows = []
    for dt in steps:
        r = simulate(preset.params, preset.qpos_si(), preset.qvel_si(), obj.t_max, physics=preset.physics,
                     timestep=float(dt))
        s = summarize(r, obj)
        rows.append({"timestep": float(dt), "t_sim": s["t_sim"], "fell": s["fell"], "velocity": s["velocity"],
                     "gait": s["gait"]})
    return rows


def lasting_steps(rows: list[dict]) -> list[float]:
    """The time steps (s) of step_sweep's rows at which the run did not fall (a step that does not divide
    t_max ends its run up to one step short of it)."""
    return [r["timestep"] for r in rows if not r["fell"]]
