"""The five gait presets are defined as issue 5 and the paper's Table 3 say (objectives, initial states).

Whether they walk, hop and run is not claimed yet (see README, 'Gait presets'); this checks their
definitions, which the searches start from.
"""
from __future__ import annotations

import pytest

from reflexcore.names import COORDS
from reflexcore.preset import list_presets, load_preset

TABLE3 = {  # w_vel, v_tgt, sv, w_act (PAPER.md section 4)
    "walk_fwd": (100, 1.2, 0, 1000), "walk_bkw": (100, -1.2, 0, 1000),
    "hop_fwd": (100, None, 1, 0), "hop_bkw": (100, None, -1, 0), "run": (100, None, 1, 0),
}


def test_all_five_presets_ship():
    assert set(TABLE3) <= set(list_presets())


@pytest.mark.parametrize("name", sorted(TABLE3))
def test_objective_is_table3(name):
    o = load_preset(name).objective
    assert (o.w_vel, o.v_tgt, o.sv, o.w_act, o.t_max) == (*TABLE3[name], 30.0)


def test_walk_bkw_is_walk_fwd_time_reversed():
    fwd, bkw = load_preset("initial_mean"), load_preset("walk_bkw")
    assert bkw.init_positions == fwd.init_positions
    assert all(bkw.init_velocities[c] == -fwd.init_velocities[c] for c in COORDS)


@pytest.mark.parametrize("name, direction", [("hop_fwd", 1), ("hop_bkw", -1)])
def test_hops_start_with_legs_in_phase(name, direction):
    p = load_preset(name)
    for j in ("hip_flexion", "knee_angle", "ankle_angle"):
        assert p.init_positions[f"{j}_r"] == p.init_positions[f"{j}_l"]
        assert p.init_velocities[f"{j}_r"] == p.init_velocities[f"{j}_l"]
    assert direction * p.init_velocities["pelvis_tx"] > 1.0


def test_run_starts_fast_with_legs_apart():
    p = load_preset("run")
    assert p.init_velocities["pelvis_tx"] >= 3.0
    assert abs(p.init_positions["knee_angle_r"] - p.init_positions["knee_angle_l"]) > 45
