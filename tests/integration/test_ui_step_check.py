"""The tuner's time-step check (app.ui.step_check): the current run repeated at the step sweep's steps in the
background, checked against reflexcore.step_size's own runs of the same preset, and its cancellation."""
from __future__ import annotations

import threading

import numpy as np

from app.ui import step_check as S
from app.ui.tuner_state import TunerState
from reflexcore.preset import load_preset
from reflexcore.step_size import step_sweep, sweep_steps


def test_check_steps_repeats_the_step_sweeps_runs_and_names_the_falls():
    """walk_fwd_mujoco, 12 s at 1, 0.75 and 0.5 ms: each step's time lasted and fall equal step_size.step_sweep's
    (simulate + summarize), its velocity over whole strides too; it falls at 0.75 ms (measured 5.8 s), which the
    readout names, and the verdict says it is not a gait at every step."""
    p = load_preset("walk_fwd_mujoco")
    snap = TunerState(p).snapshot()
    seen = []
    res = S.check_steps(snap, 12.0, lambda: False, lambda r: seen.append(len(r.steps)), n=3)
    ref = step_sweep(p, sweep_steps(3), 12.0)
    assert seen == [1, 2, 3] and res.done
    assert res.steps == [r["timestep"] for r in ref]
    assert res.t_sim == [r["t_sim"] for r in ref] and res.fell == [r["fell"] for r in ref]
    assert np.allclose(res.velocity, [r["velocity"] for r in ref], rtol=0, atol=1e-9)
    assert res.fell == [False, True, False], res
    text = res.text()
    assert text.startswith("**Time steps** (the run's 12 s at each of 3 from 1 ms down to 0.5 ms): lasts at 2 of 3")
    assert f"falls at 0.75 ms ({res.t_sim[1]:.1f} s)" in text and "not a gait of the physics" in text


def test_a_newer_request_supersedes_the_running_check():
    """The probe reports under the generation it was asked for; a second request abandons the first mid-check,
    so only the second one finishes."""
    snap = TunerState(load_preset("walk_fwd_mujoco")).snapshot()
    got, started, done = [], threading.Event(), threading.Event()

    def on_update(gen, res):
        got.append((gen, len(res.steps), res.done))
        started.set()
        if gen == 2 and res.done:
            done.set()
    probe = S.StepCheckProbe(on_update)
    try:
        probe.request(1, snap, 30.0)
        assert started.wait(120)  # the first check is under way: one of its 11 runs is done
        probe.request(2, snap, 3.0)
        assert done.wait(240)
    finally:
        probe.stop()
    assert got[0][0] == 1 and not any(gen == 1 and finished for gen, _, finished in got), got
    assert [n for gen, n, _ in got if gen == 2] == list(range(1, S.N_STEPS + 1))
