"""Tests of reflexcore.muscle: curves, static equilibrium, backward-Euler fibre step, activation, simulate_isolated."""
from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from scipy.integrate import quad

from reflexcore import muscle as m

# Test fixture only (cross-check values): SCONE H0918v3 reference data, V3 variant (right leg).
# name: (Fmax N, l_opt m, l_slack m, pennation rad, L_MT at q=0 m). The product reads the MJCF.
V3 = {
    "hamstrings_r": (2594, 0.0976, 0.319, 0.2025, 0.4047),
    "bifemsh_r": (804, 0.1103, 0.095, 0.2147, 0.2294),
    "glut_max_r": (1944, 0.1569, 0.111, 0.3822, 0.2095),
    "iliopsoas_r": (2186, 0.1066, 0.152, 0.2496, 0.2646),
    "rect_fem_r": (1169, 0.0759, 0.3449, 0.2426, 0.4062),
    "vasti_r": (4530, 0.0993, 0.1231, 0.0785, 0.1812),
    "gastroc_r": (2241, 0.051, 0.384, 0.1728, 0.4504),
    "soleus_r": (3549, 0.044, 0.248, 0.4939, 0.2906),
    "tib_ant_r": (1579, 0.0683, 0.243, 0.1676, 0.3038),
}
NAMES = tuple(V3)
TAB = np.array([V3[n] for n in NAMES], dtype=float)
P = m.MuscleParams(NAMES, TAB[:, 0], TAB[:, 1], TAB[:, 2], TAB[:, 3])
L0 = TAB[:, 4]


# ---- independent hand-written formulas (the paper's Methods) -------------------------------------
def ref_fl(l):
    l = np.asarray(l, float)
    d = l - 1
    return np.where((l > 0.46899) & (l < 1.80528), 1.5 * d**3 - 2.75 * d**2 + 1, 0.0)


def ref_fv(v):
    v = np.asarray(v, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(v <= -1, 0.0, np.where(v < 0, 0.227 * (v + 1) / (0.227 - v), (1.6 * v + 0.110) / (0.110 + v)))


def ref_fp(l):
    d = np.asarray(l, float) - 1
    return np.where(d > 0, 1.08027 * d**3 + 1.27368 * d**2, 0.0)


def ref_ft(e):
    e = np.asarray(e, float)
    return np.where(e > 0, 260.972 * e**2 + 7.9706 * e, 0.0)


def ref_forces(L, lmt, a, v, j):
    """(F_T, F_M along tendon) / Fmax for muscle j at fibre length L (m), normalised velocity v."""
    _, lopt, ls, alpha, _ = TAB[j]
    w = lopt * np.sin(alpha)
    Lx = np.sqrt(L**2 - w**2)
    ft = ref_ft((lmt - Lx - ls) / ls)
    l = L / lopt
    fm = (a * ref_fl(l) * ref_fv(v) + ref_fp(l) + 0.1 * v) * Lx / L
    return ft, fm


# ---- curves --------------------------------------------------------------------------------------
def test_curve_values_at_known_points():
    assert m.f_l(1.0) == 1.0
    assert m.f_l(0.7) == pytest.approx(1.5 * -0.027 - 2.75 * 0.09 + 1, abs=1e-14)  # 0.712
    assert m.f_l(1.3) == pytest.approx(0.0405 - 0.2475 + 1, abs=1e-14)            # 0.793
    assert m.f_l(0.4) == 0.0 and m.f_l(1.9) == 0.0
    assert m.f_v(0.0) == 1.0
    assert m.f_v(-1.0) == 0.0 and m.f_v(-3.0) == 0.0
    assert m.f_v(-0.5) == pytest.approx(0.227 * 0.5 / 0.727, abs=1e-14)
    assert m.f_v(1.0) == pytest.approx(1.71 / 1.11, abs=1e-14)
    assert m.f_v(1e6) == pytest.approx(1.6, abs=1e-6) and m.f_v(1e6) < 1.6
    assert m.f_p(1.0) == 0.0 and m.f_p(0.8) == 0.0
    assert m.f_p(1.5) == pytest.approx(1.08027 * 0.125 + 1.27368 * 0.25, abs=1e-14)
    assert m.tendon_force_norm(0.0) == 0.0 and m.tendon_force_norm(-0.1) == 0.0
    assert m.tendon_force_norm(0.049) == pytest.approx(260.972 * 0.049**2 + 7.9706 * 0.049, abs=1e-14)
    assert m.tendon_force_norm(0.049) == pytest.approx(1.0172, abs=1e-4)  # ~ Fmax at 4.9% strain


def test_curve_wrappers_match_formulas_and_broadcast():
    x = np.linspace(-2, 3, 1001).reshape(7, 143)
    np.testing.assert_allclose(m.curves_f_l(x), ref_fl(x), atol=1e-14)
    np.testing.assert_allclose(m.curves_f_v(x), ref_fv(x), atol=1e-14)
    np.testing.assert_allclose(m.curves_f_p(x), ref_fp(x), atol=1e-14)
    e = np.linspace(-0.05, 0.1, 301)
    np.testing.assert_allclose(m.curves_tendon(e), ref_ft(e), atol=1e-13)
    assert m.curves_f_l(x).shape == x.shape
    assert isinstance(m.curves_f_v(0.5), float)
    assert m.curves_f_p([1.5, 0.5]).tolist() == pytest.approx([m.f_p(1.5), 0.0])


def test_curve_continuity():
    eps = 1e-9
    assert abs(m.f_v(eps) - m.f_v(-eps)) < 1e-7
    # slopes on both sides of v = 0 agree within 1% (5.41 vs 5.45): no kink the Newton step trips on
    h = 1e-6
    s_neg = (m.f_v(0.0) - m.f_v(-h)) / h
    s_pos = (m.f_v(h) - m.f_v(0.0)) / h
    assert s_neg == pytest.approx(s_pos, rel=0.01)
    assert m.f_v(-1 + eps) < 1e-8
    for edge in (0.46899, 1.80528):
        assert abs(1.5 * (edge - 1) ** 3 - 2.75 * (edge - 1) ** 2 + 1) < 1e-4  # polynomial ~0 at its ends
        assert m.f_l(edge - eps) < 1e-4 and m.f_l(edge + eps) < 1e-4
    assert m.f_p(1 + eps) < 1e-15 and m.tendon_force_norm(eps) < 1e-7


def test_residual_derivative_matches_finite_difference():
    """The analytic dR/dL that Newton uses agrees with central differences (away from kinks)."""
    rng = np.random.default_rng(1)
    for _ in range(300):
        j = rng.integers(len(NAMES))
        _, lopt, ls, _, l0 = TAB[j]
        w = P.width[j]
        L = rng.uniform(0.6, 1.6) * lopt
        Lp = L + rng.uniform(-0.02, 0.02) * lopt
        lmt = l0 + rng.uniform(-0.3, 0.5) * lopt
        a = rng.uniform(0.01, 1)
        inv = 1 / (rng.choice([5e-4, 1e-3, 2e-3]) * 10 * lopt)
        h = 1e-8 * lopt
        r, dr, _ = m._residual(L, Lp, lmt, a, lopt, ls, w, inv)
        rp = m._residual(L + h, Lp, lmt, a, lopt, ls, w, inv)[0]
        rm = m._residual(L - h, Lp, lmt, a, lopt, ls, w, inv)[0]
        e = (lmt - np.sqrt(L**2 - w**2) - ls) / ls
        v = (L - Lp) * inv
        if abs(e) < 1e-6 or abs(v) < 1e-4 or abs(v + 1) < 1e-4:
            continue
        assert dr == pytest.approx((rp - rm) / (2 * h), rel=1e-4, abs=1e-6 / lopt)


# ---- parameters ----------------------------------------------------------------------------------
def test_params_properties_and_subset():
    np.testing.assert_allclose(P.width, TAB[:, 1] * np.sin(TAB[:, 3]))
    np.testing.assert_allclose(P.vmax_abs, 10 * TAB[:, 1])
    s = P.subset(["soleus_r", "vasti_r"])
    assert s.names == ("soleus_r", "vasti_r")
    assert s.fmax.tolist() == [3549, 4530] and s.lopt.tolist() == [0.044, 0.0993]
    with pytest.raises(ValueError, match="soleus_r"):
        P.subset(["soleus"])
    with pytest.raises(ValueError, match="lopt"):
        m.MuscleParams(("a", "b"), [1, 2], [0.1], [0.2, 0.2], [0, 0])
    with pytest.raises(Exception):
        P.fmax[0] = 1.0  # read-only arrays in a frozen dataclass


def test_model_params_match_v3_table():
    """Cross-check the product's single source (the MJCF, via reflexcore.model) against the V3 table."""
    from reflexcore.model import muscle_params
    mp = muscle_params()
    sub = mp.subset(NAMES)
    for field, col in (("fmax", 0), ("lopt", 1), ("lslack", 2), ("alpha_opt", 3)):
        np.testing.assert_allclose(getattr(sub, field), TAB[:, col], rtol=1e-9, err_msg=field)


# ---- static equilibrium --------------------------------------------------------------------------
def test_equilibrium_balances_forces_every_muscle():
    worst = 0.0
    for j, name in enumerate(NAMES):
        fmax, lopt, ls, _, l0 = TAB[j]
        for dl in (-0.4, -0.2, 0.0, 0.2, 0.4, 0.6):
            lmt = l0 + dl * lopt
            for a in (0.01, 0.1, 0.5, 1.0):
                L = m.equilibrium_length(lmt, a, fmax, lopt, ls, P.width[j])
                ft, fm = ref_forces(L, lmt, a, 0.0, j)
                assert np.isfinite(L)
                lo, hi = m.fiber_bounds(lopt, P.width[j])
                assert lo <= L <= hi, name
                worst = max(worst, abs(ft - fm))
                assert abs(ft - fm) < 1e-6, (name, dl, a, ft, fm)
    assert worst < 1e-6


def test_equilibrium_slack_tendon_consistent_choice():
    """Slack tendon: every force-free L is an equilibrium; the one with l_t == l_s exactly is chosen."""
    j = NAMES.index("vasti_r")
    fmax, lopt, ls, _, _ = TAB[j]
    w = P.width[j]
    lmt = ls + np.sqrt((0.4 * lopt) ** 2 - w**2)  # tendon just slack at l = 0.4, where f_L = f_P = 0
    for a in (0.01, 1.0):
        L = m.equilibrium_length(lmt, a, fmax, lopt, ls, w)
        assert L == pytest.approx(0.4 * lopt, rel=1e-12)
        assert ref_forces(L, lmt, a, 0.0, j) == (0.0, 0.0)
    # soleus (28 deg): the pennation bound L_min = w / sin(acos 0.1) = 0.476 l_opt is reached first
    j = NAMES.index("soleus_r")
    fmax, lopt, ls, _, _ = TAB[j]
    w = P.width[j]
    lo = m.fiber_bounds(lopt, w)[0]
    assert lo == pytest.approx(w / np.sqrt(1 - 0.01))
    for lmt in (ls + 0.5 * np.sqrt(lo**2 - w**2), 0.5 * ls):
        for a in (0.01, 1.0):
            L = m.equilibrium_length(lmt, a, fmax, lopt, ls, w)
            assert L == lo
            ft, fm = ref_forces(L, lmt, a, 0.0, j)
            assert ft == 0.0 and 0 <= fm < 0.005


def test_equilibrate_batch_matches_scalar():
    rng = np.random.default_rng(2)
    lmt = L0 + 0.3 * TAB[:, 1] * rng.standard_normal((5, 9))
    a = rng.uniform(0.01, 1, (5, 9))
    out = np.empty((5, 9))
    m.equilibrate_batch(lmt, a, P.fmax, P.lopt, P.lslack, P.width, out)
    for i in range(5):
        for j in range(9):
            assert out[i, j] == m.equilibrium_length(lmt[i, j], a[i, j], *(TAB[j, :3]), P.width[j])


# ---- backward-Euler fibre step -------------------------------------------------------------------
def _inputs(t, j):
    """Sinusoidal l_mt (+-0.5 l_opt at 1.5 Hz) and a smooth 0.3 s excitation pulse (20 ms ramps)."""
    lmt = L0[j] + 0.5 * TAB[j, 1] * np.sin(2 * np.pi * 1.5 * t)

    def s(x):
        x = np.clip(x, 0, 1)
        return x * x * (3 - 2 * x)

    u = 0.01 + 0.99 * (s((t - 0.2) / 0.02) - s((t - 0.5) / 0.02))
    return lmt, u


def _run(name, dt, T=1.0):
    t = np.arange(int(round(T / dt)) + 1) * dt
    lmt, u = _inputs(t, NAMES.index(name))
    return t, m.simulate_isolated(name, t, lmt, u, params=P)


def test_convergence_under_smaller_step():
    """Tendon force at dt 1 ms vs 0.25 ms differs by < 1% Fmax (measured max 0.65%, bifemsh), and the error
    against a 1/16 ms reference halves when dt halves (first order, backward Euler)."""
    for name in NAMES:
        t1, r1 = _run(name, 1e-3)
        t4, r4 = _run(name, 0.25e-3)
        d = np.max(np.abs(r1["norm_force"] - np.interp(t1, t4, r4["norm_force"])))
        assert d < 0.01, (name, d)
        assert r4["norm_force"].max() > 0.2  # the pulse really loads the muscle
    for name in ("bifemsh_r", "soleus_r"):
        tr, rr = _run(name, 1e-3 / 16)
        err = []
        for dt in (1e-3, 0.5e-3):
            t, r = _run(name, dt)
            err.append(np.max(np.abs(r["norm_force"] - np.interp(t, tr, rr["norm_force"]))))
        assert 1.5 < err[0] / err[1] < 2.5, (name, err)


@pytest.mark.parametrize("dt", [0.5e-3, 1e-3, 2e-3])
@pytest.mark.parametrize("a", [0.01, 1.0])
def test_no_oscillation_or_nan_constant_lmt(a, dt):
    """From equilibrium at l_mt -+ 0.3 l_opt, a jump to l_mt: force moves monotonically, never NaN."""
    n_steps = int(round(0.4 / dt))
    lmt_start = np.stack([L0 - 0.3 * TAB[:, 1], L0 + 0.3 * TAB[:, 1], L0])
    A = np.full((3, 9), a)
    L = np.empty((3, 9))
    m.equilibrate_batch(lmt_start, A, P.fmax, P.lopt, P.lslack, P.width, L)
    lmt = np.tile(L0, (3, 1))
    v = np.zeros((3, 9))
    F = np.empty((n_steps, 3, 9))
    f = np.empty((3, 9))
    for k in range(n_steps):
        m.muscle_step_batch(L, lmt, A, P.fmax, P.lopt, P.lslack, P.width, dt, v, f)
        F[k] = f / P.fmax
    assert np.all(np.isfinite(F)) and np.all(np.isfinite(L))
    tv = np.abs(np.diff(F, axis=0)).sum(axis=0)
    net = np.abs(F[-1] - F[0])
    assert np.all(tv - net < 1e-6), (tv - net).max()  # monotone: total variation == net change
    Le = np.empty((1, 9))
    m.equilibrate_batch(lmt[:1], A[:1], P.fmax, P.lopt, P.lslack, P.width, Le)
    fe = m.curves_tendon((L0 - np.sqrt(Le[0] ** 2 - P.width**2) - P.lslack) / P.lslack)
    # row 2 started in equilibrium and stays there; row 0 (fibre started short, taut tendon) settles
    # towards it (slowly where the fibre sits on the flat top of f_L: gastroc at a = 1 is 0.6% off at 0.4 s)
    np.testing.assert_allclose(F[:, 2], np.broadcast_to(fe, (n_steps, 9)), atol=1e-8)
    assert np.all(np.abs(F[-1, 0] - fe) < 0.01)
    assert np.all(np.abs(F[-1, 0] - fe) <= 0.01 * np.abs(F[0, 0] - fe) + 1e-9)


def test_fiber_step_robust_random_states():
    """Random fibre states, lengths, activations, dt up to 5 ms: finite, in bounds, converged, few iterations."""
    rng = np.random.default_rng(3)
    its = []
    for _ in range(3000):
        j = rng.integers(9)
        fmax, lopt, ls, _, l0 = TAB[j]
        w = P.width[j]
        lo, hi = m.fiber_bounds(lopt, w)
        Lp = rng.uniform(lo, hi)
        lmt = rng.uniform(0.6, 1.4) * l0
        a = rng.uniform(0.01, 1)
        dt = rng.choice([5e-4, 1e-3, 2e-3, 5e-3])
        L, v, F, it = m.fiber_step_iters(Lp, lmt, a, fmax, lopt, ls, w, dt, rng.uniform(-2, 2))
        its.append(it)
        assert np.isfinite(L) and lo <= L <= hi
        assert v == pytest.approx((L - Lp) / (dt * 10 * lopt))
        r = m._residual(L, Lp, lmt, a, lopt, ls, w, 1 / (dt * 10 * lopt))[0]
        if lo < L < hi:
            assert abs(r) <= 1e-10
            ft, fm = ref_forces(L, lmt, a, v, j)
            assert abs(ft - fm) < 1e-9 and F == pytest.approx(fmax * ft, abs=1e-9)
    assert max(its) <= 30 and np.mean(its) < 8


def test_batch_step_guess_does_not_change_result():
    rng = np.random.default_rng(4)
    lmt0 = np.tile(L0, (4, 1))
    A = rng.uniform(0.01, 1, (4, 9))
    L = np.empty((4, 9))
    m.equilibrate_batch(lmt0, A, P.fmax, P.lopt, P.lslack, P.width, L)
    lmt = lmt0 + 0.1 * TAB[:, 1]
    res = []
    for guess in (np.zeros((4, 9)), np.full((4, 9), np.nan), np.full((4, 9), 1e300)):
        Lc, f = L.copy(), np.empty((4, 9))
        m.muscle_step_batch(Lc, lmt, A, P.fmax, P.lopt, P.lslack, P.width, 1e-3, guess, f)
        res.append((Lc, guess.copy(), f))
    for Lc, v, f in res[1:]:
        np.testing.assert_allclose(Lc, res[0][0], rtol=0, atol=1e-11)
        np.testing.assert_allclose(f, res[0][2], rtol=0, atol=1e-5)


@njit
def _caller(L, lmt, a, fmax, lopt, ls, w, dt):
    x = m.fiber_step(L, lmt, a, fmax, lopt, ls, w, dt)  # 8-argument form, from another numba kernel
    return x[0], m.activation_step(a, 1.0, dt)


def test_scalar_kernels_callable_from_numba():
    j = NAMES.index("soleus_r")
    L = m.equilibrium_length(L0[j], 0.5, *TAB[j, :3], P.width[j])
    Ln, an = _caller(L, L0[j], 0.5, *TAB[j, :3], P.width[j], 1e-3)
    assert Ln == pytest.approx(L, abs=1e-12) and 0.5 < an < 1


# ---- activation ----------------------------------------------------------------------------------
def _crossing_time(a0, u, dt, frac=0.632):
    target = a0 + frac * (u - a0)
    a, t = a0, 0.0
    while (a < target) if u > a0 else (a > target):
        ap, a, t = a, m.activation_step(a, u, dt), t + dt
    return t - dt + dt * (target - ap) / (a - ap)


@pytest.mark.parametrize("a0,u", [(0.01, 1.0), (1.0, 0.01), (0.01, 0.3), (0.6, 0.2)])
def test_activation_time_constants(a0, u):
    """Time to 63.2% of the change equals the OpenSim ODE's (by quadrature of dt = da / (da/dt))."""
    def rate(a):
        tau = 0.01 * (0.5 + 1.5 * a) if u > a else 0.04 / (0.5 + 1.5 * a)
        return (u - a) / tau

    T = quad(lambda a: 1 / rate(a), a0, a0 + 0.632 * (u - a0))[0]
    if (a0, u) == (0.01, 1.0):
        # closed form: t = 0.01 [-1.5 (a - a0) - 2 ln((1 - a)/(1 - a0))] = 10.61 ms
        a1 = 0.01 + 0.632 * 0.99
        assert T == pytest.approx(0.01 * (-1.5 * (a1 - 0.01) - 2 * np.log((1 - a1) / 0.99)), rel=1e-9)
        assert T == pytest.approx(0.01061, abs=1e-5)
    assert abs(_crossing_time(a0, u, 1e-4) - T) < 0.01e-3
    assert abs(_crossing_time(a0, u, 1e-3) - T) < 0.1e-3  # measured <= 0.06 ms (second order)
    assert abs(_crossing_time(a0, u, 2e-3) - T) < 0.3e-3


def test_activation_bounds_and_stability():
    assert m.activation_step(0.3, 0.3, 1e-3) == pytest.approx(0.3)
    assert m.activation_step(0.5, 5.0, 1e-3) <= 1.0
    assert m.activation_step(0.5, -1.0, 10.0) == pytest.approx(0.01)   # huge step: lands on u, no overshoot
    assert m.activation_step(0.0, 0.0, 1e-3) == pytest.approx(0.01)
    a = 0.01
    for u in np.random.default_rng(5).uniform(-0.5, 1.5, 2000):
        an = m.activation_step(a, u, 2e-3)
        uc = min(max(u, 0.01), 1.0)
        assert min(a, uc) - 1e-15 <= an <= max(a, uc) + 1e-15
        a = an
    A = np.array([[0.01, 1.0]])
    m.activation_step_batch(A, np.array([[1.0, 0.01]]), 1e-3)
    assert A[0, 0] == m.activation_step(0.01, 1.0, 1e-3) and A[0, 1] == m.activation_step(1.0, 0.01, 1e-3)


# ---- simulate_isolated ---------------------------------------------------------------------------
def test_simulate_isolated_outputs():
    t, r = _run("soleus_r", 1e-3, T=0.6)
    keys = {"time", "excitation", "activation", "fiber_length", "fiber_velocity", "norm_fiber_length",
            "pennation", "tendon_length", "tendon_force", "norm_force"}
    assert keys <= set(r)
    for k in keys:
        assert r[k].shape == t.shape and np.all(np.isfinite(r[k])), k
    fmax, lopt, ls, alpha, _ = TAB[NAMES.index("soleus_r")]
    assert r["activation"][0] == 0.01
    assert r["fiber_length"][0] == pytest.approx(m.equilibrium_length(L0[7], 0.01, fmax, lopt, ls, P.width[7]))
    np.testing.assert_allclose(r["norm_fiber_length"], r["fiber_length"] / lopt)
    np.testing.assert_allclose(np.sin(r["pennation"]) * r["fiber_length"], lopt * np.sin(alpha))
    np.testing.assert_allclose(r["tendon_length"] + r["fiber_length"] * np.cos(r["pennation"]), _inputs(t, 7)[0])
    np.testing.assert_allclose(r["tendon_force"], r["fiber_force"], atol=1e-6 * fmax)  # equilibrium each step
    np.testing.assert_allclose(np.diff(r["fiber_length"]) / 1e-3, r["fiber_velocity"][1:], rtol=1e-9, atol=1e-12)
    assert r["activation"].max() > 0.95


def test_simulate_isolated_fixed_dt_matches_native_grid():
    """With dt given, a fine input grid is resampled; on the aligned 1 ms grid the result is the 1 ms run."""
    t1, r1 = _run("vasti_r", 1e-3, T=0.5)
    tf = np.arange(2001) * 0.25e-3
    lmt, u = _inputs(tf, NAMES.index("vasti_r"))
    u_at_1ms = np.interp(t1, tf, u)
    # resampling the excitation at 1 ms equals sampling the smooth pulse there
    np.testing.assert_allclose(u_at_1ms, _inputs(t1, 5)[1], atol=1e-3)
    rf = m.simulate_isolated("vasti_r", tf, lmt, u, params=P, dt=1e-3)
    assert rf["tendon_force"].shape == tf.shape
    np.testing.assert_allclose(rf["tendon_force"][::4], r1["tendon_force"], atol=0.2)  # N, from interp of lmt


def test_simulate_isolated_validation():
    t = np.linspace(0, 0.1, 11)
    lmt = np.full(11, L0[7])
    u = np.full(11, 0.5)
    with pytest.raises(ValueError, match="soleus_r") as ei:
        m.simulate_isolated("soleus", t, lmt, u, params=P)
    assert "allowed" in str(ei.value)
    with pytest.raises(ValueError, match="soleus_r"):
        m.simulate_isolated("nonsense", t, lmt, u, params=P)
    with pytest.raises(ValueError, match="^t"):
        m.simulate_isolated("soleus_r", t[::-1], lmt, u, params=P)
    with pytest.raises(ValueError, match="^t"):
        m.simulate_isolated("soleus_r", np.r_[t[:5], t[4:10]], lmt, u, params=P)
    with pytest.raises(ValueError, match="^lmt"):
        m.simulate_isolated("soleus_r", t, lmt[:-1], u, params=P)
    with pytest.raises(ValueError, match="^excitation"):
        m.simulate_isolated("soleus_r", t, lmt, u[:5], params=P)
    for arg in ("t", "lmt", "excitation"):
        x = {"t": t.copy(), "lmt": lmt.copy(), "excitation": u.copy()}
        x[arg][3] = np.nan
        with pytest.raises(ValueError, match=f"^{arg}"):
            m.simulate_isolated("soleus_r", x["t"], x["lmt"], x["excitation"], params=P)
    with pytest.raises(ValueError, match="^dt"):
        m.simulate_isolated("soleus_r", t, lmt, u, params=P, dt=-1e-3)


def test_simulate_isolated_with_the_models_parameters():
    """The MJCF's muscle parameters (reflexcore.model) give the reference table's result exactly."""
    from reflexcore.model import muscle_params
    t = np.arange(101) * 1e-3
    r = m.simulate_isolated("soleus_r", t, np.full(101, L0[7]), np.full(101, 0.3), params=muscle_params())
    ref = m.simulate_isolated("soleus_r", t, np.full(101, L0[7]), np.full(101, 0.3), params=P)
    assert np.array_equal(r["tendon_force"], ref["tendon_force"]) and r["norm_force"][-1] > 0.1


# ---- Hyfydy activation dynamics ------------------------------------------------------------------
@pytest.mark.parametrize("a0,u", [(0.01, 1.0), (0.01, 0.3), (1.0, 0.01), (0.6, 0.2)])
def test_hyfydy_activation_matches_closed_form_step(a0, u):
    """A step in u: da/dt = (u - a)(c1 u + c2) has a(t) = u + (a0 - u) exp(-(c1 u + c2) t), both directions."""
    c2 = 25.0
    c1 = 100.0 - c2
    dt, a, t = 1e-3, a0, 0.0
    for _ in range(200):
        a, t = m.activation_step_hyfydy(a, u, dt), t + dt
        assert a == pytest.approx(u + (a0 - u) * np.exp(-(c1 * u + c2) * t), rel=1e-12)


def test_hyfydy_rates_are_the_papers_time_constants():
    """Full excitation rises at 100 /s (0.01 s), silence decays at ~25 /s (0.04 s); OpenSim's differs near a = 0.01."""
    dt = 1e-4
    rise = m.activation_step_hyfydy(0.01, 1.0, dt)
    assert (rise - 0.01) / dt / (1.0 - 0.01) == pytest.approx(100.0, rel=0.01)
    fall = m.activation_step_hyfydy(0.5, 0.01, dt)
    assert (0.5 - fall) / dt / (0.5 - 0.01) == pytest.approx(25.0 + 75.0 * 0.01, rel=0.01)
    # OpenSim's form at a = 0.01 activates about twice as fast: tau = 0.01 (0.5 + 1.5 a)
    opensim_rise = m.activation_step(0.01, 1.0, dt)
    assert 1.8 < (opensim_rise - 0.01) / (rise - 0.01) < 2.2


def test_hyfydy_activation_against_ode_solver_for_varying_excitation():
    """u(t) a 5 Hz sine: the per-step exact update converges to scipy's solution at first order."""
    from scipy.integrate import solve_ivp
    u = lambda t: 0.5 + 0.45 * np.sin(2 * np.pi * 5 * t)
    ref = solve_ivp(lambda t, a: (u(t) - a) * (75.0 * u(t) + 25.0), (0, 0.4), [0.01], rtol=1e-11, atol=1e-12,
                    dense_output=True)
    errs = []
    for dt in (2e-3, 1e-3):
        a, t, err = 0.01, 0.0, 0.0
        for _ in range(int(round(0.4 / dt))):
            a = m.activation_step_hyfydy(a, u(t), dt)
            t += dt
            err = max(err, abs(a - ref.sol(t)[0]))
        errs.append(err)
    assert errs[1] < 0.02 and 1.7 < errs[0] / errs[1] < 2.3


def test_simulate_isolated_selects_activation_dynamics():
    t = np.linspace(0, 0.2, 201)
    lmt = np.full(t.size, 0.30)
    u = np.where(t > 0, 1.0, 0.01)  # a(0) = 0.01, full excitation held from the first step on
    hy = m.simulate_isolated("soleus_r", t, lmt, u, params=P)
    os_ = m.simulate_isolated("soleus_r", t, lmt, u, params=P, activation="opensim")
    assert hy["activation"][21] == pytest.approx(1 - 0.99 * np.exp(-100 * 0.02), rel=1e-9)
    assert os_["activation"][21] != pytest.approx(hy["activation"][21], rel=1e-3)
    with pytest.raises(ValueError, match="activation = 'fast' unknown"):
        m.simulate_isolated("soleus_r", t, lmt, u, params=P, activation="fast")
