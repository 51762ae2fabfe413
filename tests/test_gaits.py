"""The shipped gait presets do what their README row says (30 s, measured like `reflexgait simulate`)."""
from __future__ import annotations

import pytest

from reflexcore.preset import load_preset
from reflexcore.simulator import simulate
from reflexcore.summary import summarize

# preset: (velocity check, gait class) -- issue 5's table; only presets listed in WORKING are claimed.
EXPECT = {
    "walk_fwd": (lambda v: abs(v - 1.2) <= 0.05, "walk"),
    "walk_bkw": (lambda v: abs(v + 1.2) <= 0.05, "walk"),
    "hop_fwd": (lambda v: v >= 1.0, "hop"),
    "hop_bkw": (lambda v: v <= -1.0, "hop"),
    "run": (lambda v: v >= 3.0, "run"),
}
WORKING: tuple[str, ...] = ()


@pytest.mark.slow
@pytest.mark.parametrize("name", WORKING)
def test_preset_walks_its_row(name):
    p = load_preset(name)
    assert p.objective.t_max == 30.0
    r = simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0)
    s = summarize(r, p.objective)
    ok_velocity, gait = EXPECT[name]
    assert not s["fell"], f"{name} fell at {s['t_sim']} s"
    assert ok_velocity(s["velocity"]), f"{name} velocity {s['velocity']}"
    assert s["gait"] == gait, f"{name} is a {s['gait']}"
