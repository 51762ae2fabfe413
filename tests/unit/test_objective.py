"""J of Bunz et al. (2025), section 4, against hand-computed values, the effort window and the distance rule."""
import math

import numpy as np
import pytest

from reflexcore import objective as ob
from reflexcore.names import N_MUSCLES
from reflexcore.preset import Objective

WALK_FWD = Objective(w_vel=100, v_tgt=1.2, sv=0, w_act=1000, t_max=30)
WALK_BKW = Objective(w_vel=100, v_tgt=-1.2, sv=0, w_act=1000, t_max=30)
HOP_FWD = Objective(w_vel=100, v_tgt=None, sv=1, w_act=0, t_max=30)
HOP_BKW = Objective(w_vel=100, v_tgt=None, sv=-1, w_act=0, t_max=30)


def test_sv0_walk_fwd_hand_values():
    # at target speed for the whole run: J_vel = 0, J_act = 3.6 / 36
    assert ob.cost(36.0, 30.0, 3.6, WALK_FWD) == pytest.approx(100.0)
    # a fall at 1.5 s (< 2 s: v_mean = d / 2), no effort (before t_max/3)
    j_vel = abs(1 - (1.0 / 2.0) / 1.2) + 1 - 1.5 / 30
    assert ob.cost(1.0, 1.5, 0.0, WALK_FWD) == pytest.approx(100 * j_vel)
    # a fall at 5 s: v_mean = 3 / 5
    assert ob.cost(3.0, 5.0, 0.0, WALK_FWD) == pytest.approx(100 * (0.5 + 1 - 5 / 30))
    # a fall at 15 s with effort 2 over 10..15 s, d = 10 m
    want = 100 * (abs(1 - (10 / 15) / 1.2) + 0.5) + 1000 * 2 / 10
    assert ob.cost(10.0, 15.0, 2.0, WALK_FWD) == pytest.approx(want)
    J, jv, ja = ob.cost_terms(10.0, 15.0, 2.0, WALK_FWD)
    assert jv == pytest.approx(abs(1 - (10 / 15) / 1.2) + 0.5) and ja == pytest.approx(0.2)


def test_sv0_backward_uses_abs_d_for_effort():
    assert ob.cost(-36.0, 30.0, 3.6, WALK_BKW) == pytest.approx(100.0)
    # walking forward when asked for backward: |1 - (1.2)/(-1.2)| = 2
    assert ob.cost(36.0, 30.0, 0.0, WALK_BKW) == pytest.approx(200.0)


def test_sv_plus_minus():
    assert ob.cost(36.0, 30.0, 123.0, HOP_FWD) == pytest.approx(-120.0)  # w_act = 0: effort ignored
    assert ob.cost(-3.0, 2.0, 0.0, HOP_FWD) == pytest.approx(10.0)
    assert ob.cost(-36.0, 30.0, 0.0, HOP_BKW) == pytest.approx(-120.0)
    assert ob.cost(3.0, 1.0, 0.0, HOP_BKW) == pytest.approx(10.0)
    # sv = +1 with an effort weight: J_act still uses |d|
    o = Objective(w_vel=100, v_tgt=None, sv=1, w_act=10, t_max=30)
    assert ob.cost(-30.0, 30.0, 3.0, o) == pytest.approx(100 + 10 * 0.1)


def test_zero_distance_is_finite():
    j = ob.cost(0.0, 30.0, 1.8, WALK_FWD)
    assert math.isfinite(j) and j == pytest.approx(100 * 1.0 + 1000 * 1.8 / ob.D_MIN)
    assert ob.cost(0.0, 30.0, 1.8, HOP_FWD) == 0.0
    assert ob.cost(float("nan"), 30.0, 1.0, WALK_FWD) == ob.PENALTY
    assert ob.cost(1.0, 30.0, float("inf"), WALK_FWD) == ob.PENALTY
    assert ob.cost(1.0, float("nan"), 0.0, HOP_FWD) == ob.PENALTY


def test_vectorised():
    d = np.array([36.0, 1.0, 0.0, np.nan])
    t = np.array([30.0, 1.5, 30.0, 30.0])
    e = np.array([3.6, 0.0, 1.8, 0.0])
    j = ob.cost(d, t, e, WALK_FWD)
    assert j.shape == (4,)
    for i in range(4):
        assert j[i] == pytest.approx(ob.cost(d[i], t[i], e[i], WALK_FWD))
    assert ob.cost(np.array([1.0, 2.0]), 30.0, 0.0, HOP_FWD).shape == (2,)


def test_effort_window_edges():
    dt, t_max = 0.01, 3.0
    t = np.arange(301) * dt  # 0 .. 3 s, end state included
    a = np.zeros((301, 2))
    a[99, 0] = a[100, 0] = a[199, 1] = a[200, 1] = 1.0  # t = 0.99, 1.00 | 1.99, 2.00
    # only t = 1.00 (first step in the window) and t = 1.99 (last) count, each dt * 1^3
    assert ob.effort_integral(t, a, t_max) == pytest.approx(2 * dt)
    # constant activation: exactly (t_max/3) * M * a^3
    t = np.arange(15001) * 0.002
    a = np.full((15001, N_MUSCLES), 0.5)
    assert ob.effort_integral(t, a, 30.0) == pytest.approx(10.0 * N_MUSCLES * 0.125, rel=1e-12)
    # a kernel's per-step accumulation with t += dt matches
    lo, hi = ob.effort_window(30.0)
    acc, tk = 0.0, 0.0
    for k in range(15000):
        if lo <= tk < hi:
            acc += 0.002 * N_MUSCLES * 0.125
        tk += 0.002
    assert acc == pytest.approx(ob.effort_integral(t, a, 30.0), rel=1e-9)
    # a run that ends (falls) inside the window integrates up to its last step
    assert ob.effort_integral(t[:6001], a[:6001], 30.0) == pytest.approx(2.0 * N_MUSCLES * 0.125, rel=1e-9)


def test_effort_cubic():
    t = np.arange(31) * 0.1
    a = np.column_stack([np.full(31, 0.2), np.full(31, 0.4)])
    want = 1.0 * (0.2 ** 3 + 0.4 ** 3)  # window [1, 2) of 10 steps of 0.1 s
    assert ob.effort_integral(t, a, 3.0) == pytest.approx(want)


def test_distance_smallest_displacement():
    assert ob.distance([0.0, 0.1, -0.2], [1.0, 0.9, 1.5]) == pytest.approx(0.8)
    assert ob.distance([0.0, 0.1, -0.2], [-1.0, -0.7, -1.9]) == pytest.approx(-0.8)
    assert ob.distance([0.0, 0.0], [0.5, -0.3]) == pytest.approx(-0.3)
    # a torso lunging forward does not count: the feet that stayed behind set d
    assert ob.distance([0.0, 0.1, 0.3], [0.6, 0.2, 0.35]) == pytest.approx(0.05)
    d = ob.distance(np.zeros((2, 3)), np.array([[1.0, 2.0, 3.0], [-4.0, -2.0, 5.0]]))
    assert np.allclose(d, [1.0, -2.0])


def test_fall_height():
    assert ob.FALL_HEIGHT == 0.5
    assert ob.is_fall(0.49) and not ob.is_fall(0.9)
    assert list(ob.is_fall(np.array([0.4, 0.6]))) == [True, False]
