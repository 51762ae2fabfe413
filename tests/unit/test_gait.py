"""Gait analysis on constructed trajectories with known contact patterns, curves and correlations."""

import numpy as np
import pytest

from reflexcore import gait
from reflexcore.names import COORDS

BW = 74.5314 * 9.81
DT = 0.001


def synth(period_n, duty_n, offset_n, v=1.2, total_s=12.0, chatter=False):
    """Square-wave GRF: right foot in contact for samples k % P < D, left for (k - O) % P < D;
    COM x = v t; legs swing sinusoidally. Returns time, coords, grf, com."""
    k = np.arange(int(round(total_s / DT)) + 1)
    t = k * DT
    right = (k % period_n) < duty_n
    left = ((k - offset_n) % period_n) < duty_n
    if chatter:
        ph = k % period_n
        right = right & ~((ph >= 5) & (ph < 10))  # 5 ms bounce just after touchdown
        right = right | ((ph >= 800) & (ph < 805))  # 5 ms scuff in mid-swing
    grf = np.zeros((k.size, 2, 2))
    grf[:, 0, 1] = np.where(right, 1.1 * BW, 0.0)
    grf[:, 1, 1] = np.where(left, 1.1 * BW, 0.0)
    w = 2 * np.pi / (period_n * DT)
    coords = np.zeros((k.size, len(COORDS)))
    coords[:, COORDS.index("pelvis_tx")] = v * t
    coords[:, COORDS.index("pelvis_ty")] = 0.95
    coords[:, COORDS.index("hip_flexion_r")] = 0.3 * np.sin(w * t)
    coords[:, COORDS.index("knee_angle_r")] = -0.5 * (1 - np.cos(w * t))
    coords[:, COORDS.index("ankle_angle_r")] = 0.2 * np.cos(w * t)
    com = np.column_stack([v * t, np.full(k.size, 1.0)])
    return t, coords, grf, com


def run(pattern, fell=False, **kw):
    t, q, g, c = synth(*pattern, **kw)
    return gait.analyze(t, q, g, c, BW, fell)


WALK = (1000, 600, 500)  # 1 s stride, 60% stance, left half a cycle later
RUN = (700, 250, 350)
HOP = (440, 200, 0)


def test_walk():
    s = run(WALK)
    assert s.gait_class == "walk"
    assert s.mean_velocity == pytest.approx(1.2)
    assert s.stride_length == pytest.approx(1.2) and s.stride_duration == pytest.approx(1.0)
    assert s.duty_factor_r == pytest.approx(0.6) and s.duty_factor_l == pytest.approx(0.6)
    assert s.double_support == pytest.approx(0.2) and s.flight == pytest.approx(0.0)
    assert s.phase == pytest.approx(0.5)
    assert s.heel_strikes_r == pytest.approx([float(i) for i in range(1, 13)])
    assert s.heel_strikes_l == pytest.approx([i + 0.5 for i in range(12)])
    assert s.t_start == pytest.approx(4.0)  # first third skipped
    assert s.analysed_strikes_r == pytest.approx([float(i) for i in range(4, 13)])
    assert s.n_strides_r == 8 and s.n_strides_l == 7


def test_walk_backward_signed():
    s = run(WALK, v=-1.2)
    assert s.gait_class == "walk"
    assert s.stride_length == pytest.approx(-1.2) and s.mean_velocity == pytest.approx(-1.2)


def test_run():
    s = run(RUN, v=3.4)
    assert s.gait_class == "run"
    assert s.flight == pytest.approx(200 / 700) and s.double_support == pytest.approx(0.0)
    assert s.duty_factor_r == pytest.approx(250 / 700)
    assert s.stride_duration == pytest.approx(0.7) and s.stride_length == pytest.approx(3.4 * 0.7)
    assert s.phase == pytest.approx(0.5)


def test_hop():
    s = run(HOP, v=1.22)
    assert s.gait_class == "hop"
    assert s.double_support == pytest.approx(200 / 440) and s.flight == pytest.approx(240 / 440)
    assert s.phase == pytest.approx(0.0, abs=1e-9) or s.phase == pytest.approx(1.0)
    assert s.stride_duration == pytest.approx(0.44)


def test_hop_with_small_lag_wraps():
    s = run((440, 200, -10), v=-1.4)  # left lands 10 ms BEFORE right: phase ~0.977
    assert s.gait_class == "hop" and s.phase == pytest.approx(1 - 10 / 440)
    assert s.stride_length == pytest.approx(-1.4 * 0.44)


def test_stand_and_fall():
    t, q, g, c = synth(1000, 1000, 0, v=0.0)  # both feet always down, no strides
    s = gait.analyze(t, q, g, c, BW, False)
    assert s.gait_class == "stand" and s.n_strides_r == 0 and s.heel_strikes_r == ()
    assert s.double_support == pytest.approx(1.0)
    assert run(WALK, v=0.05).gait_class == "stand"  # stepping in place
    f = run(WALK, fell=True)
    assert f.gait_class == "fall" and f.fell
    d = f.to_dict()
    assert d["gait_class"] == "fall" and isinstance(d["heel_strikes_r"], list)
    assert s.to_dict()["stride_length"] is None  # NaN -> None


def test_short_run_is_too_short_to_classify():
    """A 2.7 s walk leaves 1.8 s after the first third: one stride per leg, fewer than MIN_STRIDES,
    so no class (and not 'stand'); the suggested duration is enough; standing still stays 'stand'."""
    s = run(WALK, total_s=2.7)
    assert s.n_strides < gait.MIN_STRIDES and s.mean_velocity == pytest.approx(1.2)
    assert s.gait_class == gait.TOO_SHORT
    assert gait.duration_to_classify(s.stride_duration) == 5.0  # 3 strides of 1 s / (2/3), rounded up
    assert run(WALK, total_s=gait.duration_to_classify(1.0)).gait_class == "walk"
    assert run(WALK, total_s=2.7, v=0.05).gait_class == "stand"  # stepping in place: stand, short or not
    assert gait.too_short_text(1, 1.0) == ("too short to classify (needs 2 strides of one leg after the first "
                                           "third, saw 1; simulate 5 s or more)")
    # a long window without strides is not blamed on the duration
    assert not gait.too_short(0, 1.2, 2 * gait.MIN_STRIDES * gait.MAX_STRIDE_S)


def test_irregular():
    # alternating with neither double support nor flight (a 'grounded run' edge case)
    assert run((1000, 500, 500)).gait_class == "irregular"
    # quarter-phase offset is neither alternating nor in-phase
    assert run((1000, 600, 250)).gait_class == "irregular"


def test_chatter_ignored():
    s = run(WALK, chatter=True)
    assert s.heel_strikes_r == pytest.approx([float(i) for i in range(1, 13)])
    assert s.gait_class == "walk" and s.duty_factor_r == pytest.approx(0.6)


def test_threshold_and_t_skip():
    t, q, g, c = synth(*WALK)
    g[:, 0, 1] = np.where(g[:, 0, 1] > 0, 0.04 * BW, 0.0)  # below 5% BW: right never in contact
    s = gait.analyze(t, q, g, c, BW, False)
    assert s.n_strides_r == 0 and s.heel_strikes_r == ()
    s = gait.analyze(t, q, g, c, BW, False, threshold_bw=0.03, t_skip=2.0)
    assert s.n_strides_r == 10 and s.t_start == 2.0


def test_cycle_curves():
    t, q, g, c = synth(*WALK)
    s = gait.analyze(t, q, g, c, BW, False)
    cc = gait.cycle_curves(t, q, g[:, 0, 1], s.analysed_strikes_r, body_weight=BW)
    p = np.linspace(0, 1, 51)
    assert cc["n_cycles"] == 8 and np.allclose(cc["cycle_pct"], np.arange(0, 101, 2))
    assert np.allclose(cc["hip_deg"], np.degrees(0.3 * np.sin(2 * np.pi * p)), atol=1e-9)
    assert np.allclose(cc["knee_deg"], np.degrees(0.5 * (1 - np.cos(2 * np.pi * p))), atol=1e-9)  # flexion +
    assert np.allclose(cc["ankle_deg"], np.degrees(0.2 * np.cos(2 * np.pi * p)), atol=1e-9)
    assert np.allclose(cc["grf_y_bw"][:29], 1.1) and np.allclose(cc["grf_y_bw"][31:50], 0.0)
    empty = gait.cycle_curves(t, q, g[:, 0, 1], [1.0], body_weight=BW)
    assert empty["n_cycles"] == 0 and np.all(np.isnan(empty["hip_deg"]))


def test_reference_files():
    for kind in ("walk", "run"):
        r = gait.load_reference(kind)
        assert set(r) == {"cycle_pct", *gait.CURVE_KEYS}
        assert r["cycle_pct"].shape == (51,) and r["cycle_pct"][-1] == 100
        for k in gait.CURVE_KEYS:
            assert r[k][0] == pytest.approx(r[k][-1], abs=0.5)  # periodic (run: 5-cycle mean)
    w = gait.load_reference("walk")
    assert w["knee_deg"].max() > 50 and w["grf_y_bw"].max() > 1.0  # knee flexion +, GRF in BW
    with pytest.raises(ValueError, match="available: walk, run"):
        gait.load_reference("hop")


def _periodic(u):
    return np.append(u, u[0])


@pytest.mark.parametrize("key", gait.CURVE_KEYS)
def test_xcorr_self_and_shift(key):
    ref = gait.load_reference("walk")[key]
    assert gait.max_xcorr(ref, ref) == (pytest.approx(1.0), 0.0)
    lagged = _periodic(np.roll(ref[:-1], 3))  # sim(p) = ref(p - 6%)
    R, shift = gait.max_xcorr(lagged, ref)
    assert R == pytest.approx(1.0) and shift == pytest.approx(6.0)
    R, shift = gait.max_xcorr(_periodic(np.roll(ref[:-1], -5)), ref)
    assert R == pytest.approx(1.0) and shift == pytest.approx(-10.0)
    # beyond the allowed 20%: R drops below 1
    R, shift = gait.max_xcorr(_periodic(np.roll(ref[:-1], 15)), ref)
    assert R < 0.999 and abs(shift) <= 20


@pytest.mark.parametrize("key", ["hip_deg", "knee_deg"])
def test_xcorr_inverted_low(key):
    ref = gait.load_reference("walk")[key]
    R, _ = gait.max_xcorr(-ref, ref)
    assert R < 0.5


def test_xcorr_constant_is_nan():
    ref = gait.load_reference("run")["hip_deg"]
    R, shift = gait.max_xcorr(np.ones(51), ref)
    assert np.isnan(R) and shift == 0.0


def test_stance_knee_peak_counts_only_each_legs_own_stance_after_t_start():
    """stance_knee_peak: the largest knee angle (deg) of a leg while its own foot is down, after t_start.
    The right knee reaches +12 deg in stance and +40 deg in swing (not counted); the left +20 deg in
    its stance, but only before t_start; so the peak is 12 deg, and 20 deg with t_start 0."""
    t, q, g, _ = synth(*WALK)
    kr, kl = COORDS.index("knee_angle_r"), COORDS.index("knee_angle_l")
    right = g[:, 0, 1] > 0
    left = g[:, 1, 1] > 0
    q[:, kr] = np.where(right, np.radians(12.0) * (t > 6), np.radians(40.0))
    q[:, kl] = np.where(left & (t < 2), np.radians(20.0), np.radians(-10.0))
    assert gait.stance_knee_peak(t, q, g, BW, 4.0) == pytest.approx(12.0)
    assert gait.stance_knee_peak(t, q, g, BW, 0.0) == pytest.approx(20.0)
    g[:] = 0.0
    assert np.isnan(gait.stance_knee_peak(t, q, g, BW, 0.0))


def test_class_error_is_zero_on_each_class_and_grows_away_from_it():
    """gait.class_error: 0 for the constructed walk, run and hop towards their own class (which classify
    gives them), the formula's value for a limping walk with flight (walk_bkw_fresh's phase 0.36, 3.7 %
    flight), 3 without strides, and monotone along a path from the walk to the hop."""
    for pattern, target in ((WALK, "walk"), (RUN, "run"), (HOP, "hop")):
        g = run(pattern)
        assert g.gait_class == target
        errs = {c: float(gait.class_error(c, g.phase, g.flight, g.double_support)) for c in gait.CLASSES}
        assert errs[target] == pytest.approx(0.0, abs=1e-6)
        assert min(e for c, e in errs.items() if c != target) >= 1.0
    assert gait.class_error("walk", 0.36, 0.037, 0.18) == pytest.approx(0.28 + 0.925)
    assert gait.class_error("walk", 0.5, 0.0, 0.0) == pytest.approx(1.0)  # neither flight nor double support
    assert gait.class_error("run", 0.5, 0.04, 0.01) == pytest.approx(0.25)  # a little double support
    assert gait.class_error("hop", float("nan"), 0.0, 0.0) == 3.0
    phase = np.linspace(0.5, 0.02, 9)
    flight = np.linspace(0.0, 0.06, 9)
    walk, hop = (gait.class_error(c, phase, flight, np.full(9, 0.1)) for c in ("walk", "hop"))
    assert np.all(np.diff(walk) > 0) and np.all(np.diff(hop) < 0)
    with pytest.raises(ValueError, match="class target = 'gallop' not one of walk, hop, run"):
        gait.class_error("gallop", 0.5, 0.0, 0.1)
