"""Provenance of an optimisation: the command that reproduces it and the result written as a preset."""
from __future__ import annotations

import shlex
import time
from typing import Sequence

import cma
import mujoco
import numpy as np

from reflexcore.optimize import OptimizeResult, OptimizeSettings, best_of
from reflexcore.preset import Preset, objective_for


def command_line(source: str, settings: OptimizeSettings, *, seeds: int = 1, out=None, checkpoint=None,
                 log=None, resume: bool = False, physics=None) -> str:
    """The `reflexgait optimize` command that reproduces these settings (workers/scheduler omitted:
    they do not change the result)."""
    d = OptimizeSettings()
    a = ["reflexgait", "optimize", str(source), "--generations", str(settings.generations),
         "--seed", str(settings.seed), "--sigma", repr(float(settings.sigma)),
         "--popsize", str(settings.resolved_popsize)]
    if settings.duration is not None:
        a += ["--duration", repr(float(settings.duration))]
    if settings.timestep != d.timestep:
        a += ["--timestep", repr(float(settings.timestep))]
    if settings.min_progress != d.min_progress:
        a += ["--min-progress", repr(float(settings.min_progress))]
    if settings.window != d.window:
        a += ["--window", str(settings.window)]
    if seeds != 1:
        a += ["--seeds", str(seeds)]
    if settings.wall_time is not None:
        a += ["--wall-time", repr(float(settings.wall_time))]
    for flag, v in (("--out", out), ("--checkpoint", checkpoint), ("--log", log)):
        if v is not None:
            a += [flag, str(v)]
    if resume:
        a.append("--resume")
    if physics is not None:  # the command's default is the paper's physics; name what differs
        from reflexcore.physics import PAPER
        for k, v in physics.to_dict().items():
            if v != getattr(PAPER, k):
                a += [f"--{k.replace('_', '-')}", str(v)]
    return shlex.join(a)


def result_preset(preset: Preset, result: OptimizeResult | Sequence[OptimizeResult], settings: OptimizeSettings,
                  *, source: str | None = None, command: str | None = None) -> Preset:
    """`preset` with the best params found and meta['optimize'] provenance (seeds, J per seed,
    generations, evaluations, wall time (s), final J, duration and timestep (s), reproducing command,
    cma and MuJoCo versions).
    `result` may be one run or the runs of optimize_seeds (the best is taken)."""
    runs = [result] if isinstance(result, OptimizeResult) else list(result)
    best = best_of(runs)
    obj = objective_for(preset, settings.duration)
    prov = {
        "J": float(best.best_cost),
        "seed": int(best.seed),
        "seeds": [int(r.seed) for r in runs],
        "J_per_seed": [float(r.best_cost) for r in runs],
        "generations": int(best.generations),
        "evaluations": int(best.evaluations),
        "evaluations_total": int(sum(r.evaluations for r in runs)),
        "wall_s": float(best.wall_s),
        "wall_s_total": float(sum(r.wall_s for r in runs)),
        "stop_reason": best.stop_reason,
        "duration": float(obj.t_max),
        "timestep": float(settings.timestep),
        "popsize": settings.resolved_popsize,
        "sigma": float(settings.sigma),
        "start": preset.name,
        "command": command or command_line(source or preset.name, settings, seeds=len(runs), physics=preset.physics),
        "cma": cma.__version__,
        "mujoco": mujoco.__version__,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    meta = dict(preset.meta)
    meta["optimize"] = prov
    return Preset(name=preset.name, description=preset.description, params=np.array(best.best_params, dtype=float),
                  init_positions=dict(preset.init_positions), init_velocities=dict(preset.init_velocities),
                  objective=preset.objective, meta=meta, physics=preset.physics)
