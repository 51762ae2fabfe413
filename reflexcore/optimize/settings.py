"""Optimiser settings (one schema, validated), result, errors and the defaults they imply."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..pathway import N_PARAMS
from ..physics import TIMESTEP_RANGE
from ..preset import T_MAX_MAX
from ..simulator import DEFAULT_TIMESTEP

STOP_REASONS = ("generations", "converged", "wall_time", "stopped")  # plus 'cma:<criterion>'
DEFAULT_POPSIZE = 4 + int(3 * math.log(N_PARAMS))  # 16, cma's and SCONE's default for 71 parameters


class OptimizeError(ValueError):
    """An optimisation cannot start or continue (bad checkpoint, unreachable scheduler, lost chunks)."""


class CheckpointError(OptimizeError):
    """A checkpoint is missing, corrupt, or does not belong to this preset and settings."""


class SchedulerError(OptimizeError):
    """The Dask scheduler cannot be reached, has no workers, or keeps losing a chunk."""


# --- settings --------------------------------------------------------------------------------------
def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_)) \
        and math.isfinite(float(v))


@dataclass
class OptimizeSettings:
    """How to run CMA-ES. Units: duration, wall_time, timestep in s; sigma in parameter units."""
    generations: int = 1000             # generation limit, >= 1
    seed: int = 1                       # RandomState seed, [0, 2**32 - 1]
    sigma: float = 0.2                  # initial step size, (0, 2]
    popsize: int | None = None          # candidates per generation, >= 2 (None: 16)
    duration: float | None = None       # simulated time per candidate, overrides the objective's t_max
    workers: int | None = None          # local simulation threads (None: all cores)
    scheduler: str | None = None        # Dask scheduler address, e.g. 'tcp://127.0.0.1:8786'
    wall_time: float | None = None      # wall-time limit of one optimize() call
    min_progress: float = 1e-5          # stop rule threshold (mean relative improvement per generation)
    window: int = 500                   # stop rule window (generations)
    timestep: float = DEFAULT_TIMESTEP  # simulation time step
    late_from: float | None = None      # also measure the COM's travel from this time on (Evaluation.late_distance)

    def validate(self) -> "OptimizeSettings":
        """Raise ValueError naming the first bad field and its allowed range; return self."""
        def bad(name, rng):
            return ValueError(f"{name} = {getattr(self, name)!r} out of range {rng}")
        if not _is_int(self.generations) or self.generations < 1:
            raise bad("generations", "[1, inf) (an integer)")
        if not _is_int(self.seed) or not 0 <= self.seed <= 2**32 - 1:
            raise bad("seed", "[0, 4294967295] (an integer)")
        if not _is_real(self.sigma) or not 0 < self.sigma <= 2:
            raise bad("sigma", "(0, 2]")
        if self.popsize is not None and (not _is_int(self.popsize) or not 2 <= self.popsize <= 100000):
            raise bad("popsize", "[2, 100000] (an integer) or None for 16")
        if self.duration is not None and (not _is_real(self.duration) or not 0 < self.duration <= T_MAX_MAX):
            raise bad("duration", f"(0, {T_MAX_MAX:g}] s or None for the objective's t_max")
        if self.workers is not None and (not _is_int(self.workers) or not 1 <= self.workers <= 4096):
            raise bad("workers", "[1, 4096] (an integer) or None for all cores")
        if self.scheduler is not None and (not isinstance(self.scheduler, str) or not self.scheduler.strip()):
            raise bad("scheduler", "(a Dask scheduler address such as 'tcp://host:8786') or None")
        if self.wall_time is not None and (not _is_real(self.wall_time) or self.wall_time <= 0):
            raise bad("wall_time", "(0, inf) s or None for no limit")
        if not _is_real(self.min_progress) or self.min_progress < 0:
            raise bad("min_progress", "[0, inf) (0 disables the stop rule)")
        if not _is_int(self.window) or self.window < 1:
            raise bad("window", "[1, inf) generations (an integer)")
        if not _is_real(self.timestep) or not TIMESTEP_RANGE[0] <= self.timestep <= TIMESTEP_RANGE[1]:
            raise bad("timestep", "[{:g}, {:g}] s".format(*TIMESTEP_RANGE))
        if self.late_from is not None and (not _is_real(self.late_from) or not 0 < self.late_from <= T_MAX_MAX):
            raise bad("late_from", f"(0, {T_MAX_MAX:g}] s (below the simulated time) or None")
        return self

    @property
    def resolved_popsize(self) -> int:
        return int(self.popsize) if self.popsize is not None else DEFAULT_POPSIZE


@dataclass
class OptimizeResult:
    """Outcome of one CMA-ES run: best candidate seen (params (71,), J), totals over all resumes."""
    best_params: np.ndarray
    best_cost: float
    generations: int
    evaluations: int
    wall_s: float        # s of optimisation, summed over every call that worked on this run
    stop_reason: str
    seed: int
    history: list[dict] = field(default_factory=list)
