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
  same numbers whatever batch it shares (tests/test_optimize.py checks this).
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
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import queue as _queue
import shlex
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import cma
import mujoco
import numpy as np

from . import evaluate as _evaluate
from . import pathway
from .pathway import LOWER, N_PARAMS, UPPER
from .atomic import atomic_write
from .preset import T_MAX_MAX, Preset
from .simulator import DEFAULT_TIMESTEP, default_threads

CHECKPOINT_FORMAT = "reflexgait-optimize-checkpoint"
CHECKPOINT_VERSION = 2  # 2: JSON with the told costs (1 was a pickle, never read)
SCHEDULER_TIMEOUT = 10.0  # s to reach a Dask scheduler (and to see at least one worker)
CHUNK_RETRIES = 3         # resubmissions of a Dask chunk whose worker was lost
MIN_CHUNK = 2              # smallest Dask chunk (candidates): a one-candidate task is mostly overhead
LOG_COLUMNS = ("generation", "best", "median", "sigma", "evals", "wall_s")
STOP_REASONS = ("generations", "converged", "wall_time", "stopped")  # plus 'cma:<criterion>'
DEFAULT_POPSIZE = 4 + int(3 * math.log(N_PARAMS))  # 16, cma's and SCONE's default for 71 parameters
_REL_FLOOR = 1e-300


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
        if not _is_real(self.timestep) or not 0 < self.timestep <= 0.01:
            raise bad("timestep", "(0, 0.01] s")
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


# --- stop rule -------------------------------------------------------------------------------------
def mean_relative_improvement(best: Sequence[float], window: int) -> float | None:
    """Mean over the last `window` generations of (b_{k-1} - b_k) / |b_{k-1}|, per generation;
    `best` is the best-so-far J after generations 1..g. None while g <= window."""
    b = np.asarray(best, dtype=float)
    if b.size <= window:
        return None
    prev, cur = b[-window - 1:-1], b[-window:]
    return float(np.mean((prev - cur) / np.maximum(np.abs(prev), _REL_FLOOR)))


def converged(best: Sequence[float], window: int, min_progress: float) -> bool:
    """The paper's stop rule (module doc): mean relative improvement over `window` below min_progress."""
    r = mean_relative_improvement(best, window)
    return r is not None and r < min_progress


# --- fingerprint and checkpoint --------------------------------------------------------------------
def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def fingerprint(preset: Preset, settings: OptimizeSettings) -> dict:
    """What a checkpoint must share with a run to be resumed by it (besides seed, sigma, popsize)."""
    obj = _evaluate.objective_for(preset, settings.duration)
    init = repr((sorted(preset.init_positions.items()), sorted(preset.init_velocities.items())))
    return {
        "preset": preset.name,
        "params": _sha(np.ascontiguousarray(preset.params, dtype=float).tobytes()),
        "init": _sha(init.encode()),
        "duration": None if settings.duration is None else float(settings.duration),
        "timestep": float(settings.timestep),
        "objective": {k: float(v) for k, v in obj.to_dict().items()},
        # only when set, so checkpoints written before the field existed still match
        **({} if settings.late_from is None else {"late_from": float(settings.late_from)}),
    }


_FP_WORDS = {"preset": "preset name", "params": "preset parameters (starting mean)",
             "init": "preset initial state", "objective": "objective", "timestep": "timestep (s)",
             "duration": "duration (s)", "late_from": "late_from (s)"}


def _cma_identity(settings: OptimizeSettings) -> dict:
    return {"seed": int(settings.seed), "sigma": float(settings.sigma), "popsize": settings.resolved_popsize}


def _short(v, n: int = 60) -> str:
    """repr(v) (a string as itself), cut to n characters: messages about a file's contents stay one
    short line."""
    r = v if isinstance(v, str) and v.isprintable() else repr(v)
    return r if len(r) <= n else r[:n - 3] + "..."


def check_checkpoint(state: dict, preset: Preset, settings: OptimizeSettings, path="checkpoint") -> None:
    """CheckpointError naming the first difference between `state` and this preset/settings.

    Must match: preset name, params, initial state, objective (t_max = duration), timestep, duration,
    late_from, seed, sigma, popsize, and the MuJoCo build it was written under. May differ: generations, wall_time,
    min_progress, window, workers, scheduler."""
    fp = fingerprint(preset, settings)
    for k in [*fp, *(k for k in state["fingerprint"] if k not in fp)]:
        if state["fingerprint"].get(k) != fp.get(k):
            raise CheckpointError(f"{path}: checkpoint does not match this run: {_FP_WORDS.get(k, _short(k))} "
                                  f"differs (checkpoint {state['fingerprint'].get(k)!r:.60}, this run {fp.get(k)!r})")
    built = state["versions"].get("mujoco")
    if built != mujoco.__version__:
        raise CheckpointError(f"{path}: checkpoint was written under MuJoCo {_short(built)}, this is MuJoCo "
                              f"{mujoco.__version__}: the same parameters give other trajectories, so resuming "
                              f"would splice two searches (install mujoco=={_short(built)}, or start afresh)")
    built = state["versions"].get("cma")
    if built != cma.__version__:
        raise CheckpointError(f"{path}: checkpoint was written with cma {_short(built)}, this is cma "
                              f"{cma.__version__}: its CMA-ES state is rebuilt by replaying the run, which needs "
                              f"the same cma (install cma=={_short(built)}, or start afresh)")
    ident = _cma_identity(settings)
    for k, v in ident.items():
        if state["cma"].get(k) != v:
            raise CheckpointError(f"{path}: checkpoint was made with {k} {state['cma'].get(k)!r:.60}, this run has "
                                  f"{k} {v!r} (seed, sigma and popsize must match to resume)")


def _remove_stale_temps(path) -> None:
    """Delete temp files a killed writer of `path` left behind (one run per checkpoint at a time)."""
    p = Path(path)
    for t in p.parent.glob(f".{p.name}.*.tmp"):
        try:
            t.unlink()
        except OSError:
            pass


_STATE_KEYS = ("format", "version", "fingerprint", "cma", "settings", "generation", "evaluations", "wall_s",
               "best_params", "best_cost", "history", "costs", "stop_reason", "versions")
_HISTORY_KEYS = ("generation", "best", "gen_best", "median", "sigma", "evals", "wall_s")
MAX_CHECKPOINT_BYTES = 1 << 30  # 1 GiB: ~40 million generations of 16 costs; anything larger is not ours


def save_checkpoint(path: str | os.PathLike, state: dict) -> None:
    """Write the run state atomically as JSON (nothing in it can run code when read).

    Keys: format, version, fingerprint, cma (seed, sigma, popsize), settings, generation, evaluations,
    wall_s, best_params (71 floats or None), best_cost, history (one row per generation), costs (the J
    told to CMA-ES per generation, popsize floats each: the CMA-ES state is rebuilt from them, see
    `restore_es`), stop_reason, versions (cma, numpy, mujoco). Floats are written by repr, so they
    read back bit for bit."""
    doc = {k: state[k] for k in _STATE_KEYS}
    bp = doc["best_params"]
    doc["best_params"] = None if bp is None else [float(x) for x in bp]
    doc["costs"] = [[float(c) for c in row] for row in doc["costs"]]
    atomic_write(path, json.dumps(doc, separators=(",", ":")).encode())


def _bad(path, what: str) -> CheckpointError:
    return CheckpointError(f"{path}: corrupt checkpoint ({what})")


def _check_types(path, state: dict) -> None:
    """CheckpointError unless every field of a loaded checkpoint has the type and shape it must have."""
    def real(v, inf_ok=False):
        return _is_real(v) or (inf_ok and isinstance(v, float) and v == math.inf)
    for k in ("fingerprint", "cma", "settings", "versions"):
        if not isinstance(state[k], dict):
            raise _bad(path, f"{k} is not a table")
    for k in ("generation", "evaluations"):
        if not _is_int(state[k]) or state[k] < 0:
            raise _bad(path, f"{k} is not a count")
    if not real(state["wall_s"]) or not real(state["best_cost"], inf_ok=True):
        raise _bad(path, "wall_s or best_cost is not a number")
    if state["stop_reason"] is not None and not isinstance(state["stop_reason"], str):
        raise _bad(path, "stop_reason is not text")
    bp = state["best_params"]
    if bp is not None and (not isinstance(bp, list) or len(bp) != N_PARAMS or not all(map(real, bp))):
        raise _bad(path, f"best_params is not {N_PARAMS} numbers")
    g = state["generation"]
    hist, costs = state["history"], state["costs"]
    if not isinstance(hist, list) or len(hist) != g or not all(
            isinstance(r, dict) and all(real(r.get(c), inf_ok=True) for c in _HISTORY_KEYS) for r in hist):
        raise _bad(path, "history does not match the generation count")
    pop = state["cma"].get("popsize")
    if not isinstance(costs, list) or len(costs) != g or not all(
            isinstance(row, list) and len(row) == pop and all(real(c, inf_ok=True) for c in row) for row in costs):
        raise _bad(path, "costs do not match the generation count and popsize")


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The state dict of a checkpoint; CheckpointError if it is missing, unreadable, corrupt, or a
    pickle (the format of older versions: never unpickled, since a pickle can run code)."""
    p = Path(path)
    try:
        if not p.is_file():
            raise CheckpointError(f"{path}: no such checkpoint")
        if p.stat().st_size > MAX_CHECKPOINT_BYTES:
            raise CheckpointError(f"{path}: not a reflexgait checkpoint (larger than "
                                  f"{MAX_CHECKPOINT_BYTES >> 20} MiB)")
        data = p.read_bytes()
    except OSError as e:
        raise CheckpointError(f"{path}: cannot read checkpoint: {e.strerror or e}") from None
    if data[:1] == b"\x80":
        raise CheckpointError(f"{path}: a pickle checkpoint (the format of older reflexgait versions); it is "
                              f"not read because a pickle can run code: remove it and start the run afresh")
    try:
        state = json.loads(data.decode("utf-8"))
    except (ValueError, RecursionError):  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        raise CheckpointError(f"{path}: corrupt or not a reflexgait checkpoint (not JSON)") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a reflexgait optimisation checkpoint")
    if state.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: checkpoint version {str(state.get('version'))[:20]!r} not supported "
                              f"(this reflexgait reads version {CHECKPOINT_VERSION})")
    missing = [k for k in _STATE_KEYS if k not in state]
    if missing:
        raise CheckpointError(f"{path}: corrupt checkpoint (missing {', '.join(missing)})")
    _check_types(path, state)
    if state["best_params"] is not None:
        state["best_params"] = np.array(state["best_params"], dtype=float)
    return state


def _new_es(preset: Preset, settings: OptimizeSettings) -> cma.CMAEvolutionStrategy:
    """A fresh CMA-ES from the preset's params, sampling from its own RandomState(seed)."""
    rs = np.random.RandomState(int(settings.seed))
    opts = {
        "popsize": settings.resolved_popsize,
        "bounds": [LOWER.tolist(), UPPER.tolist()],
        "BoundaryHandler": cma.BoundTransform,
        "randn": rs.randn,          # dedicated sampler RNG
        "seed": float("nan"),       # keep cma away from np.random.seed
        "verbose": -9, "verb_disp": 0, "verb_log": 0, "verb_time": False,
        # convergence is the paper's rule: cma's fitness-based stops off, its numerical ones kept
        "tolfun": 0, "tolfunhist": 0, "tolfunrel": 0, "tolstagnation": 0, "tolflatfitness": 10**9,
    }
    return cma.CMAEvolutionStrategy(np.array(preset.params, dtype=float), float(settings.sigma), opts)


def _ask(es: cma.CMAEvolutionStrategy, generation: int) -> list:
    """One generation's candidates; in generation 0 the starting mean itself is candidate 0."""
    if generation == 0:
        es.inject([es.mean.copy()], force=True)
    return es.ask()


def restore_es(preset: Preset, settings: OptimizeSettings, costs) -> cma.CMAEvolutionStrategy:
    """The CMA-ES state after the generations whose told costs are `costs`, rebuilt by replaying them.

    CMA-ES is deterministic given its seed and the costs it is told, so asking and telling again
    (without simulating) repeats the run's exact operations, its stop checks between generations
    included: the state equals the uninterrupted run's bit for bit (same cma build, checked on resume).
    """
    es = _new_es(preset, settings)
    for g, row in enumerate(costs):
        if g > 0:
            es.stop()  # the loop checks cma's stop criteria before every generation after the first
        X = _ask(es, g)
        es.tell(X, [float(c) for c in row])
    return es


def _new_state(preset: Preset, settings: OptimizeSettings) -> dict:
    return {
        "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
        "fingerprint": fingerprint(preset, settings), "cma": _cma_identity(settings),
        "settings": dataclasses.asdict(settings),
        "generation": 0, "evaluations": 0, "wall_s": 0.0,
        "best_params": None, "best_cost": math.inf, "history": [], "costs": [], "stop_reason": None,
        "versions": {"cma": cma.__version__, "numpy": np.__version__, "mujoco": mujoco.__version__},
    }


# --- CSV log ---------------------------------------------------------------------------------------
def _csv_rows(rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for r in rows:
        w.writerow([r[c] if isinstance(r[c], int) else repr(float(r[c])) for c in LOG_COLUMNS])
    return buf.getvalue()


def _rewrite_log(path, history) -> None:
    """CSV with a header and one row per finished generation, from the checkpoint's history (atomic)."""
    atomic_write(path, (",".join(LOG_COLUMNS) + "\n" + _csv_rows(history)).encode())


def _append_log(path, row) -> None:
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(_csv_rows([row]))
        fh.flush()


# --- evaluation backends ---------------------------------------------------------------------------
def _concat(evs: list) -> "_evaluate.Evaluation":
    if len(evs) == 1:
        return evs[0]
    cat = lambda name: None if any(getattr(e, name) is None for e in evs) else np.concatenate([getattr(e, name) for e in evs])
    return _evaluate.Evaluation(*[cat(f.name) for f in dataclasses.fields(_evaluate.Evaluation)])


class _LocalBackend:
    """All candidates of a generation in one evaluate_batch call on `workers` threads."""

    def __init__(self, preset: Preset, settings: OptimizeSettings):
        self.preset, self.settings = preset, settings
        self.nthread = settings.workers or default_threads()

    def __call__(self, P: np.ndarray):
        s = self.settings
        return _evaluate.evaluate_batch(P, self.preset, duration=s.duration, timestep=s.timestep,
                                        nthread=self.nthread, late_from=s.late_from)

    def close(self) -> None:
        pass


def _remote_evaluate(P, preset, duration, timestep, late_from=None):
    """Run on a Dask worker: evaluate_batch of one chunk on the worker's own thread count."""
    try:
        from distributed import get_worker
        nthread = int(get_worker().state.nthreads)
    except Exception:
        nthread = 1
    return _evaluate.evaluate_batch(P, preset, duration=duration, timestep=timestep, nthread=nthread,
                                    late_from=late_from)


def _retryable():
    from distributed.client import FutureCancelledError
    from distributed.comm.core import CommClosedError
    from distributed.scheduler import KilledWorker
    return (KilledWorker, CommClosedError, FutureCancelledError, OSError, TimeoutError, ConnectionError)


class _DaskBackend:
    """A generation split into chunks (>= MIN_CHUNK candidates, one per worker), each an evaluate_batch
    task on a Dask worker; a chunk whose worker is lost is resubmitted up to CHUNK_RETRIES times."""

    def __init__(self, address: str, preset: Preset, settings: OptimizeSettings, fn: Callable = _remote_evaluate,
                 retries: int = CHUNK_RETRIES):
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover - distributed is a dependency
            raise SchedulerError("a Dask scheduler needs the 'distributed' package") from None
        self.address, self.preset, self.settings, self.fn, self.retries = address, preset, settings, fn, retries
        try:
            self.client = Client(address, timeout=SCHEDULER_TIMEOUT, set_as_default=False)
        except Exception as e:
            raise SchedulerError(f"cannot reach the Dask scheduler at {address!r} within "
                                 f"{SCHEDULER_TIMEOUT:g} s ({type(e).__name__}: {e})") from None
        try:
            self.client.wait_for_workers(1, timeout=SCHEDULER_TIMEOUT)
        except Exception:
            self.client.close()
            raise SchedulerError(f"the Dask scheduler at {address!r} has no workers "
                                 f"(waited {SCHEDULER_TIMEOUT:g} s)") from None
        self.retryable = _retryable()

    def chunks(self, n: int) -> list[slice]:
        """Contiguous slices of n candidates, one per worker, each >= MIN_CHUNK long (sizes differ by <= 1)."""
        nworkers = max(1, len(self.client.nthreads()))
        k = max(1, min(nworkers, n // MIN_CHUNK))
        edges = np.linspace(0, n, k + 1).round().astype(int)
        return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]

    def _submit(self, P):
        s = self.settings
        late = () if s.late_from is None else (s.late_from,)
        return self.client.submit(self.fn, P, self.preset, s.duration, s.timestep, *late, pure=False)

    def __call__(self, P: np.ndarray):
        parts = [np.ascontiguousarray(P[sl]) for sl in self.chunks(len(P))]
        futures = [self._submit(p) for p in parts]
        results = []
        for i, (p, fut) in enumerate(zip(parts, futures)):
            attempt = 0
            while True:
                try:
                    results.append(fut.result())
                    break
                except self.retryable as e:
                    attempt += 1
                    if attempt > self.retries:
                        raise SchedulerError(f"chunk {i} ({len(p)} candidates) failed {attempt} times on the "
                                             f"Dask cluster at {self.address!r}: {type(e).__name__}: {e}") from None
                    fut = self._submit(p)
        return _concat(results)

    def close(self) -> None:
        try:
            self.client.close()
        except Exception:
            pass


def _backend(preset: Preset, settings: OptimizeSettings):
    if settings.scheduler:
        return _DaskBackend(settings.scheduler, preset, settings)
    return _LocalBackend(preset, settings)


# --- the loop --------------------------------------------------------------------------------------
def _result(state: dict, seed: int) -> OptimizeResult:
    bp = state["best_params"]
    return OptimizeResult(best_params=None if bp is None else np.array(bp, dtype=float),
                          best_cost=float(state["best_cost"]), generations=int(state["generation"]),
                          evaluations=int(state["evaluations"]), wall_s=float(state["wall_s"]),
                          stop_reason=str(state["stop_reason"]), seed=seed, history=list(state["history"]))


def _stop_reason(state, settings, es, stop_event, t0, gen0) -> str | None:
    if stop_event is not None and stop_event.is_set():
        return "stopped"
    if state["generation"] >= settings.generations:
        return "generations"
    if settings.min_progress > 0 and converged([r["best"] for r in state["history"]], settings.window,
                                               settings.min_progress):
        return "converged"
    if state["generation"] > 0:
        st = es.stop()
        if st:
            return "cma:" + ",".join(sorted(st))
    if settings.wall_time is not None and state["generation"] > gen0 and time.monotonic() - t0 >= settings.wall_time:
        return "wall_time"
    return None


def optimize(preset: Preset, settings: OptimizeSettings, *, checkpoint: str | os.PathLike | None = None,
             resume: bool = False, log_csv: str | os.PathLike | None = None,
             progress: Callable[[dict], None] | None = None, stop_event=None,
             score: Callable | None = None) -> OptimizeResult:
    """Run CMA-ES on `preset`'s objective from its params (module doc for rules and formats).

    checkpoint: file rewritten atomically after every generation (None: no checkpoint).
    resume: continue from `checkpoint` (CheckpointError if missing, corrupt or mismatched); otherwise a
    fresh run that overwrites it. log_csv: CSV of LOG_COLUMNS, one row per generation (rewritten from
    the checkpoint's history at start, appended after). progress(event) after every generation and once
    with done=True. stop_event: anything with is_set(); checked between generations.
    score: optional search-shaping cost, score(P, evaluation) -> (N,) costs used instead of the
    objective's J, for candidates P (N, 71) and their evaluation (it may simulate more itself:
    tools/staged_search.py's speed weighting and perturbed variants); None ranks by the preset's J.
    """
    settings.validate()
    if resume and checkpoint is None:
        raise CheckpointError("resume needs a checkpoint file")
    state = load_checkpoint(checkpoint) if resume else None
    if state is not None:
        check_checkpoint(state, preset, settings, checkpoint)
        state["settings"] = dataclasses.asdict(settings)
    else:
        state = _new_state(preset, settings)
    for f in (checkpoint, log_csv):
        if f is not None:
            _remove_stale_temps(f)
    backend = _backend(preset, settings)
    total = settings.generations
    t0 = time.monotonic()
    gen0, evals0, wall0 = state["generation"], state["evaluations"], state["wall_s"]
    es = restore_es(preset, settings, state["costs"])

    def event(row_or_none, done=False):
        g = state["generation"]
        el = time.monotonic() - t0
        ng = g - gen0
        ev = {"generation": g, "seed": int(settings.seed), "best": float(state["best_cost"]),
              "evals": int(state["evaluations"]), "wall_s": float(state["wall_s"]), "sigma": float(es.sigma),
              "evals_per_s": (state["evaluations"] - evals0) / el if el > 0 else 0.0,
              "eta_s": max(0, total - g) * el / ng if ng > 0 else None,
              "best_params": None if state["best_params"] is None else [float(x) for x in state["best_params"]],
              "done": done}
        if row_or_none is not None:
            ev.update(gen_best=row_or_none["gen_best"], median=row_or_none["median"])
        elif state["history"]:
            ev.update(gen_best=state["history"][-1]["gen_best"], median=state["history"][-1]["median"])
        else:
            ev.update(gen_best=None, median=None)
        if done:
            ev["stop_reason"] = state["stop_reason"]
            ev["eta_s"] = 0.0
        return ev

    try:
        if log_csv is not None:
            _rewrite_log(log_csv, state["history"])
        while True:
            reason = _stop_reason(state, settings, es, stop_event, t0, gen0)
            if reason:
                break
            X = _ask(es, state["generation"])  # generation 0 holds the starting mean: never worse than it
            P = np.array(X, dtype=float)
            for x in P:
                try:
                    pathway.validate_vector(x)
                except pathway.ParameterError as e:  # the bound transform guarantees this never happens
                    raise RuntimeError(f"CMA-ES proposed an out-of-bounds candidate: {e}") from None
            ev = backend(P)
            cost = np.asarray(ev.cost if score is None else score(P, ev), dtype=float)
            if cost.shape != (len(P),):
                raise RuntimeError(f"evaluation returned {cost.shape} costs for {len(P)} candidates")
            es.tell(X, cost.tolist())
            state["costs"].append(cost.tolist())
            i = int(np.argmin(cost))
            if cost[i] < state["best_cost"]:
                state["best_cost"], state["best_params"] = float(cost[i]), P[i].copy()
            state["generation"] += 1
            state["evaluations"] += len(P)
            state["wall_s"] = wall0 + (time.monotonic() - t0)
            row = {"generation": state["generation"], "best": float(state["best_cost"]),
                   "gen_best": float(cost[i]), "median": float(np.median(cost)), "sigma": float(es.sigma),
                   "evals": int(state["evaluations"]), "wall_s": float(state["wall_s"])}
            state["history"].append(row)
            state["stop_reason"] = None
            if checkpoint is not None:
                save_checkpoint(checkpoint, state)
            if log_csv is not None:
                _append_log(log_csv, row)
            if progress is not None:
                progress(event(row))
        state["stop_reason"] = reason
        if checkpoint is not None:
            save_checkpoint(checkpoint, state)
    finally:
        backend.close()
    if progress is not None:
        progress(event(None, done=True))
    if state["best_params"] is None:  # stopped before the first generation: the mean is all we have
        state["best_params"] = np.array(preset.params, dtype=float)
    return _result(state, int(settings.seed))


# --- several seeds ---------------------------------------------------------------------------------
def seed_path(path: str | os.PathLike | None, seed: int, seeds: int) -> Path | None:
    """Per-seed file: `path` itself for a single run, else '<path>.seed<N>' (CSV: '<stem>.seed<N>.csv')."""
    if path is None:
        return None
    p = Path(path)
    if seeds == 1:
        return p
    if p.suffix.lower() == ".csv":
        return p.with_name(f"{p.stem}.seed{seed}.csv")
    return p.with_name(f"{p.name}.seed{seed}")


def optimize_seeds(preset: Preset, settings: OptimizeSettings, seeds: int = 1, *, checkpoint=None,
                   resume: bool = False, log_csv=None, progress=None, stop_event=None,
                   on_start: Callable[[int], None] | None = None) -> list[OptimizeResult]:
    """K = `seeds` independent runs with seeds settings.seed, +1, ..., one after the other, each with its
    own checkpoint and log (seed_path). With resume, a seed whose checkpoint exists continues it and
    one without starts fresh. A stop request ends the series. on_start(seed) before each run."""
    if not _is_int(seeds) or seeds < 1:
        raise ValueError(f"seeds = {seeds!r} out of range [1, inf) (an integer)")
    settings.validate()
    if resume and checkpoint is None:
        raise CheckpointError("resume needs a checkpoint file")
    if resume and seeds > 1 and not any(seed_path(checkpoint, settings.seed + k, seeds).is_file()
                                        for k in range(seeds)):
        raise CheckpointError(f"{checkpoint}: no checkpoint of any of the {seeds} seeds "
                              f"({seed_path(checkpoint, settings.seed, seeds)}, ...)")
    out = []
    for k in range(seeds):
        s = dataclasses.replace(settings, seed=settings.seed + k)
        ck = seed_path(checkpoint, s.seed, seeds)
        if on_start is not None:
            on_start(s.seed)
        r = optimize(preset, s, checkpoint=ck, resume=bool(resume and ck is not None and (seeds == 1 or ck.is_file())),
                     log_csv=seed_path(log_csv, s.seed, seeds), progress=progress, stop_event=stop_event)
        out.append(r)
        if r.stop_reason == "stopped":
            break
    return out


def best_of(results: Sequence[OptimizeResult]) -> OptimizeResult:
    """The run with the lowest J (the first on ties)."""
    return min(results, key=lambda r: r.best_cost)


# --- provenance ------------------------------------------------------------------------------------
def command_line(source: str, settings: OptimizeSettings, *, seeds: int = 1, out=None, checkpoint=None,
                 log=None, resume: bool = False) -> str:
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
    return shlex.join(a)


def result_preset(preset: Preset, result: OptimizeResult | Sequence[OptimizeResult], settings: OptimizeSettings,
                  *, source: str | None = None, command: str | None = None) -> Preset:
    """`preset` with the best params found and meta['optimize'] provenance (seeds, J per seed,
    generations, evaluations, wall time (s), final J, duration and timestep (s), reproducing command,
    cma and MuJoCo versions).
    `result` may be one run or the runs of optimize_seeds (the best is taken)."""
    runs = [result] if isinstance(result, OptimizeResult) else list(result)
    best = best_of(runs)
    obj = _evaluate.objective_for(preset, settings.duration)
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
        "command": command or command_line(source or preset.name, settings, seeds=len(runs)),
        "cma": cma.__version__,
        "mujoco": mujoco.__version__,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    meta = dict(preset.meta)
    meta["optimize"] = prov
    return Preset(name=preset.name, description=preset.description, params=np.array(best.best_params, dtype=float),
                  init_positions=dict(preset.init_positions), init_velocities=dict(preset.init_velocities),
                  objective=preset.objective, meta=meta)


# --- background job (web UI) -----------------------------------------------------------------------
_THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_ENV_LOCK = threading.Lock()


def _job_main(preset, settings, checkpoint, resume, log_csv, events, stop_event) -> None:
    """Entry point of the job's worker process: optimize(), every event onto the queue."""
    try:
        optimize(preset, settings, checkpoint=checkpoint, resume=resume, log_csv=log_csv,
                 progress=events.put, stop_event=stop_event)
    except BaseException as e:  # report, never hang the parent
        events.put({"done": True, "stop_reason": "error", "error": f"{type(e).__name__}: {e}"})


class OptimizationJob:
    """One CMA-ES run in its own process ('spawn'), driven from a UI: start, poll, stop, start again.

    Events (poll/history) are optimize()'s progress dicts (they carry 'best_params', 71 floats); on a
    resume the checkpoint's earlier generations are added first (with 'resumed': True). A worker that
    dies without a final event yields {'done': True, 'stop_reason': 'terminated'}."""

    def __init__(self, preset: Preset, settings: OptimizeSettings, checkpoint: str | Path,
                 log_csv: str | Path | None = None):
        self.preset, self.settings = preset, settings.validate()
        self.checkpoint = Path(checkpoint)
        self.log_csv = None if log_csv is None else Path(log_csv)
        self._ctx = __import__("multiprocessing").get_context("spawn")
        self._proc = None
        self._queue = None
        self._stop = None
        self._events: list[dict] = []
        self._polled = 0
        self._best: np.ndarray | None = None
        self._done = True

    def start(self, resume: bool = True) -> None:
        """Spawn the worker; with resume, continue the checkpoint if it exists (CheckpointError if it is
        corrupt or belongs to another preset/settings: pass resume=False to overwrite it)."""
        if self.running:
            raise RuntimeError("optimisation job already running")
        self._reap()
        do_resume = False
        if resume and self.checkpoint.exists():
            state = load_checkpoint(self.checkpoint)
            check_checkpoint(state, self.preset, self.settings, self.checkpoint)
            do_resume = True
            last = max((e.get("generation", 0) for e in self._events if not e.get("done")), default=0)
            for row in state["history"]:
                if row["generation"] > last:
                    self._events.append({**row, "seed": int(self.settings.seed), "done": False, "resumed": True})
            if state["best_params"] is not None:
                self._best = np.array(state["best_params"], dtype=float)
        elif not resume:  # a fresh run: earlier events belong to another run
            self._events, self._polled, self._best = [], 0, None
        self._queue = self._ctx.Queue()
        self._stop = self._ctx.Event()
        self._done = False
        p = self._ctx.Process(target=_job_main, name="reflexgait-optimize", daemon=True,
                              args=(self.preset, self.settings, str(self.checkpoint), do_resume,
                                    None if self.log_csv is None else str(self.log_csv), self._queue, self._stop))
        with _ENV_LOCK:  # the child must see these before it imports numpy
            saved = {k: os.environ.get(k) for k in _THREAD_ENV}
            os.environ.update({k: "1" for k in _THREAD_ENV})
            try:
                p.start()
            finally:
                for k, v in saved.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
        self._proc = p

    def _take(self, ev: dict) -> None:
        """Record one event from the worker process."""
        self._events.append(ev)
        if ev.get("best_params") is not None:
            self._best = np.array(ev["best_params"], dtype=float)
        self._done = self._done or bool(ev.get("done"))

    def _take_all(self) -> None:
        """Record every event waiting in the queue."""
        while True:
            try:
                ev = self._queue.get_nowait()
            except (_queue.Empty, OSError, EOFError, ValueError):
                break
            self._take(ev)

    def _drain(self) -> None:
        if self._queue is None:
            return
        self._take_all()
        if not self._done and self._proc is not None and not self._proc.is_alive():
            time.sleep(0.05)  # let the feeder's last items arrive
            self._take_all()
            if not self._done:
                self._events.append({"done": True, "stop_reason": "terminated",
                                     "exitcode": self._proc.exitcode})
                self._done = True

    def _reap(self) -> None:
        if self._proc is not None:
            self._proc.join(timeout=10)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout=5)
            self._drain()
            self._proc = None

    def poll(self) -> list[dict]:
        """Events that arrived since the last poll."""
        self._drain()
        new = self._events[self._polled:]
        self._polled = len(self._events)
        return new

    def best_params(self) -> np.ndarray | None:
        """Best parameters found so far (from the checkpoint on a resume), or None before generation 1."""
        self._drain()
        return None if self._best is None else self._best.copy()

    @property
    def running(self) -> bool:
        self._drain()
        return self._proc is not None and self._proc.is_alive() and not self._done

    def stop(self, timeout: float = 10.0) -> None:
        """Ask the worker to stop after the current generation (checkpoint kept); terminate it after
        `timeout` s (the checkpoint of the last finished generation is still intact)."""
        if self._proc is None:
            return
        self._stop.set()
        deadline = time.monotonic() + timeout
        while self._proc.is_alive() and time.monotonic() < deadline:
            self._drain()
            self._proc.join(0.05)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(5)
        self._drain()
        self._proc = None

    def history(self) -> list[dict]:
        """Every event so far, oldest first."""
        self._drain()
        return list(self._events)
