"""The optimisation objective J of Bunz et al. (2025), section 4, plus the distance, effort and fall conventions.

    J      = w_vel J_vel + w_act J_act
    J_vel  =  d / t_max                                  sv = -1 (maximise backward speed)
              |1 - v_mean / v_tgt| + 1 - t_sim / t_max   sv =  0 (reach the target speed)
             -d / t_max                                  sv = +1 (maximise forward speed)
    v_mean = d / max(t_sim, 2 s)
    J_act  = effort / max(|d|, D_MIN),   effort = integral over [t_max/3, 2 t_max/3] of sum_i a_i^3 dt

Departures from the printed formula, all for finite, sign-safe costs:
- J_act divides by |d|, not d: a backward walker (sv = 0, v_tgt < 0, d < 0) would otherwise earn a
  NEGATIVE effort term, i.e. be rewarded for spending effort.
- |d| is floored at D_MIN = 1 mm: a candidate that does not move gets the finite (large) penalty
  effort / 1 mm instead of inf/NaN. With w_act == 0 the term is exactly 0 whatever d is.
- Any non-finite input (a blown-up simulation) gives J = PENALTY (1e9) instead of NaN.
"""
from __future__ import annotations

import numpy as np

from .preset import Objective

FALL_HEIGHT = 0.5  # m: whole-body COM y below this is a fall; the simulation ends, t_sim = fall time
V_MEAN_T_MIN = 2.0  # s: v_mean = d / max(t_sim, 2)
D_MIN = 1e-3  # m: floor of |d| in J_act
PENALTY = 1e9  # J for non-finite inputs
WINDOW_EPS = 1e-9  # s: the effort window is [t_max/3 - eps, 2 t_max/3 - eps), robust to k*dt rounding

# Table 3 of Bunz et al. (2025): the objective each gait was optimised on (simulated 30 s).
TABLE3: dict[str, Objective] = {
    "walk_fwd": Objective(w_vel=100.0, v_tgt=1.2, sv=0, w_act=1000.0, t_max=30.0),
    "walk_bkw": Objective(w_vel=100.0, v_tgt=-1.2, sv=0, w_act=1000.0, t_max=30.0),
    "hop_fwd": Objective(w_vel=100.0, v_tgt=None, sv=1, w_act=0.0, t_max=30.0),
    "hop_bkw": Objective(w_vel=100.0, v_tgt=None, sv=-1, w_act=0.0, t_max=30.0),
    "run": Objective(w_vel=100.0, v_tgt=None, sv=1, w_act=0.0, t_max=30.0),
}


def effort_window(t_max: float) -> tuple[float, float]:
    """(lo, hi) s: a step k counts in the effort iff lo <= t_k < hi, lo = t_max/3 - eps, hi = 2 t_max/3 - eps.

    The eps (1e-9 s) makes t_k = k*dt land on the intended side of the edges despite rounding:
    with dt = 2 ms and t_max = 30, step 5000 (t = 10 s) counts and step 10000 (t = 20 s) does not."""
    return t_max / 3.0 - WINDOW_EPS, 2.0 * t_max / 3.0 - WINDOW_EPS


def effort_integral(time, activation, t_max: float) -> float:
    """Integral over [t_max/3, 2 t_max/3] of sum_i a_i^3 dt from recorded arrays, by the left
    rectangle rule that a per-step kernel accumulation gives.

    time (T,) s: t_k at the START of step k; activation (T, M): a(t_k), the activation at that
    time (before the step's update). Each sample k with t_k in effort_window(t_max) adds
    (t_{k+1} - t_k) * sum_i a_i(t_k)^3; the last sample (the end state, from which no step starts)
    adds nothing. A kernel doing `if lo <= t_k < hi: effort += dt * sum(a_k**3)` matches exactly."""
    t = np.asarray(time, dtype=float)
    a = np.asarray(activation, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if t.ndim != 1 or a.shape[0] != t.shape[0]:
        raise ValueError(f"time (T,) and activation (T, M) disagree: {t.shape} vs {a.shape}")
    if t.size < 2:
        return 0.0
    lo, hi = effort_window(t_max)
    w = np.append(np.diff(t), 0.0)
    inside = (t >= lo) & (t < hi)
    return float(np.sum(w[inside] * np.sum(a[inside] ** 3, axis=1)))


def distance(segment_x_start, segment_x_end):
    """The paper's d (m): horizontal displacement of 'the segment closest to the origin'.

    Read as: per segment k, dx_k = x_k(end) - x_k(start) of its COM; d = the dx_k of smallest
    |dx_k|, signed (first one on ties). Taking the segment nearest the WORLD origin instead would
    penalise a start with a foot ahead of the pelvis and reward one with a foot behind it. The
    reading keeps the paper's intent: a torso lunging forward does not count, the laggard does.
    Arrays (..., K); returns float or (...) array."""
    x0 = np.asarray(segment_x_start, dtype=float)
    x1 = np.asarray(segment_x_end, dtype=float)
    dx = x1 - x0
    k = np.argmin(np.abs(dx), axis=-1)
    d = np.take_along_axis(dx, np.expand_dims(k, -1), axis=-1)[..., 0]
    return float(d) if d.ndim == 0 else d


def is_fall(com_y) -> bool | np.ndarray:
    """True where the whole-body COM height (m) is below FALL_HEIGHT."""
    r = np.asarray(com_y, dtype=float) < FALL_HEIGHT
    return bool(r) if r.ndim == 0 else r


def cost_terms(d, t_sim, effort, obj: Objective):
    """(J, J_vel, J_act) for d (m), t_sim (s), effort (integral of sum a^3, s); arrays broadcast.

    Non-finite entries give J = PENALTY (their J_vel, J_act are NaN)."""
    d = np.asarray(d, dtype=float)
    t_sim = np.asarray(t_sim, dtype=float)
    effort = np.asarray(effort, dtype=float)
    t_max = float(obj.t_max)
    with np.errstate(invalid="ignore", over="ignore"):
        if obj.sv == -1:
            j_vel = d / t_max
        elif obj.sv == 1:
            j_vel = -d / t_max
        elif obj.sv == 0:
            v_mean = d / np.maximum(t_sim, V_MEAN_T_MIN)
            j_vel = np.abs(1.0 - v_mean / obj.v_tgt) + 1.0 - t_sim / t_max
        else:
            raise ValueError(f"sv = {obj.sv} not in {{-1, 0, 1}}")
        if obj.w_act == 0:
            j_act = np.where(np.isfinite(effort), 0.0, np.nan)
        else:
            j_act = effort / np.maximum(np.abs(d), D_MIN)
        j = obj.w_vel * j_vel + obj.w_act * j_act
        bad = ~(np.isfinite(d) & np.isfinite(t_sim) & np.isfinite(effort) & np.isfinite(j))
        j = np.where(bad, PENALTY, j)
    shape = np.broadcast_shapes(d.shape, t_sim.shape, effort.shape)
    j, j_vel, j_act = (np.broadcast_to(x, shape) for x in (j, j_vel, j_act))
    if j.ndim == 0:
        return float(j), float(j_vel), float(j_act)
    return j.copy(), j_vel.copy(), j_act.copy()


def cost(d, t_sim, effort, obj: Objective):
    """J = w_vel J_vel + w_act J_act (Bunz et al. 2025, section 4; see module notes); float or array."""
    return cost_terms(d, t_sim, effort, obj)[0]
