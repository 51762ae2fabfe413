"""Orbital stability of a gait: how a tiny initial-state perturbation grows from stride to stride.

Two twins start from one initial state with velocities v +- eps e (e a fixed unit vector). At every
touchdown of the right foot (vertical GRF rising through 5 % body weight, interpolated between
record samples) their states are compared. The robust (Theil-Sen) slope of log(distance) over the
touchdown count estimates log|mu|, mu the dominant Floquet multiplier of the stride-to-stride map:
< 0 for a limit cycle that pulls perturbations back, > 0 for one whose survival is trajectory luck.
A section (touchdowns), not the distance at equal times, removes the phase shift that a stable
cycle keeps forever. Only strides before the distance first exceeds `cap` count (linear regime).
"""
from __future__ import annotations

import numpy as np

from . import kernel
from .gait import CONTACT_THRESHOLD_BW
from .names import COORDS
from .objective import effort_window

# Section state: coordinates except pelvis_tx (translation is neutral), and velocities x 0.1 s.
_Q = [i for i, c in enumerate(COORDS) if c != "pelvis_tx"]
VELOCITY_SCALE = 0.1  # s: a velocity difference of 1 rad/s weighs as 0.1 rad
EPS = 1e-4            # rad/s (m/s): size of the twins' initial-velocity perturbation
CAP = 0.2             # section distance where the linear regime ends
NO_ESTIMATE = 3.0     # slope reported with fewer than MIN_STRIDES comparable touchdowns (unknown: rank as unstable)
MIN_STRIDES = 4


def touchdown_states(coords, velocities, grf_y, threshold_n: float) -> np.ndarray:
    """(K, 17) section states at every upward crossing of grf_y (N) through threshold_n, linearly
    interpolated between samples; coords/velocities (T, 9) in COORDS order."""
    g = np.asarray(grf_y, float)
    up = np.flatnonzero((g[:-1] < threshold_n) & (g[1:] >= threshold_n))
    X = np.concatenate([np.asarray(coords, float)[:, _Q], VELOCITY_SCALE * np.asarray(velocities, float)], axis=1)
    w = ((threshold_n - g[up]) / (g[up + 1] - g[up]))[:, None]
    return X[up] * (1.0 - w) + X[up + 1] * w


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


def twin_growth(sim, params, coords, velocities, t_end: float, *, eps: float = EPS,
                seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(growth_per_stride, survival time of the first twin to fall, s) of every row of params (N, 71)
    from one initial state, simulated as 2N twins on `sim` (a BatchSimulator of nsim = 2N) to t_end
    (s) or a fall."""
    P = np.atleast_2d(np.asarray(params, float))
    n = P.shape[0]
    if sim.nsim != 2 * n:
        raise ValueError(f"simulator has {sim.nsim} simulations, need 2 x {n}")
    e = np.random.RandomState(seed).randn(len(COORDS))
    e *= eps / np.linalg.norm(e)
    v = np.asarray(velocities, float)
    V = np.concatenate([np.broadcast_to(v + e, (n, v.size)), np.broadcast_to(v - e, (n, v.size))])
    sim.reset(np.concatenate([P, P]), coords, V, t_end=t_end, effort_window=effort_window(t_end), record_dt=0.01)
    sim.run()
    th = CONTACT_THRESHOLD_BW * sim.lay.body_weight

    def states(i):
        rec = sim.rec[i, : int(sim.rec_i[i])]
        return touchdown_states(rec[:, kernel.REC_Q:kernel.REC_Q + 9], rec[:, kernel.REC_QD:kernel.REC_QD + 9],
                                rec[:, kernel.REC_GRF + 1], th)
    growth = np.array([growth_per_stride(states(i), states(n + i)) for i in range(n)])
    return growth, np.minimum(sim.t_sim[:n], sim.t_sim[n:])
