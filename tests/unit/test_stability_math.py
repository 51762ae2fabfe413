"""reflexcore.stability on synthetic signals: the touchdown section, the robust growth slope, the cycle
residual and the growth cap."""
import math

import numpy as np
import pytest

from reflexcore import stability


def test_touchdown_states_interpolate_the_crossing():
    """States linear in time are recovered exactly at the interpolated upward GRF crossing."""
    t = np.arange(0, 1, 0.01)
    coords = np.outer(t, np.arange(1, 10.0))
    vel = np.outer(t, -np.arange(1, 10.0))
    g = np.where(t < 0.5, 0.0, 100.0 * (t - 0.5) + 1.0) + np.where(t > 0.8, -1e3, 0)  # one rise at 0.495..0.5
    g = np.maximum(g, 0)
    g[70:72] = 0.0  # a 20 ms dip in the contact: chatter, not a new touchdown
    X = stability.touchdown_states(t, coords, vel, g, threshold_n=0.5)
    assert X.shape == (1, 17)
    # crossing between samples 49 (g = 0) and 50 (g = 1): at fraction 0.5, t = 0.495 s
    q = np.delete(np.arange(1, 10.0), 1) * 0.495
    np.testing.assert_allclose(X[0], np.concatenate([q, 0.1 * -np.arange(1, 10.0) * 0.495]))


def test_growth_is_the_log_multiplier_and_a_one_stride_jump_does_not_count():
    """Distances d0 mu^k give ln(mu) exactly; the same sequence with one 50x jump (a contact event one
    step earlier in one twin) keeps a slope near 0 where least squares would read growth."""
    rng = np.random.RandomState(0)
    e = rng.randn(17)
    e /= np.linalg.norm(e)
    a = np.zeros((12, 17))
    b = a + np.outer(1e-5 * 1.8 ** np.arange(12), e)
    assert stability.growth_per_stride(a, b) == pytest.approx(math.log(1.8), rel=1e-9)
    flat = a + np.outer(np.where(np.arange(12) < 3, 1e-4, 5e-3), e)
    g = stability.growth_per_stride(a, flat)
    d = np.linalg.norm(flat - a, axis=1)[1:]
    lsq = np.polyfit(np.arange(d.size), np.log(d), 1)[0]
    assert abs(g) < 0.05 < lsq


def test_cycle_residual_is_zero_on_a_cycle_and_sees_a_shared_drift():
    """A repeating section state has residual 0 (the transient first touchdown aside); a pitch drift of
    0.05 rad per stride, the same in both twins, has residual 0.05 while their growth sees nothing."""
    x = np.tile(np.linspace(0.1, 1.7, 17), (9, 1))
    x[0] += 1.0
    assert stability.cycle_residual(x) == pytest.approx(0.0, abs=1e-12)
    drift = x.copy()
    drift[:, 0] += 0.05 * np.arange(9)
    assert stability.cycle_residual(drift) == pytest.approx(0.05)
    assert stability.cycle_residual(x[:3]) == stability.NO_RESIDUAL


def test_growth_stops_at_the_cap_and_needs_enough_strides():
    """Only strides before the distance passes CAP count; fewer than MIN_STRIDES give NO_ESTIMATE."""
    e = np.eye(17)[0]
    a = np.zeros((10, 17))
    # growth 2x per stride until the cap, then a saturated, shrinking tail that must not count
    d = np.array([1e-4, 2e-4, 4e-4, 8e-4, 1.6e-3, 3.2e-3, 0.5, 0.3, 0.2, 0.1])
    assert stability.growth_per_stride(a, a + np.outer(d, e)) == pytest.approx(math.log(2))
    short = np.array([1e-4, 2e-4, 4e-4, 0.5, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4])
    assert stability.growth_per_stride(a, a + np.outer(short, e)) == stability.NO_ESTIMATE
    assert stability.growth_per_stride(a[:3], a[:3]) == stability.NO_ESTIMATE


def test_growth_bound_is_where_round_off_reaches_order_one():
    """growth_bound: round-off (2**-52) grown by the bound per stride for t_end / stride_duration strides
    is exactly 1; a run's 0.58 s strides over 30 s allow about 0.70 e-folds a stride, a hop's 0.37 s 0.44."""
    for t_end, d in ((30.0, 0.58), (30.0, 0.37), (10.0, 1.03)):
        g = stability.growth_bound(t_end, d)
        assert math.isclose(2.0 ** -52 * math.exp(g * t_end / d), 1.0, rel_tol=1e-12)
    assert round(stability.growth_bound(30.0, 0.58), 2) == 0.70 and round(stability.growth_bound(30.0, 0.37), 2) == 0.44
