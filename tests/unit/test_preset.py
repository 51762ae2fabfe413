"""Presets: the shipped walk_fwd, exact round trip, and one clear message per class of bad field."""
import math

import numpy as np
import pytest

from reflexcore import pathway
from reflexcore.names import COORDS
from reflexcore.preset import (Objective, Preset, PresetError, dumps_preset, list_presets, load_preset,
                               loads_preset, save_preset)


@pytest.fixture(scope="module")
def walk():
    """The fixed starting mean on the walking state (walk_fwd itself changes as it is optimised)."""
    return load_preset("initial_mean")


@pytest.fixture(scope="module")
def text(walk):
    return dumps_preset(walk)


def test_walk_fwd_is_the_walking_state_and_objective(walk):
    w = load_preset("walk_fwd")
    assert w.objective == walk.objective and w.init_positions == walk.init_positions
    assert w.init_velocities == walk.init_velocities


def test_initial_mean_loads(walk):
    assert walk.name == "initial_mean"
    assert "Not a walker" in walk.description
    assert walk.objective == Objective(w_vel=100.0, v_tgt=1.2, sv=0, w_act=1000.0, t_max=30.0)
    d = walk.param_dict()
    assert d["kF.SOL.SOL"] == 1.2 and d["kF.TA.SOL"] == -0.3 and d["c.TA"] == -0.2 and d["kL.ILI.ILI"] == 1.0
    assert sum(v != 0 for v in d.values()) == 14
    scone = [-0.105763, 0, 0.900237, 0.439316, -0.393922, 0.104714, 0.198813, -1.03755, -0.348473]
    assert np.allclose(walk.qpos_si(), scone, atol=1e-6)
    assert walk.init_positions["pelvis_ty"] == 0.900237
    scone_v = [-0.0895989, 1.0757, 0.1543, -1.35971, 0.267883, 0.840122, 3.34368, -3.15281, 1.26642]
    assert np.allclose(walk.qvel_si(), scone_v, atol=1e-6)
    assert "walk_fwd" in list_presets() and "initial_mean" in list_presets()


def test_round_trip_exact(walk, text, tmp_path):
    rng = np.random.default_rng(1)
    p = Preset(name="rt", description='multi\nline "quoted"', params=rng.uniform(pathway.LOWER, pathway.UPPER),
               init_positions=dict(walk.init_positions), init_velocities=dict(walk.init_velocities),
               objective=Objective(w_vel=100.0, v_tgt=None, sv=1, w_act=0.0, t_max=1 / 3),
               meta={"seed": 7, "final_J": 0.1 + 0.2, "cmd": "reflexgait optimise", "gens": [1, 2],
                     "nested": {"x": np.float64(1e-17)}})
    q = loads_preset(dumps_preset(p))
    assert q == p
    assert np.array_equal(q.params, p.params)
    assert dumps_preset(q) == dumps_preset(p)
    assert loads_preset(text) == walk
    out = save_preset(p, tmp_path / "rt.toml")
    assert load_preset(out) == p
    assert [f.name for f in tmp_path.iterdir()] == ["rt.toml"]  # no temp file left behind


def _bad(text, old, new, count=1):
    assert old in text, old
    return text.replace(old, new, count)


@pytest.mark.parametrize("old,new,msg", [
    ('"kL.TA.SOL" = 0.0', '"kL.TA.SOL" = 0.3',
     "walk_fwd.toml: params.kL.TA.SOL = 0.3 out of range [-2, 0] (antagonistic length gains must be <= 0)"),
    ('"c.GLU" = 0.05', '"c.GLU" = 1.5', "params.c.GLU = 1.5 out of range [-1, 1]"),
    ('"kF.SOL.SOL" = 1.2', '"kF.SOL.SOL" = nan', "params.kF.SOL.SOL = nan is not finite"),
    ('"kF.SOL.SOL" = 1.2', '"kF.SOL.SOL" = "big"', "params.kF.SOL.SOL = 'big' is not a number"),
    ('"kF.SOL.SOL" = 1.2', '"kF.SOL.SOLL" = 1.2', "unknown field params.kF.SOL.SOLL (did you mean kF.SOL.SOL"),
    ('"kF.SOL.TA" = 0.0\n', '', "missing field params.kF.SOL.TA"),
    ("knee_angle_r = -22.57007", "knee_angle_r = 30", "init.positions.knee_angle_r = 30 out of range [-120, 10] deg"),
    ("pelvis_ty = 0.900237", "pelvis_ty = 0.2", "init.positions.pelvis_ty = 0.2 out of range [0.5, 2] m"),
    ("hip_flexion_l = 191.57875", "hip_flexion_l = 1500.0", "init.velocities.hip_flexion_l = 1500 out of range [-1000, 1000] deg/s"),
    ("pelvis_tx = 1.0757", "pelvis_tx = 11.0", "init.velocities.pelvis_tx = 11 out of range [-10, 10] m/s"),
    ("hip_flexion_l = 191.57875\n", "", "missing field init.velocities.hip_flexion_l"),
    ("ankle_angle_r = 5.99967", "ankel_angle_r = 5.99967",
     "unknown field init.positions.ankel_angle_r (did you mean ankle_angle_r"),
    ("sv = 0", "sv = 2", "objective.sv = 2 not in {-1, 0, 1}"),
    ("v_tgt = 1.2\n", "", "missing field objective.v_tgt (required when sv = 0)"),
    ("v_tgt = 1.2", "v_tgt = 0.0", "objective.v_tgt = 0 out of range [-10, 10] m/s, nonzero"),
    ("sv = 0", "sv = 1", "objective.v_tgt = 1.2 not allowed when sv = 1"),
    ("w_act = 1000.0", "w_act = -1.0", "objective.w_act = -1 out of range [0, inf)"),
    ("t_max = 30.0", "t_max = 0.0", "objective.t_max = 0 out of range (0, 600] s"),
    ("t_max = 30.0", "t_maxx = 30.0", "unknown field objective.t_maxx (did you mean t_max"),
    ('name = "initial_mean"', 'nmae = "initial_mean"', "unknown field nmae (did you mean name"),
])
def test_bad_fields(text, old, new, msg):
    with pytest.raises(PresetError) as e:
        loads_preset(_bad(text, old, new), source="walk_fwd.toml")
    assert msg in str(e.value)
    assert str(e.value).startswith("walk_fwd.toml: ")


def test_first_bad_field_reported(text):
    t = _bad(text, '"c.GLU" = 0.05', '"c.GLU" = 1.5')
    t = _bad(t, '"c.TA" = -0.2', '"c.TA" = 1.5')
    with pytest.raises(PresetError, match=r"params\.c\.GLU") as e:
        loads_preset(t)
    assert "c.TA" not in str(e.value)


def test_bad_toml_syntax(text):
    with pytest.raises(PresetError, match=r"x\.toml: invalid TOML: .*line 7"):
        loads_preset(_bad(text, "[objective]", "[objective"), source="x.toml")


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(PresetError, match="no such preset file"):
        load_preset(tmp_path / "nope.toml")
    with pytest.raises(PresetError) as e:
        load_preset("walk_fw")
    m = str(e.value)
    assert "unknown preset 'walk_fw'" in m and "available:" in m and "walk_fwd" in m


def test_objective_validation_direct():
    with pytest.raises(PresetError, match=r"objective\.sv = 2 not in"):
        Objective(w_vel=1, v_tgt=None, sv=2, w_act=0, t_max=10)
    with pytest.raises(PresetError, match=r"objective\.v_tgt = 11 out of range"):
        Objective(w_vel=1, v_tgt=11, sv=0, w_act=0, t_max=10)
    o = Objective(w_vel=100, v_tgt=-1.2, sv=0, w_act=1000, t_max=30)
    assert o.v_tgt == -1.2 and isinstance(o.w_vel, float)


def test_preset_object_validation(walk):
    x = walk.params.copy()
    x[pathway.PARAM_INDEX["kL.SOL.SOL"]] = -1
    with pytest.raises(PresetError, match=r"params\.kL\.SOL\.SOL = -1 out of range \[0, 2\]"):
        Preset("x", "", x, walk.init_positions, walk.init_velocities, walk.objective)
    with pytest.raises(PresetError, match="name = 'a b'"):
        Preset("a b", "", walk.params, walk.init_positions, walk.init_velocities, walk.objective)
    p = Preset("x", "", walk.params, walk.init_positions, walk.init_velocities, walk.objective)
    assert list(p.init_positions) == list(COORDS) and p.meta == {}
    assert math.isclose(p.qpos_si()[4], math.radians(walk.init_positions["knee_angle_r"]))


def test_a_nan_in_meta_survives_a_save_and_load_as_the_same_preset():
    """TOML keeps nan; a reloaded preset with nan in its meta (at any depth) equals the one saved, and a
    changed meta value still makes it another preset."""
    import dataclasses
    from reflexcore.preset import dumps_preset, load_preset, loads_preset
    p = dataclasses.replace(load_preset("initial_mean"), meta={"a": float("nan"), "b": [1, float("nan"), {"c": float("nan")}]})
    q = loads_preset(dumps_preset(p))
    assert q == p and q.meta["b"][2]["c"] != q.meta["b"][2]["c"]
    assert dataclasses.replace(q, meta={**q.meta, "a": 1.0}) != p
