"""Where a generation is evaluated: one concurrent.futures.Executor path for local threads (an inline
executor: evaluate_batch shards the candidates over its own threads) and for a Dask cluster
(Client.get_executor(), chunks resubmitted by Dask's own retries=)."""
from __future__ import annotations

import dataclasses
from concurrent.futures import Executor, Future
from typing import Callable

import numpy as np

from .. import evaluate as _evaluate
from ..preset import Preset
from ..simulator import default_threads
from .settings import OptimizeSettings, SchedulerError

SCHEDULER_TIMEOUT = 10.0  # s to reach a Dask scheduler (and to see at least one worker)
CHUNK_RETRIES = 3         # Dask retries of a chunk whose task failed (a lost worker)
MIN_CHUNK = 2             # smallest Dask chunk (candidates): a one-candidate task is mostly overhead


class InlineExecutor(Executor):
    """An Executor that runs each call at once in the calling thread (the local backend: evaluate_batch
    already spreads a batch over its own threads, and Ctrl-C reaches the simulation directly)."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        f: Future = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 - handed to the caller through the future
            f.set_exception(e)
        return f


def _concat(evs: list) -> "_evaluate.Evaluation":
    if len(evs) == 1:
        return evs[0]
    cat = lambda name: None if any(getattr(e, name) is None for e in evs) else np.concatenate([getattr(e, name) for e in evs])
    return _evaluate.Evaluation(*[cat(f.name) for f in dataclasses.fields(_evaluate.Evaluation)])


def _local_evaluate(P, preset, duration, timestep, late_from=None, nthread=None):
    return _evaluate.evaluate_batch(P, preset, duration=duration, timestep=timestep, nthread=nthread,
                                    late_from=late_from)


def remote_evaluate(P, preset, duration, timestep, late_from=None):
    """Run on a Dask worker: evaluate_batch of one chunk on the worker's own thread count."""
    try:
        from distributed import get_worker
        nthread = int(get_worker().state.nthreads)
    except Exception:
        nthread = 1
    return _evaluate.evaluate_batch(P, preset, duration=duration, timestep=timestep, nthread=nthread,
                                    late_from=late_from)


class Backend:
    """Evaluates a generation: its candidates cut into chunks, each `fn(chunk, preset, duration, timestep
    [, late_from])` submitted to `executor`, the results joined in order. `lost` are the exceptions that
    mean the cluster lost a chunk for good (reported as SchedulerError)."""

    def __init__(self, executor: Executor, preset: Preset, settings: OptimizeSettings, fn: Callable,
                 chunks: Callable[[int], list[slice]], lost: tuple = (), where: str = "", close=None):
        self.executor, self.preset, self.settings, self.fn = executor, preset, settings, fn
        self.chunks, self.lost, self.where, self._close = chunks, lost, where, close

    def __call__(self, P: np.ndarray):
        s = self.settings
        late = () if s.late_from is None else (s.late_from,)
        parts = [np.ascontiguousarray(P[sl]) for sl in self.chunks(len(P))]
        futures = [self.executor.submit(self.fn, p, self.preset, s.duration, s.timestep, *late) for p in parts]
        results = []
        for i, (p, fut) in enumerate(zip(parts, futures)):
            try:
                results.append(fut.result())
            except self.lost as e:
                raise SchedulerError(f"chunk {i} ({len(p)} candidates) failed {CHUNK_RETRIES + 1} times on "
                                     f"{self.where}: {type(e).__name__}: {e}") from None
        return _concat(results)

    def close(self) -> None:
        if self._close is not None:
            try:
                self._close()
            except Exception:
                pass


def local_backend(preset: Preset, settings: OptimizeSettings) -> Backend:
    """The whole generation in one evaluate_batch call on settings.workers threads (default: all cores)."""
    import functools
    fn = functools.partial(_local_evaluate, nthread=settings.workers or default_threads())
    return Backend(InlineExecutor(), preset, settings, fn, chunks=lambda n: [slice(0, n)])


def _lost_errors() -> tuple:
    from distributed.client import FutureCancelledError
    from distributed.comm.core import CommClosedError
    from distributed.scheduler import KilledWorker
    return (KilledWorker, CommClosedError, FutureCancelledError, OSError, TimeoutError, ConnectionError)


def dask_chunks(nworkers: int, n: int) -> list[slice]:
    """Contiguous slices of n candidates, one per worker, each >= MIN_CHUNK long (sizes differ by <= 1)."""
    k = max(1, min(max(1, nworkers), n // MIN_CHUNK))
    edges = np.linspace(0, n, k + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def dask_backend(address: str, preset: Preset, settings: OptimizeSettings, fn: Callable = remote_evaluate,
                 retries: int = CHUNK_RETRIES) -> Backend:
    """A generation split into chunks (one per worker) on the Dask cluster at `address`, through
    Client.get_executor(); Dask resubmits a chunk whose task failed up to `retries` times."""
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - distributed is a dependency
        raise SchedulerError("a Dask scheduler needs the 'distributed' package") from None
    try:
        client = Client(address, timeout=SCHEDULER_TIMEOUT, set_as_default=False)
    except Exception as e:
        raise SchedulerError(f"cannot reach the Dask scheduler at {address!r} within "
                             f"{SCHEDULER_TIMEOUT:g} s ({type(e).__name__}: {e})") from None
    try:
        client.wait_for_workers(1, timeout=SCHEDULER_TIMEOUT)
    except Exception:
        client.close()
        raise SchedulerError(f"the Dask scheduler at {address!r} has no workers "
                             f"(waited {SCHEDULER_TIMEOUT:g} s)") from None
    executor = client.get_executor(retries=retries, pure=False)
    b = Backend(executor, preset, settings, fn, chunks=lambda n: dask_chunks(len(client.nthreads()), n),
                lost=_lost_errors(), where=f"the Dask cluster at {address!r}", close=client.close)
    b.client = client
    return b


def make_backend(preset: Preset, settings: OptimizeSettings) -> Backend:
    """The Dask backend when settings.scheduler is set, else local threads."""
    if settings.scheduler:
        return dask_backend(settings.scheduler, preset, settings)
    return local_backend(preset, settings)
