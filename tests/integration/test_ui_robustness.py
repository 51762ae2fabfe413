"""The robustness readout (app.ui.robustness): bisection of the largest push walk_fwd_mujoco survives, on
real simulations, checked by simulating just below and just above the answer."""
from __future__ import annotations

import threading

import pytest

from app.ui import robustness as R
from app.ui.push import Push
from app.ui.tuner_state import TunerState
from reflexcore.preset import load_preset


@pytest.fixture(scope="module")
def base():
    from reflexcore.simulator import simulate

    st = TunerState(load_preset("walk_fwd_mujoco"))
    snap = st.snapshot()
    ro = simulate(snap.params, snap.coords, snap.velocities, 8.0)
    return snap, ro


def _falls(snap, force, direction, t):
    from app.ui.sim import pushable_simulator, step_with_push

    sim, xfrc = pushable_simulator(snap.physics)
    sim.reset(snap.params, snap.coords, snap.velocities, t_end=t + R.AFTER_S, record_dt=None)
    xfrc[...] = 0.0
    push = Push("pelvis", force, direction, t, R.DURATION)
    while step_with_push(sim, xfrc, push, 500):
        pass
    return bool(sim.result().fell[0])


def test_bisection_brackets_the_largest_push(base, monkeypatch):
    snap, ro = base
    t = R.push_phase(ro)
    assert t is not None and t >= R.PHASE_AFTER_S
    monkeypatch.setattr(R, "TOLERANCE", 20.0)  # a coarse bracket keeps the test short
    lo, hi = R.largest_push(snap, "pelvis", 0.0, t, lambda: False)
    assert hi is not None and 0.0 <= lo < hi <= R.FORCE_MAX and hi - lo <= 20.0
    assert _falls(snap, hi, 0.0, t)
    if lo > 0:
        assert not _falls(snap, lo, 0.0, t)


def test_probe_reports_and_can_be_cancelled(base, monkeypatch):
    snap, ro = base
    monkeypatch.setattr(R, "TOLERANCE", 200.0)
    got, done = [], threading.Event()

    def on_update(gen, res):
        got.append((gen, res.text()))
        if res.done:
            done.set()
    probe = R.RobustnessProbe(on_update)
    try:
        probe.request(7, snap, ro, "torso")
        assert done.wait(240)
    finally:
        probe.stop()
    assert all(g == 7 for g, _ in got)
    final = got[-1][1]
    assert final.startswith("**Largest push survived** (0.1 s on the torso at the heel strike t = ")
    assert "forward" in final and "backward" in final and " N" in final
