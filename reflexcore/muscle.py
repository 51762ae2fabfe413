"""Hyfydy `muscle_force_m2012fast` muscle (Millard 2013 damped equilibrium, elastic tendon) and activation.

Curves (the paper's Methods and the Hyfydy manual): normalised fibre length l = L/l_opt, normalised fibre
velocity v = (dL/dt)/(v_max l_opt) with v_max = 10 /s (v < 0 shortening), tendon strain
e = (l_t - l_s)/l_s.

    F_T = F_max (260.972 e^2 + 7.9706 e)                       (e > 0, else 0)
    F_M = F_max (a f_L(l) f_V(v) + f_P(l) + beta v) cos(alpha)   (along the tendon, beta = 0.1)

Pennation with constant fibre width w = l_opt sin(alpha_opt): sin(alpha) = w/L, fibre length along
the tendon sqrt(L^2 - w^2), tendon length l_t = l_mt - sqrt(L^2 - w^2).

Numerical choices (all in SI: m, s, N, rad):

* Fibre state L (m) is advanced by backward Euler: L_{n+1} solves F_T(L) = F_M(a_{n+1}, L,
  v = (L - L_n)/(dt v_max l_opt)). The residual R(L) = (F_T - F_M)/F_max is continuous and, for
  dt <= ~3 ms away from the pennation limit, strictly decreasing in L (the damping term alone
  contributes beta/(dt v_max) >= 3.3 per unit l, more than the steepest descending active slope
  1.68 * 1.6), so the root is unique. Where monotonicity could fail the solver still returns a
  sign change of R. It is found by safeguarded Newton ("rtsafe"): every evaluated point shrinks a bracket
  [lo, hi] by the sign of R; a Newton step that leaves the bracket (or has a non-negative slope) is
  replaced by bisection (or, while a bound of the admissible range is still unevaluated, by a jump to
  that bound). This cannot diverge. It iterates to |R| <= 1e-10 (i.e. 1e-10 F_max): measured mean
  3.5 residual evaluations per step (max 8) when started from the previous step's velocity
  (`v_guess`), 5.7 when started at v = 0; at most _MAXIT = 100 (bisection alone reaches 1e-15 l_opt
  in ~50).
* Admissible fibre lengths: L in [L_min, L_max] with L_min = max(0.3 l_opt, w / sin(alpha_max)),
  alpha_max = acos(0.1) (84.26 deg, OpenSim's default maximum pennation, so cos(alpha) >= 0.1), and
  L_max = 2 l_opt (f_P(2) = 2.35). If the root lies outside, L is clamped to the bound and the
  returned force is the tendon force there (then F_T != F_M). L never becomes NaN for finite inputs.
* Static equilibrium (v = 0, OpenSim equilibrateMuscles with zero velocity): the root of
  F_T = F_max (a f_L + f_P) cos(alpha) by the same safeguarded Newton, both ends of the bracket
  evaluated first, to |R| <= 1e-12. If the tendon is slack (l_mt short), every L with l_t <= l_s
  and zero fibre force is an equilibrium; we choose consistently the fibre length at which the
  tendon is exactly at its slack length, L* = sqrt((l_mt - l_s)^2 + w^2) (the smallest such L),
  clamped to L_min (where F_M = a f_L(L_min) cos(alpha) is then tiny, < 0.01 F_max for these models).
* Activation: OpenSim's da/dt = (u - a)/tau, tau = 0.01 (0.5 + 1.5 a) if u > a else
  0.04 / (0.5 + 1.5 a), u and a clamped to [0.01, 1], u held constant over the step. Updated by the
  exact exponential for a frozen tau, a' = u + (a - u) exp(-dt/tau), with tau evaluated at the
  midpoint (a + a_pred)/2 of a first such step with tau(a) (predictor-corrector, second order; the
  plain start-of-step tau is only first order: 0.6 ms early on the 10.6 ms rise at dt = 1 ms).
  Any positive tau keeps a' between a and u, so the update is unconditionally stable and bounded.

Batch kernels loop over (N sims, M muscles) in compiled code, serially (the caller decides threads).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

# --- constants ---------------------------------------------------------------------------------
C_T1 = 260.972          # tendon quadratic coefficient
C_T2 = 7.9706           # tendon linear coefficient
C_P1 = 1.08027          # passive cubic coefficient
C_P2 = 1.27368          # passive square coefficient
FL_LO = 0.46899         # active force-length support (normalised length)
FL_HI = 1.80528
BETA = 0.1              # fibre damping (Hyfydy xi)
VMAX = 10.0             # max contraction velocity, l_opt/s
A_MIN = 0.01            # minimum activation / excitation
TAU_ACT = 0.01          # s (OpenSim form)
TAU_DEACT = 0.04        # s (OpenSim form)
HYFYDY_ACT_RATE = 100.0    # 1/s: c1 + c2 of Hyfydy's da/dt = (u - a)(c1 u + c2), the paper's 0.01 s
HYFYDY_DEACT_RATE = 25.0   # 1/s: c2, the paper's 0.04 s
ACT_HYFYDY, ACT_OPENSIM = 0, 1  # activation-dynamics codes of the kernel
ACTIVATION_CODES = {"hyfydy": ACT_HYFYDY, "opensim": ACT_OPENSIM}
COS_ALPHA_MIN = 0.1     # cos of the maximum pennation angle (OpenSim default acos(0.1))
SIN_ALPHA_MAX = float(np.sqrt(1.0 - COS_ALPHA_MIN ** 2))
L_MIN_NORM = 0.3        # lower fibre length bound, l_opt units (also bounded by pennation)
L_MAX_NORM = 2.0        # upper fibre length bound, l_opt units
STEP_TOL = 1e-10        # |F_T - F_M| / F_max for the backward-Euler step
EQ_TOL = 1e-12          # same, for static equilibrium
_MAXIT = 100


# --- parameters --------------------------------------------------------------------------------
@dataclass(frozen=True)
class MuscleParams:
    """Per-muscle parameters, arrays of shape (M,) float64: fmax (N), lopt (m), lslack (m), alpha_opt (rad)."""

    names: tuple[str, ...]
    fmax: np.ndarray
    lopt: np.ndarray
    lslack: np.ndarray
    alpha_opt: np.ndarray

    def __post_init__(self):
        names = tuple(str(n) for n in self.names)
        object.__setattr__(self, "names", names)
        if len(set(names)) != len(names):
            raise ValueError(f"MuscleParams: duplicate names in {names}")
        for field in ("fmax", "lopt", "lslack", "alpha_opt"):
            arr = np.array(getattr(self, field), dtype=np.float64).reshape(-1)
            if arr.shape != (len(names),):
                raise ValueError(f"MuscleParams.{field}: shape {arr.shape}, expected ({len(names)},)")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"MuscleParams.{field}: non-finite values")
            arr.setflags(write=False)
            object.__setattr__(self, field, arr)
        for field in ("fmax", "lopt", "lslack"):
            if np.any(getattr(self, field) <= 0):
                raise ValueError(f"MuscleParams.{field}: must be > 0")
        if np.any(self.alpha_opt < 0) or np.any(self.alpha_opt >= np.arccos(COS_ALPHA_MIN)):
            raise ValueError("MuscleParams.alpha_opt: must be in [0, acos(0.1)) rad")

    @property
    def width(self) -> np.ndarray:
        """Constant fibre width l_opt sin(alpha_opt), m."""
        return self.lopt * np.sin(self.alpha_opt)

    @property
    def vmax_abs(self) -> np.ndarray:
        """Maximum contraction velocity v_max l_opt, m/s."""
        return VMAX * self.lopt

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Position of muscle `name`; ValueError naming the allowed names if unknown."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"unknown muscle {name!r}; allowed: {', '.join(self.names)}") from None

    def subset(self, names) -> "MuscleParams":
        """Parameters of the muscles `names` (in that order)."""
        if isinstance(names, str):
            names = (names,)
        idx = [self.index(n) for n in names]
        return MuscleParams(tuple(self.names[i] for i in idx), self.fmax[idx], self.lopt[idx],
                            self.lslack[idx], self.alpha_opt[idx])


# --- normalised curves (scalar, numba) ---------------------------------------------------------
@njit(cache=True)
def f_l(l):
    """Active force-length multiplier at normalised fibre length l (L/l_opt)."""
    if l <= FL_LO or l >= FL_HI:
        return 0.0
    d = l - 1.0
    return 1.5 * d * d * d - 2.75 * d * d + 1.0


@njit(cache=True)
def f_v(v):
    """Force-velocity multiplier at normalised fibre velocity v (v < 0 shortening); 1.6 as v -> inf."""
    if v <= -1.0:
        return 0.0
    if v < 0.0:
        return 0.227 * (v + 1.0) / (0.227 - v)
    return (1.6 * v + 0.110) / (0.110 + v)


@njit(cache=True)
def f_p(l):
    """Passive fibre force (F_max units) at normalised length l."""
    if l <= 1.0:
        return 0.0
    d = l - 1.0
    return C_P1 * d * d * d + C_P2 * d * d


@njit(cache=True)
def tendon_force_norm(e):
    """Tendon force (F_max units) at strain e = (l_t - l_s)/l_s; 0 when slack."""
    if e <= 0.0:
        return 0.0
    return e * (C_T1 * e + C_T2)


@njit(cache=True)
def _f_l_d(l):
    if l <= FL_LO or l >= FL_HI:
        return 0.0, 0.0
    d = l - 1.0
    return 1.5 * d * d * d - 2.75 * d * d + 1.0, 4.5 * d * d - 5.5 * d


@njit(cache=True)
def _f_v_d(v):
    if v <= -1.0:
        return 0.0, 0.0
    if v < 0.0:
        den = 0.227 - v
        return 0.227 * (v + 1.0) / den, 0.227 * 1.227 / (den * den)
    den = 0.110 + v
    return (1.6 * v + 0.110) / den, (1.6 * 0.110 - 0.110) / (den * den)


@njit(cache=True)
def _f_p_d(l):
    if l <= 1.0:
        return 0.0, 0.0
    d = l - 1.0
    return C_P1 * d * d * d + C_P2 * d * d, 3.0 * C_P1 * d * d + 2.0 * C_P2 * d


# --- fibre solver ------------------------------------------------------------------------------
@njit(cache=True)
def fiber_bounds(lopt, width):
    """Admissible fibre length range (L_min, L_max), m: cos(alpha) >= 0.1, 0.3 l_opt <= L <= 2 l_opt."""
    lo = max(L_MIN_NORM * lopt, width / SIN_ALPHA_MAX)
    return lo, L_MAX_NORM * lopt


@njit(cache=True)
def fiber_force_norm(L, v, a, lopt, width):
    """Fibre force along the tendon (F_max units) at fibre length L (m), normalised velocity v, activation a."""
    cosa = np.sqrt(max(L * L - width * width, 0.0)) / L
    l = L / lopt
    return (a * f_l(l) * f_v(v) + f_p(l) + BETA * v) * cosa


@njit(cache=True)
def tendon_length(L, lmt, width):
    """Tendon length l_mt - sqrt(L^2 - w^2), m."""
    return lmt - np.sqrt(max(L * L - width * width, 0.0))


@njit(cache=True)
def _residual(L, L_prev, lmt, a, lopt, lslack, width, inv_dtv):
    """(F_T - F_M)/F_max, its derivative w.r.t. L (1/m) and F_T/F_max; v = (L - L_prev) inv_dtv."""
    Lx = np.sqrt(L * L - width * width)
    cosa = Lx / L
    l = L / lopt
    v = (L - L_prev) * inv_dtv
    e = (lmt - Lx - lslack) / lslack
    if e > 0.0:
        ft = e * (C_T1 * e + C_T2)
        dft = -(2.0 * C_T1 * e + C_T2) / (lslack * cosa)
    else:
        ft = 0.0
        dft = 0.0
    fl, dfl = _f_l_d(l)
    fv, dfv = _f_v_d(v)
    fp, dfp = _f_p_d(l)
    g = a * fl * fv + fp + BETA * v
    dg = (a * dfl * fv + dfp) / lopt + (a * fl * dfv + BETA) * inv_dtv
    dfm = dg * cosa + g * width * width / (L * L * L * cosa)
    return ft - g * cosa, dft - dfm, ft


@njit(cache=True)
def _solve(x, L_prev, lmt, a, lopt, lslack, width, inv_dtv, lo, hi, lo_ok, hi_ok, tol):
    """Safeguarded Newton for R(L) = 0, R decreasing, in [lo, hi]; lo_ok/hi_ok: R's sign there is known.

    Returns (L, F_T/F_max, iterations)."""
    if x < lo:
        x = lo
    if x > hi:
        x = hi
    xtol = 1e-15 * lopt
    ft = 0.0
    for it in range(_MAXIT):
        r, dr, ft = _residual(x, L_prev, lmt, a, lopt, lslack, width, inv_dtv)
        if abs(r) <= tol:
            return x, ft, it + 1
        if r > 0.0:
            lo = x
            lo_ok = True
        else:
            hi = x
            hi_ok = True
        if hi - lo <= xtol:
            return x, ft, it + 1
        xn = x - r / dr if dr < 0.0 else np.nan
        if not (xn > lo and xn < hi):          # also catches NaN
            if r > 0.0:
                xn = 0.5 * (lo + hi) if hi_ok else hi
            else:
                xn = 0.5 * (lo + hi) if lo_ok else lo
        x = xn
    return x, ft, _MAXIT


@njit(cache=True)
def fiber_step_iters(L_prev, lmt, a, fmax, lopt, lslack, width, dt, v_guess=0.0):
    """fiber_step plus the number of residual evaluations used (diagnostics)."""
    lo, hi = fiber_bounds(lopt, width)
    dtv = dt * VMAX * lopt
    x0 = L_prev + v_guess * dtv
    if not np.isfinite(x0):
        x0 = L_prev
    L, ft, it = _solve(x0, L_prev, lmt, a, lopt, lslack, width, 1.0 / dtv, lo, hi, False, False, STEP_TOL)
    return L, (L - L_prev) / dtv, fmax * ft, it


@njit(cache=True)
def fiber_step(L_prev, lmt, a, fmax, lopt, lslack, width, dt, v_guess=0.0):
    """Backward-Euler fibre update over dt (s) at the end-of-step l_mt (m) and activation a.

    v_guess (optional): expected normalised velocity, only the Newton starting point L_prev + v_guess
    dt v_max l_opt (pass the previous step's velocity; any value is safe). Returns (L_new (m),
    normalised fibre velocity (L_new - L_prev)/(dt v_max l_opt), tendon force (N))."""
    L, v, F, _ = fiber_step_iters(L_prev, lmt, a, fmax, lopt, lslack, width, dt, v_guess)
    return L, v, F


@njit(cache=True)
def equilibrium_length(lmt, a, fmax, lopt, lslack, width):
    """Fibre length (m) in static equilibrium F_T = F_max (a f_L + f_P) cos(alpha) at v = 0.

    Slack tendon: the length with the tendon exactly at slack length (clamped to L_min). fmax is unused
    (the balance is in F_max units) and kept for a uniform signature."""
    a = min(max(a, A_MIN), 1.0)
    lo, hi = fiber_bounds(lopt, width)
    dx = lmt - lslack
    if dx <= 0.0:
        return lo
    Lstar = np.sqrt(dx * dx + width * width)   # tendon exactly slack
    if Lstar <= lo:
        return lo
    top = min(Lstar, hi)
    r_hi, _, _ = _residual(top, 0.0, lmt, a, lopt, lslack, width, 0.0)
    if r_hi >= -EQ_TOL:     # zero fibre force at slack (Lstar), or root beyond L_max: take the bound
        return top
    r_lo, _, _ = _residual(lo, 0.0, lmt, a, lopt, lslack, width, 0.0)
    if r_lo <= EQ_TOL:
        return lo
    # guess: tendon carrying ~a F_max cos(alpha_opt)
    cos0 = np.sqrt(1.0 - (width / lopt) ** 2)
    F0 = a * cos0
    e0 = (-C_T2 + np.sqrt(C_T2 * C_T2 + 4.0 * C_T1 * F0)) / (2.0 * C_T1)
    dx0 = lmt - lslack * (1.0 + e0)
    x0 = np.sqrt(dx0 * dx0 + width * width) if dx0 > 0.0 else 0.5 * (lo + top)
    L, _, _ = _solve(x0, 0.0, lmt, a, lopt, lslack, width, 0.0, lo, top, True, True, EQ_TOL)
    return L


@njit(cache=True)
def _tau(a, rising):
    if rising:
        return TAU_ACT * (0.5 + 1.5 * a)
    return TAU_DEACT / (0.5 + 1.5 * a)


@njit(cache=True)
def activation_step(a, u, dt):
    """Activation after dt (s) under excitation u held over the step (both clamped to [0.01, 1]).

    Exponential update a' = u + (a - u) exp(-dt/tau) with tau taken at the midpoint activation of a
    first exponential predictor (second order in dt); a' always lies between a and u."""
    u = min(max(u, A_MIN), 1.0)
    a = min(max(a, A_MIN), 1.0)
    rising = u > a
    a_pred = u + (a - u) * np.exp(-dt / _tau(a, rising))
    return u + (a - u) * np.exp(-dt / _tau(0.5 * (a + a_pred), rising))


@njit(cache=True)
def activation_step_hyfydy(a, u, dt):
    """Hyfydy's activation after dt (s): da/dt = (u - a)(c1 u + c2), u held over the step (both clamped
    to [0.01, 1]). Linear in a for a constant u, so the update is its exact solution
    a' = u + (a - u) exp(-(c1 u + c2) dt): unconditionally stable, a' between a and u."""
    u = min(max(u, A_MIN), 1.0)
    a = min(max(a, A_MIN), 1.0)
    c2 = HYFYDY_DEACT_RATE
    c1 = HYFYDY_ACT_RATE - c2
    return u + (a - u) * np.exp(-(c1 * u + c2) * dt)


@njit(cache=True)
def activation_update(a, u, dt, mode):
    """Activation after dt (s) by the dynamics `mode` (ACT_HYFYDY or ACT_OPENSIM)."""
    if mode == ACT_HYFYDY:
        return activation_step_hyfydy(a, u, dt)
    return activation_step(a, u, dt)


def activation_code(name: str) -> int:
    """Kernel code of an activation-dynamics name ('hyfydy' or 'opensim')."""
    if name not in ACTIVATION_CODES:
        raise ValueError(f"activation = {name!r} unknown: one of {', '.join(ACTIVATION_CODES)}")
    return ACTIVATION_CODES[name]


# --- batch kernels (N sims, M muscles) ---------------------------------------------------------
@njit(cache=True)
def muscle_step_batch(L, lmt, a, fmax, lopt, lslack, width, dt, out_v, out_force):
    """Backward-Euler fibre step for arrays (N, M): updates L (m) in place; writes normalised fibre
    velocity to out_v and tendon force (N) to out_force. a is the end-of-step activation; params (M,).

    out_v's incoming values (the previous step's velocities when the same array is reused) serve only
    as Newton starting guesses; any content, even uninitialised or NaN, gives the same converged result."""
    n, m = L.shape
    for i in range(n):
        for j in range(m):
            Ln, v, F = fiber_step(L[i, j], lmt[i, j], a[i, j], fmax[j], lopt[j], lslack[j], width[j], dt,
                                  out_v[i, j])
            L[i, j] = Ln
            out_v[i, j] = v
            out_force[i, j] = F


@njit(cache=True)
def equilibrate_batch(lmt, a, fmax, lopt, lslack, width, out_L):
    """Static-equilibrium fibre lengths (m) for arrays (N, M) of l_mt (m) and activation into out_L."""
    n, m = lmt.shape
    for i in range(n):
        for j in range(m):
            out_L[i, j] = equilibrium_length(lmt[i, j], a[i, j], fmax[j], lopt[j], lslack[j], width[j])


@njit(cache=True)
def activation_step_batch(a, u, dt):
    """Activation update in place for arrays (N, M) of activation a and excitation u."""
    n, m = a.shape
    for i in range(n):
        for j in range(m):
            a[i, j] = activation_step(a[i, j], u[i, j], dt)


# --- numpy-friendly wrappers -------------------------------------------------------------------
@njit(cache=True)
def _map_curve(x, which):
    out = np.empty_like(x)
    for k in range(x.size):
        if which == 0:
            out[k] = f_l(x[k])
        elif which == 1:
            out[k] = f_v(x[k])
        elif which == 2:
            out[k] = f_p(x[k])
        else:
            out[k] = tendon_force_norm(x[k])
    return out


def _apply(x, which):
    arr = np.asarray(x, dtype=np.float64)
    out = _map_curve(np.ascontiguousarray(arr).reshape(-1), which).reshape(arr.shape)
    return out if arr.ndim else float(out)


def curves_f_l(l):
    """f_L over an array of normalised lengths."""
    return _apply(l, 0)


def curves_f_v(v):
    """f_V over an array of normalised velocities."""
    return _apply(v, 1)


def curves_f_p(l):
    """f_P over an array of normalised lengths."""
    return _apply(l, 2)


def curves_tendon(e):
    """Normalised tendon force over an array of strains."""
    return _apply(e, 3)


# --- isolated muscle ---------------------------------------------------------------------------
@njit(cache=True)
def _simulate_kernel(tg, lmt, u, fmax, lopt, lslack, width, L, a, v, mode):
    """Step one muscle along grid tg; fills L (m), a, v (normalised) from their index-0 values."""
    for k in range(1, tg.size):
        dt = tg[k] - tg[k - 1]
        a[k] = activation_update(a[k - 1], u[k - 1], dt, mode)      # excitation held over the step
        L[k], v[k], _ = fiber_step(L[k - 1], lmt[k], a[k], fmax, lopt, lslack, width, dt, v[k - 1])


def _check_1d(name, x, n=None):
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {arr.shape}")
    if n is not None and arr.size != n:
        raise ValueError(f"{name}: length {arr.size} does not match len(t) = {n}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def simulate_isolated(name: str, t, lmt, excitation, params: MuscleParams, dt=None,
                      activation: str = "hyfydy") -> dict[str, np.ndarray]:
    """Run muscle `name` of `params` (e.g. reflexcore.model.muscle_params()) alone from static
    equilibrium at (lmt[0], clamp(excitation[0])).

    activation: 'hyfydy' (the paper's engine) or 'opensim' (OpenSim's Millard2012 activation dynamics).

    t (s, strictly increasing), lmt (m) and excitation (clamped to [0.01, 1], held constant over each
    step) have equal length. Steps at the spacing of t, or with fixed `dt` (s) on a grid from t[0]
    (inputs linearly interpolated, outputs linearly interpolated back to t). Returns arrays of len(t):
    time, excitation (as clamped), activation, fiber_length (m), fiber_velocity (m/s),
    norm_fiber_length, norm_fiber_velocity, pennation (rad), tendon_length (m), tendon_force (N),
    fiber_force (N, along the tendon, from the curves), norm_force (F_T/F_max)."""
    j = params.index(name)
    mode = activation_code(activation)
    t = _check_1d("t", t)
    if t.size < 2:
        raise ValueError("t: need at least 2 samples")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t: must be strictly increasing")
    lmt = _check_1d("lmt", lmt, t.size)
    if np.any(lmt <= 0):
        raise ValueError("lmt: must be > 0 (m)")
    u = np.clip(_check_1d("excitation", excitation, t.size), A_MIN, 1.0)
    fmax, lopt, lslack = float(params.fmax[j]), float(params.lopt[j]), float(params.lslack[j])
    width = float(params.width[j])

    if dt is None:
        tg, lg, ug = t, lmt, u
    else:
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError("dt: must be a positive finite number (s)")
        nsteps = int(np.ceil((t[-1] - t[0]) / dt - 1e-9))
        tg = t[0] + dt * np.arange(nsteps + 1)
        tg[-1] = min(tg[-1], t[-1])
        if nsteps >= 1 and tg[-1] - tg[-2] <= 1e-12:
            tg = tg[:-1]
            tg[-1] = t[-1]
        lg = np.interp(tg, t, lmt)
        ug = np.interp(tg, t, u)

    n = tg.size
    L = np.empty(n)
    a = np.empty(n)
    v = np.empty(n)
    a[0] = ug[0]
    L[0] = equilibrium_length(lg[0], a[0], fmax, lopt, lslack, width)
    v[0] = 0.0
    _simulate_kernel(tg, lg, ug, fmax, lopt, lslack, width, L, a, v, mode)

    if dt is not None:
        L, a, v = (np.interp(t, tg, x) for x in (L, a, v))
        ug = u
    Lx = np.sqrt(np.maximum(L * L - width * width, 0.0))
    lt = lmt - Lx
    ft = fmax * curves_tendon((lt - lslack) / lslack)
    ln = L / lopt
    cosa = Lx / L
    fm = fmax * (a * curves_f_l(ln) * curves_f_v(v) + curves_f_p(ln) + BETA * v) * cosa
    return {
        "time": t.copy(),
        "excitation": np.asarray(ug, dtype=np.float64).copy(),
        "activation": a,
        "fiber_length": L,
        "fiber_velocity": v * VMAX * lopt,
        "norm_fiber_length": ln,
        "norm_fiber_velocity": v,
        "pennation": np.arcsin(np.clip(width / L, -1.0, 1.0)),
        "tendon_length": lt,
        "tendon_force": ft,
        "fiber_force": fm,
        "norm_force": ft / fmax,
    }
