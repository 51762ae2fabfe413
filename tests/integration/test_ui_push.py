"""Push perturbation from the page (app.ui.push, app.ui.sim): validation, the recovery measure on
synthetic heel strikes, and real simulations of walk_fwd_mujoco with and without a push."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from app.ui import tuner_state as TS
from app.ui.push import Push, check_push, recovery, recovery_text
from app.ui.tuner_state import TunerState
from app.ui.validation import InputError
from reflexcore.preset import load_preset


def test_check_push_names_the_field_and_range():
    p = check_push("torso", 250, 180, 1.5, 0.1, 10.0)
    assert p == Push("torso", 250.0, 180.0, 1.5, 0.1)
    assert p.vector() == pytest.approx((-250.0, 0.0, 0.0), abs=1e-9)
    assert Push("pelvis", 100.0, 90.0).vector() == pytest.approx((0.0, 0.0, 100.0), abs=1e-9)
    for args, msg in [(("head", 1, 0, 1, 0.1), "push body = 'head' is not one of: pelvis, torso"),
                      (("torso", 5000, 0, 1, 0.1), "push force = 5000 out of range [0, 3000] N"),
                      (("torso", 100, 270, 1, 0.1), "push direction = 270 out of range [-180, 180] deg"),
                      (("torso", 100, 0, 1, 0.0), "push duration = 0 out of range"),
                      (("torso", 100, 0, 10.0, 0.1), "push start = 10 s must be before the run's end"),
                      (("torso", "a lot", 0, 1, 0.1), "push force = 'a lot' is not a number")]:
        with pytest.raises(InputError, match=msg.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
            check_push(*args, t_max=10.0)


def test_recovery_counts_strides_back_to_the_old_rhythm():
    push = Push(start=3.0, duration=0.2)
    # strides of 1.0 s before, then 1.3, 1.15, 1.02, 1.01, 0.99 after the push ends at 3.2 s
    strikes = [0.5, 1.5, 2.5, 3.3, 4.6, 5.75, 6.77, 7.78, 8.77]
    r = recovery(push, strikes, "done", 10.0)
    assert r["strides_after"] == 5 and r["recovery_strides"] == 3 and not r["fell"]
    assert "after 3 strides (5 strides after the push)" in recovery_text(push, r)
    never = recovery(push, [0.5, 1.5, 2.5, 3.3, 4.6, 5.9, 7.2], "done", 8.0)
    assert never["recovery_strides"] is None and "not back within 5 %" in recovery_text(push, never)
    fell = recovery(push, strikes[:3], "fell", 4.1)
    assert fell["fell"] and fell["after_push_s"] == pytest.approx(1.1)
    assert recovery_text(push, fell) == "Falls at t = 4.10 s, 1.10 s after the push started."


def _run(snap, horizon):
    from app.ui.sim import SimRunner

    done, out = threading.Event(), {}

    def on_update(u):
        if u.phase in ("final", "error"):
            out["u"] = u
            done.set()
    r = SimRunner(on_update, preview_horizon=horizon)
    try:
        r.request(snap)
        assert done.wait(120)
    finally:
        r.stop()
    assert out["u"].phase == "final", out["u"].message
    return out["u"]


def test_push_resimulates_from_its_start():
    st = TunerState(load_preset("walk_fwd_mujoco"))
    st.objective = TS.objective_for_choice(TS.OWN_OBJECTIVE, st.objective, 4.0)
    base = _run(st.snapshot(), 4.0)
    st.set_push(Push("torso", 0.0, 0.0, 1.0, 0.2))
    zero = _run(st.snapshot(), 4.0)
    assert np.array_equal(zero.rollout.coords, base.rollout.coords)  # a zero force changes nothing
    st.set_push(Push("torso", 400.0, 0.0, 1.0, 0.2))
    hard = _run(st.snapshot(), 4.0)
    ro, b = hard.rollout, base.rollout
    n = int(np.count_nonzero(ro.time < 1.0))
    assert np.array_equal(ro.coords[:n], b.coords[:n])  # identical up to the push
    assert not np.allclose(ro.coords[ro.time < 1.3][-5:], b.coords[b.time < 1.3][-5:])
    assert base.summary.status == "done" and hard.summary.status == "fell"
    assert hard.summary.push_result["fell"] and hard.summary.push_result["t_fall"] > 1.0
    st.set_push(Push("pelvis", 20.0, 180.0, 1.0, 0.1))  # a small backward push: it walks on
    soft = _run(st.snapshot(), 4.0)
    assert soft.summary.status == "done" and not soft.summary.push_result["fell"]
    assert soft.summary.push_result["strides_after"] >= 1
    assert not np.array_equal(soft.rollout.coords, base.rollout.coords)
