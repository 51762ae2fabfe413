"""Undo/redo, the list of changes from the preset, objective editing and export provenance
(app.ui.tuner_state), without a browser."""
from __future__ import annotations

import time

import pytest

from app.ui import tuner_state as TS
from app.ui.tuner_state import TunerState
from app.ui.validation import InputError
from reflexcore.preset import loads_preset, load_preset


@pytest.fixture()
def st():
    return TunerState(load_preset("walk_fwd_mujoco"))


def test_undo_redo_params_positions_objective(st):
    p0 = st.value("c.GLU")
    with pytest.raises(InputError, match="nothing to undo"):
        st.undo()
    st.set_param("c.GLU", 0.25)
    st.set_position("knee_angle_r", -30.0)
    st.set_objective("w_act", 500.0)
    assert st.diff().params == ["c.GLU"] and st.diff().positions == ["knee_angle_r"] and st.diff().objective == ["w_act"]
    g = st.generation
    st.undo()
    assert st.objective.w_act == load_preset("walk_fwd_mujoco").objective.w_act and st.generation > g
    st.undo()
    assert st.positions["knee_angle_r"] == load_preset("walk_fwd_mujoco").init_positions["knee_angle_r"]
    st.undo()
    assert st.value("c.GLU") == p0 and not st.dirty
    st.redo()
    st.redo()
    assert st.value("c.GLU") == 0.25 and st.positions["knee_angle_r"] == -30.0
    st.set_param("c.VAS", 0.1)  # a new edit forgets what could be redone
    with pytest.raises(InputError, match="nothing to redo"):
        st.redo()


def test_a_slider_drag_is_one_undo_step(st, monkeypatch):
    p0 = st.value("c.SOL")
    for v in (0.1, 0.2, 0.3, 0.4):
        st.set_param("c.SOL", v)
    st.undo()
    assert st.value("c.SOL") == p0
    clock = [time.monotonic()]
    monkeypatch.setattr(TS.time, "monotonic", lambda: clock[0])
    st.set_param("c.SOL", 0.1)
    clock[0] += 2 * TS.COALESCE_S
    st.set_param("c.SOL", 0.2)  # later: a step of its own
    st.undo()
    assert st.value("c.SOL") == 0.1


def test_reset_all_is_undoable(st):
    st.set_param("kL.VAS.VAS", 1.5)
    st.reset_all()
    assert not st.dirty
    st.undo()
    assert st.value("kL.VAS.VAS") == 1.5


def test_changes_table_lists_both_values(st):
    assert st.changes_markdown() == ""
    base = load_preset("walk_fwd_mujoco")
    st.set_param("kF.SOL.SOL", 1.7)
    st.set_velocity("pelvis_tx", 1.3)
    st.set_objective("t_max", 12.0)
    table = st.changes_markdown()
    assert "| kF.SOL.SOL | " in table and "| 1.7 |" in table
    assert f"| initial velocity pelvis_tx | {base.init_velocities['pelvis_tx']:g} | 1.3 |" in table
    assert f"| objective.t_max | {base.objective.t_max:g} | 12 |" in table
    assert "1 parameter, 1 initial value, objective (t_max)" in st.dirty_text()


def test_objective_fields_validated_like_a_preset(st):
    assert st.objective.sv == 0 and st.objective.v_tgt == 1.2
    for field, value, msg in [("w_vel", -1, "objective.w_vel = -1 out of range"), ("t_max", 0.0, "objective.t_max = 0"),
                              ("t_max", 700, "out of range (0, 600] s"), ("v_tgt", 0.0, "objective.v_tgt = 0"),
                              ("sv", "2", "objective.sv = '2' is not one of: -1, 0, 1"),
                              ("effort", 1, "objective field = 'effort' is not one of")]:
        with pytest.raises(InputError, match=msg.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
            st.set_objective(field, value)
    st.set_objective("sv", "1")
    assert st.objective.sv == 1 and st.objective.v_tgt is None
    with pytest.raises(InputError, match="applies only with sv = 0"):
        st.set_objective("v_tgt", 1.0)
    st.set_objective("sv", "0")
    assert st.objective.v_tgt == 1.2  # the target speed comes back


def test_export_gets_a_fresh_description_and_provenance(st):
    st.set_param("c.GLU", 0.3)
    st.set_objective("w_act", 10.0)
    p = loads_preset(st.export_text("my_walk"))
    assert p.name == "my_walk" and p.meta["tuned_from"] == "walk_fwd_mujoco"
    assert p.meta["changed"] == ["c.GLU", "objective.w_act"]
    assert p.description.startswith("my_walk: tuned in the browser from walk_fwd_mujoco")
    assert p.description != load_preset("walk_fwd_mujoco").description and p.objective.w_act == 10.0
