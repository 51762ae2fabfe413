"""Score parameter vectors with the paper's objective: one batch of simulations per call."""
from __future__ import annotations

import contextlib
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from . import kernel
from .names import COORDS, KNEES
from .objective import cost_terms, effort_window
from .physics import LEGACY, Physics
from .preset import Preset, objective_for
from .simulator import DEFAULT_TIMESTEP, BatchResult, BatchSimulator, default_threads

# Idle simulators by (n, timestep, physics): a simulator is checked out by one thread at a time, so two
# evaluate_batch calls running at once in one process (two chunks on a Dask worker) never share one.
_SIMS: dict[tuple, list[BatchSimulator]] = {}
_SIMS_LOCK = threading.Lock()


@dataclass
class Evaluation:
    """Per-candidate outcome of evaluate_batch; arrays of shape (N,)."""

    cost: np.ndarray
    j_vel: np.ndarray
    j_act: np.ndarray
    distance: np.ndarray   # m
    t_sim: np.ndarray      # s
    effort: np.ndarray
    status: np.ndarray     # kernel status codes
    late_distance: np.ndarray | None = None  # m: COM x travel over [late_from, end] (evaluate_batch), else None
    com_track: np.ndarray | None = None  # (N, S) m: whole-body COM x every TRACK_DT s from t = 0, NaN once ended
    knee_track: np.ndarray | None = None  # (N, S') rad: peak knee angle of either leg per TRACK_DT window from t = 0, NaN once ended
    scuffs: np.ndarray | None = None  # (N,) foot contacts shorter than simulator.SCUFF_MAX from SCUFF_FROM s on

    @property
    def fell(self) -> np.ndarray:
        return (self.status == kernel.FELL) | (self.status == kernel.DIVERGED)

    @property
    def lasted(self) -> np.ndarray:
        """Ran the whole duration without a fall. Not t_sim >= duration: the simulation runs the nearest whole
        number of steps, so at a step that does not divide the duration (0.9 ms into 30 s) a survivor can end
        a fraction of a step short of it."""
        return self.status == kernel.DONE

    @property
    def diverged(self) -> np.ndarray:
        return self.status == kernel.DIVERGED


@contextlib.contextmanager
def simulator(n: int, timestep: float, physics: Physics = LEGACY) -> Iterator[BatchSimulator]:
    """A single-threaded BatchSimulator of n simulations on `physics`, this thread's alone until the
    block ends; idle ones are kept for reuse (building one compiles a batch)."""
    key = (n, float(timestep), physics)
    with _SIMS_LOCK:
        idle = _SIMS.setdefault(key, [])
        sim = idle.pop() if idle else None
    if sim is None:
        sim = BatchSimulator(n, timestep=timestep, nthread=1, physics=physics)
    try:
        yield sim
    finally:
        with _SIMS_LOCK:
            _SIMS[key].append(sim)


_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def _pool(n: int) -> ThreadPoolExecutor:
    """The shared pool of n shard threads (one per size, created once)."""
    with _POOLS_LOCK:
        if n not in _POOLS:
            _POOLS[n] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="reflexcore-shard")
        return _POOLS[n]


TRACK_DT = 0.5  # s: interval of Evaluation.com_track (every 500 steps at 1 ms)


def first_window_after(t: float) -> int:
    """The first column of Evaluation.knee_track whose window ((j-1), j] x TRACK_DT starts at or after t (s)."""
    return int(np.ceil(t / TRACK_DT)) + 1


KNEE_DT = 0.01  # s: sampling interval of the knee angles behind Evaluation.knee_track


def shards(n: int, k: int) -> list[slice]:
    """Split n candidates into k contiguous, nearly equal shards."""
    k = max(1, min(k, n))
    edges = np.linspace(0, n, k + 1).round().astype(int)
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def run_population(P, coords, velocities, *, t_end: float, effort_window, timestep: float, nthread: int,
                   late_from: float | None = None, physics: Physics = LEGACY):
    """Simulate every row of P to the end, one shard per thread (MuJoCo and our kernel release the GIL).

    Shards step independently, so no thread waits for another at every step; each simulation is
    deterministic and independent of its shard, so results never depend on nthread. With late_from
    (s, < t_end) it also returns how far the whole-body COM moves (x, m) from that time to the end
    ((N,); 0 for a simulation that ended before it): what gait.analyze's velocity measures, on the
    limit cycle and without the start-up transient that the objective's d includes. Returns
    (BatchResult, late travel or None, COM track (N, S): x (m) every TRACK_DT s, knee track (N, S): the
    peak knee angle (rad, OpenSim's sign: > 0 is hyperextension) of either leg in each TRACK_DT window,
    sampled every KNEE_DT s; both NaN once ended).
    """
    parts = shards(P.shape[0], nthread)
    C = np.broadcast_to(np.asarray(coords, float), (P.shape[0], len(COORDS)))
    V = np.broadcast_to(np.asarray(velocities, float), (P.shape[0], len(COORDS)))

    def one(sl):
        with simulator(sl.stop - sl.start, timestep, physics) as sim:
            sim.reset(P[sl], C[sl], V[sl], t_end=t_end, effort_window=effort_window, record_dt=None)
            return _track(sim, late_from)

    if len(parts) == 1:
        results = [one(parts[0])]
    else:
        results = list(_pool(len(parts)).map(one, parts))
    cat = lambda name: np.concatenate([getattr(r[0], name) for r in results])
    res = BatchResult(cat("status"), cat("t_sim"), cat("distance"), cat("effort"),
                      [m for r in results for m in r[0].messages], cat("scuffs"))
    late = None if late_from is None else np.concatenate([r[1] for r in results])
    return res, late, np.concatenate([r[2] for r in results]), np.concatenate([r[3] for r in results])


def _track(sim: BatchSimulator, late_from: float | None):
    """Run sim to the end, sampling the whole-body COM x every TRACK_DT s and the knee angles every
    KNEE_DT s (kept as each TRACK_DT window's peak; NaN once a simulation has ended) and, with
    late_from, the COM's travel from then on. Stepping in pieces changes no result."""
    total = int(round(sim.t_end / sim.dt))
    every = int(round(TRACK_DT / sim.dt))
    kevery = max(1, int(round(KNEE_DT / sim.dt)))
    late_step = None if late_from is None else int(round(late_from / sim.dt))
    marks = sorted(set(range(every, total + 1, every)) | set(range(kevery, total + 1, kevery))
                   | ({late_step} if late_step is not None else set()))
    root = sim.lay.root_body
    knees = sim.lay.qpos_adr[list(KNEES)]
    track = np.full((sim.nsim, total // every + 1), np.nan)
    knee = np.full((sim.nsim, -(-total // every) + 1), np.nan)  # a last, shorter window counts too
    track[:, 0] = sim.com[:, root, 0]
    knee[:, 0] = sim.qpos[:, knees].max(axis=1)
    x_late, k = None, 0
    for mark in marks:
        sim.step(mark - k)
        k = mark
        if mark == late_step:
            x_late = sim.com[:, root, 0].copy()  # a simulation that has ended keeps its last state
        alive = sim.kstep == k
        if mark % kevery == 0:
            w = -(-mark // every)  # the window (w-1, w] x TRACK_DT this sample belongs to
            knee[alive, w] = np.fmax(knee[alive, w], sim.qpos[:, knees][alive].max(axis=1))
        if mark % every == 0:
            track[alive, mark // every] = sim.com[alive, root, 0]
    res = sim.run()
    return res, (None if x_late is None else sim.com[:, root, 0] - x_late), track, knee


def evaluate_batch(params, preset: Preset, *, duration: float | None = None, timestep: float = DEFAULT_TIMESTEP,
                   nthread: int | None = None, coords=None, velocities=None,
                   late_from: float | None = None) -> Evaluation:
    """J of every row of params (N, 71), each simulated from the preset's initial state to t_max or a fall.

    A simulation that diverges ends as a fall (status DIVERGED) and is scored like one; nothing raises.
    late_from (s, in (0, t_max)): also measure the COM's travel from that time on (Evaluation.late_distance).
    """
    P = np.atleast_2d(np.asarray(params, float))
    obj = objective_for(preset, duration)
    if late_from is not None and not 0 < late_from < obj.t_max:
        raise ValueError(f"late_from = {late_from} out of range (0, t_max = {obj.t_max:g}) s")
    res, late, track, knee = run_population(P, preset.qpos_si() if coords is None else coords,
                               preset.qvel_si() if velocities is None else velocities, t_end=obj.t_max,
                               effort_window=effort_window(obj.t_max), timestep=timestep,
                               nthread=nthread or default_threads(), late_from=late_from, physics=preset.physics)
    j, jv, ja = cost_terms(res.distance, res.t_sim, res.effort, obj)
    return Evaluation(np.atleast_1d(j), np.atleast_1d(jv), np.atleast_1d(ja), res.distance, res.t_sim, res.effort,
                      res.status, late, track, knee, res.scuffs)
