"""The page's gait-cycle chart data (app.ui.cycle_view) equals what reflexcore.summary reports."""
from __future__ import annotations

import numpy as np
import pytest

from reflexcore.preset import load_preset


@pytest.fixture(scope="module")
def walk():
    from reflexcore.simulator import simulate

    p = load_preset("walk_fwd_mujoco")
    r = simulate(p.params, p.qpos_si(), p.qvel_si(), 8.0)
    return p, r


def test_cycle_data_matches_the_summary(walk):
    from app.ui.cycle_view import cycle_data
    from reflexcore.preset import objective_for
    from reflexcore.summary import summarize

    p, r = walk
    d = cycle_data(r)
    s = summarize(r, objective_for(p, 8.0))
    assert d["reference"] == s["reference"] == "walk" and d["n_cycles"] >= 3
    for name in ("hip", "knee", "ankle", "grf"):
        c = d[name]
        assert c["R"] == pytest.approx(s[f"R_{name}"], abs=1e-12)
        assert c["pct"].shape == c["mean"].shape == c["ref"].shape == (51,)
        assert np.all(c["lo"] <= c["mean"] + 1e-12) and np.all(c["hi"] >= c["mean"] - 1e-12)
        assert np.any(c["hi"] > c["lo"])  # cycles differ a little: a spread


def test_no_cycle_no_chart():
    from app.ui.cycle_view import cycle_data
    from reflexcore.simulator import simulate

    p = load_preset("walk_fwd_mujoco")
    r = simulate(p.params, p.qpos_si(), p.qvel_si(), 0.8)  # shorter than the analysis' skip
    assert cycle_data(r) is None


@pytest.mark.parametrize("name, duration, words", [
    ("initial_mean", 5.0, "it falls at t = 0.8"),   # falls before a cycle
    ("walk_fwd_mujoco", 3.0, "too short to classify"),     # walks, but too short to have two strikes analysed
])
def test_no_cycle_reason_is_the_reports(name, duration, words):
    """The page and `reflexgait report` say why there is no cycle with one line, built from the
    rollout alone; it is no_cycle_text of the run's full summary."""
    from app.ui.cycle_view import cycle_data
    from reflexcore import gait
    from reflexcore.preset import objective_for
    from reflexcore.simulator import simulate
    from reflexcore.summary import no_cycle_reason, no_cycle_text, summarize

    p = load_preset(name)
    r = simulate(p.params, p.qpos_si(), p.qvel_si(), duration, physics=p.physics)
    assert cycle_data(r) is None
    reason = no_cycle_reason(r)
    g = gait.analyze(r.time, r.coords, r.grf, r.com, r.body_weight, r.fell)
    assert reason == no_cycle_text(summarize(r, objective_for(p, duration)), g.t_start, len(g.analysed_strikes_r))
    assert words in reason
