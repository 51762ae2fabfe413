"""Orbital stability of a gait: how a tiny initial-state perturbation grows from stride to stride.

Two twins start from one initial state with velocities v +- eps e (e a unit vector, one per
candidate). At every right-foot heel strike (gait.contact, chatter filtered, interpolated to the
GRF crossing) their states are compared. The robust (Theil-Sen) slope of log(distance) over the
heel strikes estimates log|mu|, mu the dominant Floquet multiplier of the stride-to-stride map:
< 0 for a limit cycle that pulls perturbations back, > 0 for one whose survival is trajectory luck.
A section (heel strikes), not the distance at equal times, removes the phase shift that a stable
cycle keeps forever. Only strides before the distance first exceeds `cap` count (linear regime).
Meaningful for hops; for our walkers, swing-foot scuffs add heel strikes at other phases (README).
start_basin asks a coarser question: does the gait survive from starts perturbed by a small but finite
amount (0.005-0.05 m/s, rad/s), or only from its one designed state? parameter_neighbourhood asks it of
the 71 gains: how long do the neighbours that a CMA-ES step of size sigma would sample survive?
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass

import numpy as np

from . import pathway
from .evaluate import evaluate_batch
from .gait import CONTACT_THRESHOLD_BW, contact, heel_strikes
from .names import COORDS, TRANSLATIONAL
from .objective import effort_window
from .preset import objective_for

# Section state: coordinates except pelvis_tx (translation is neutral), and velocities x 0.1 s.
_Q = [i for i, c in enumerate(COORDS) if c != "pelvis_tx"]
VELOCITY_SCALE = 0.1  # s: a velocity difference of 1 rad/s weighs as 0.1 rad
EPS = 1e-4            # rad/s (m/s): size of the twins' initial-velocity perturbation
# rad/s: preset_twins measures a probe again at the next size where its twins leave the linear regime (pass
# CAP) before MIN_STRIDES heel strikes: walk_fwd's twins jump 0.2-0.4 apart within three strides at 1e-4 and
# then stay bounded, while at 1e-6 they stay in the linear regime (a threshold the larger probe crosses).
EPS_LADDER = (EPS, 1e-6)
CAP = 0.2             # section distance where the linear regime ends
NO_ESTIMATE = 3.0     # slope reported with fewer than MIN_STRIDES comparable touchdowns (unknown: rank as unstable)
MIN_STRIDES = 4
NO_RESIDUAL = 1.0     # cycle_residual reported with too few strides (a fall: rank as far from a cycle)


def touchdown_states(time, coords, velocities, grf_y, threshold_n: float) -> np.ndarray:
    """(K, 17) section states at every heel strike of gait.contact (chatter filtered, so one per
    stride), interpolated to where grf_y (N) crosses threshold_n; time (T,) s, coords/velocities
    (T, 9) in COORDS order."""
    g = np.asarray(grf_y, float)
    h = heel_strikes(contact(time, g, threshold_n))
    X = np.concatenate([np.asarray(coords, float)[:, _Q], VELOCITY_SCALE * np.asarray(velocities, float)], axis=1)
    if h.size == 0:
        return X[:0]
    lo, hi = g[h - 1], g[h]
    w = np.where((lo < threshold_n) & (hi > lo), (threshold_n - lo) / np.where(hi > lo, hi - lo, 1.0), 1.0)
    w = np.clip(w, 0.0, 1.0)[:, None]
    return X[h - 1] * (1.0 - w) + X[h] * w


def growth_per_stride(states_a: np.ndarray, states_b: np.ndarray, cap: float = CAP) -> float:
    """Slope of log ||a_k - b_k|| over touchdowns k >= 1 (the first touchdown is skipped as transient),
    up to the first k where the distance exceeds cap; NO_ESTIMATE if fewer than MIN_STRIDES remain.
    The slope is Theil-Sen's (median of all pairwise slopes): a contact event that lands one time
    step earlier in one twin makes a one-stride jump that a least-squares fit would read as growth."""
    n = min(len(states_a), len(states_b))
    d = np.linalg.norm(states_a[:n] - states_b[:n], axis=1)[1:]
    over = np.flatnonzero(d > cap)
    d = d[: over[0] if over.size else d.size]
    if d.size < MIN_STRIDES or np.any(d <= 0):
        return NO_ESTIMATE
    i, j = np.triu_indices(d.size, 1)
    return float(np.median((np.log(d[j]) - np.log(d[i])) / (j - i)))


def cycle_residual(states: np.ndarray) -> float:
    """RMS of the stride-to-stride change ||x_{k+1} - x_k|| of the section state over touchdowns
    k >= 1 (section units: rad, m, 0.1 s x rad/s): 0 on a period-1 limit cycle. It sees what the
    twins cannot, a drift both share (a hop that holds its trunk pitch for a few hops, then tips
    forward). NO_RESIDUAL with fewer than 3 changes."""
    dx = np.linalg.norm(np.diff(np.asarray(states, float)[1:], axis=0), axis=1)
    return float(np.sqrt(np.mean(dx ** 2))) if dx.size >= 3 else NO_RESIDUAL


@dataclass
class Twins:
    """Outcome of twin_growth, arrays of shape (N,)."""

    growth: np.ndarray    # growth_per_stride (log|mu| per stride)
    survival: np.ndarray  # s, when the first of the two twins fell (t_end if neither did)
    residual: np.ndarray  # cycle_residual of the first twin
    eps: np.ndarray       # rad/s (m/s), the probe's size


def probe_seeds(params) -> np.ndarray:
    """(N,) a probe seed per row of params, from the bytes of its values: deterministic for a candidate,
    different between candidates. A search scored with one fixed probe direction learned to hide its
    growth from that direction (hop_fwd: growth 0.10 along it, 1.10 along another)."""
    P = np.atleast_2d(np.asarray(params, float))
    return np.array([int.from_bytes(hashlib.sha256(row.tobytes()).digest()[:4], "little") for row in P])


def twin_growth(sim, params, coords, velocities, t_end: float, *, eps: float = EPS, seed=0) -> Twins:
    """Twins of every row of params (N, 71) from one initial state, simulated as 2N runs on `sim`
    (a BatchSimulator of nsim = 2N) to t_end (s) or a fall. seed: of the probe direction, one for
    all rows or one per row (e.g. probe_seeds(params))."""
    P = np.atleast_2d(np.asarray(params, float))
    n = P.shape[0]
    if sim.nsim != 2 * n:
        raise ValueError(f"simulator has {sim.nsim} simulations, need 2 x {n}")
    seeds = np.broadcast_to(np.asarray(seed, dtype=np.int64), (n,))
    E = np.stack([np.random.RandomState(int(k)).randn(len(COORDS)) for k in seeds])
    E *= eps / np.linalg.norm(E, axis=1, keepdims=True)
    v = np.asarray(velocities, float)
    V = np.concatenate([v + E, v - E])
    sim.reset(np.concatenate([P, P]), coords, V, t_end=t_end, effort_window=effort_window(t_end), record_dt=0.01)
    sim.run()
    th = CONTACT_THRESHOLD_BW * sim.lay.body_weight

    def states(i):
        r = sim.rollout(i)
        return touchdown_states(r.time, r.coords, r.velocities, r.grf[:, 0, 1], th)
    a = [states(i) for i in range(n)]
    growth = np.array([growth_per_stride(a[i], states(n + i)) for i in range(n)])
    return Twins(growth, np.minimum(sim.t_sim[:n], sim.t_sim[n:]), np.array([cycle_residual(x) for x in a]),
                 np.full(n, float(eps)))


def growth_bound(t_end: float, stride_duration: float) -> float:
    """The 30 s bound (for t_end = 30): the growth per stride (e-folds) at which double-precision
    round-off of the state (2.2e-16) reaches order 1 within t_end s of strides of stride_duration s.
    A gait that grows faster cannot run t_end from its own start whatever its parameters."""
    return math.log(1.0 / np.finfo(float).eps) * stride_duration / t_end


def preset_twins(preset, t_end: float, *, probes: int = 3, nthread: int | None = None,
                 ladder: tuple[float, ...] = EPS_LADDER) -> Twins:
    """twin_growth of a preset's parameters from its own start on its own physics, one twin pair along
    each probe direction of seeds 0 .. probes-1 (the gait rows' stability report), at ladder[0]; a probe
    with no estimate (too few strides inside the linear regime) is run again along the same direction
    at each next size of the ladder until one measures it (Twins.eps says which)."""
    from .simulator import BatchSimulator
    P = np.repeat(np.asarray(preset.params, float)[None], probes, axis=0)
    seeds = np.arange(probes)

    def twins(rows, eps):
        sim = BatchSimulator(2 * int(rows.sum()), nthread=nthread, physics=preset.physics)
        return twin_growth(sim, P[rows], preset.qpos_si(), preset.qvel_si(), t_end, eps=eps, seed=seeds[rows])
    tw = twins(np.ones(probes, bool), ladder[0])
    for eps in ladder[1:]:
        redo = tw.growth >= NO_ESTIMATE
        if not redo.any():
            break
        again = twins(redo, eps)
        for f in dataclasses.fields(Twins):
            getattr(tw, f.name)[redo] = getattr(again, f.name)
    return tw


def perturbed_start(preset, dv):
    """The preset with its initial velocities + dv ((9,) in COORDS order; m/s and rad/s)."""
    vel = {c: preset.init_velocities[c] + (d if c in TRANSLATIONAL else math.degrees(d)) for c, d in zip(COORDS, dv)}
    return dataclasses.replace(preset, init_velocities=vel)


def start_basin(preset, params, noise: float, *, n: int = 8, t_end: float = 10.0, seed: int = 99,
                nthread: int = 1) -> np.ndarray:
    """(n,) s: when params fall (t_end if not) from n starts whose initial velocities are perturbed by
    noise x standard normal (m/s, rad/s): whether a gait settles from near its designed start
    or only from that exact state."""
    short = dataclasses.replace(preset, objective=objective_for(preset, t_end))
    P = np.asarray(params, float)[None, :]
    return np.array([evaluate_batch(P, perturbed_start(short, d), nthread=nthread).t_sim[0]
                     for d in np.random.RandomState(seed).randn(n, len(COORDS)) * noise])


def neighbours(params, sigma: float, n: int, seed: int) -> np.ndarray:
    """(n, 71): the draws params + sigma x RandomState(seed).randn(n, 71) (parameter units), clipped to the bounds."""
    return pathway.clip_vector(np.asarray(params, float) + sigma * np.random.RandomState(seed).randn(n, pathway.N_PARAMS))


def neighbour_fall_times(preset, params, sigma: float, *, n: int, t_end: float, seed: int,
                         nthread: int | None = 1) -> np.ndarray:
    """(n,) s, in draw order: when the neighbours(params, sigma, n, seed) fall from the preset's start
    (t_end if not)."""
    return evaluate_batch(neighbours(params, sigma, n, seed), preset, duration=float(t_end), nthread=nthread).t_sim


def parameter_neighbourhood(preset, params, sigma: float, *, n: int = 48, t_end: float = 30.0, seed: int = 1,
                            nthread: int = 1) -> np.ndarray:
    """(n,) s, sorted: neighbour_fall_times. A lengthening search samples exactly such
    neighbours: if even at sigma 0.002 they all fall long before the centre does, the centre's survival
    is a lucky trajectory and ranking by survival only selects luckier ones (README, hop provenance)."""
    return np.sort(neighbour_fall_times(preset, params, sigma, n=n, t_end=t_end, seed=seed, nthread=nthread))
