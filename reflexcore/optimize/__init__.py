"""CMA-ES over the 71 reflex parameters (Bunz et al. 2025, section 5), resumable bit for bit, local or on Dask.

One generation = one `es.ask()` of `popsize` candidates, ONE `evaluate_batch` call (or, with a Dask
scheduler, one evaluate_batch per chunk on the workers), one `es.tell()`, one checkpoint.

Choices
- Bounds: cma's `BoundTransform` (a smooth linear-quadratic map of the genotype into [LOWER, UPPER]):
  every evaluated candidate (the phenotype cma returns from `ask`) lies inside the box, so the sign
  constraints of pathway (homonymous kL >= 0, antagonistic kL <= 0) hold without penalty terms whose
  weight would have to be tuned. Each candidate is still checked with pathway.validate_vector before
  it is simulated.
- Start: candidate 0 of a fresh run's first generation is the starting mean itself (cma `inject`),
  so the best kept is never worse than the preset the run started from.
- Randomness: cma draws its normal samples through option `randn`, which we point at a dedicated
  `numpy.random.RandomState(seed)` (cma then never touches numpy's global RNG).
- Determinism: CMA-ES is a deterministic function of its seed and the costs it is told, so a resume
  rebuilds its state by replaying the recorded costs (`restore_es`): an uninterrupted run and a
  resumed one execute exactly the same operations.
  Each simulation is independent and deterministic, and the result never depends on the thread count
  or on how a generation is split into Dask chunks -- PROVIDED evaluate_batch gives each candidate the
  same numbers whatever batch it shares (the optimiser tests check this).
- Stop rule (the paper's): with b_k the best-so-far J after generation k (k = 1, 2, ...), stop after
  generation g > window when

      (1 / window) * sum_{k = g-window+1}^{g} (b_{k-1} - b_k) / max(|b_{k-1}|, 1e-300)  <  min_progress

  i.e. the mean relative improvement per generation over the last `window` generations
  (min_progress = 0 disables the rule). Also: the generation limit; the wall-time limit of this call
  (checked between generations, after at least one); a stop request (threading/multiprocessing
  Event, checked between generations); cma's numerical termination criteria (tolx, tolupsigma,
  tolconditioncov, noeffect*; reported as 'cma:<criterion>'). cma's fitness-based stops (tolfun,
  tolfunhist, tolfunrel, tolstagnation, tolflatfitness) are off: convergence is the paper's rule.
- Checkpoint: JSON (reading one cannot run code), written atomically after every generation; see
  `save_checkpoint`. Resuming checks a fingerprint of the preset (name, params, initial state,
  objective with t_max = duration), timestep and duration, plus seed, sigma, popsize and the cma and
  MuJoCo builds.
Modules: settings (OptimizeSettings, OptimizeResult, errors), checkpoint (JSON state, fingerprint,
restore_es), backends (local threads or Dask through one Executor path), loop (optimize,
optimize_seeds), job (OptimizationJob for the web UI).
"""
from __future__ import annotations

from .backends import CHUNK_RETRIES, MIN_CHUNK, SCHEDULER_TIMEOUT, Backend, dask_backend, local_backend, remote_evaluate
from .checkpoint import (CHECKPOINT_FORMAT, CHECKPOINT_VERSION, check_checkpoint, fingerprint, load_checkpoint,
                         restore_es, save_checkpoint)
from .job import OptimizationJob
from .loop import LOG_COLUMNS, best_of, converged, mean_relative_improvement, optimize, optimize_seeds, seed_path
from .settings import (DEFAULT_POPSIZE, STOP_REASONS, CheckpointError, OptimizeError, OptimizeResult,
                       OptimizeSettings, SchedulerError)

__all__ = [
    "Backend", "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "CHUNK_RETRIES", "CheckpointError", "DEFAULT_POPSIZE",
    "LOG_COLUMNS", "MIN_CHUNK", "OptimizationJob", "OptimizeError", "OptimizeResult", "OptimizeSettings",
    "SCHEDULER_TIMEOUT", "STOP_REASONS", "SchedulerError", "best_of", "check_checkpoint", "converged",
    "dask_backend", "fingerprint", "load_checkpoint", "local_backend", "mean_relative_improvement", "optimize",
    "optimize_seeds", "remote_evaluate", "restore_es", "save_checkpoint", "seed_path",
]
