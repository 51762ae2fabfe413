"""The tuner's state logic without a browser: validation, dirty marker, resets, restarts, summaries,
playback clock, preset import/export, optimisation form and controller, background runner."""
from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from app.ui import playback as PB
from app.ui import run_summary as RS
from app.ui import tuner_state as TS
from app.ui import validation as V
from app.ui.playback import Playback
from app.ui.tuner_state import TunerState
from app.ui.validation import InputError
from reflexcore import pathway
from reflexcore.names import COORDS
from reflexcore.preset import dumps_preset, load_preset, loads_preset


@pytest.fixture()
def preset():
    return load_preset("walk_fwd_mujoco")


@pytest.fixture()
def st(preset):
    return TunerState(preset)


# --- single values ----------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [True, "0.5", None, [0.5], float("nan"), float("inf"), -float("inf")])
def test_check_number_refuses_non_numbers_and_non_finite(bad):
    with pytest.raises(InputError):
        V.check_number(bad, -1, 1, "x")


def test_check_number_range_and_open_bound():
    assert V.check_number(1, -1, 1, "x") == 1.0
    assert V.check_number(np.float32(0.5), -1, 1, "x") == 0.5
    with pytest.raises(InputError, match=r"out of range \[-1, 1\] deg"):
        V.check_number(1.5, -1, 1, "x", "deg")
    with pytest.raises(InputError, match=r"out of range \(0, 2\]"):
        V.check_number(0.0, 0, 2, "sigma", lo_open=True)


def test_check_int_and_choice():
    assert V.check_int(3.0, 1, 5, "n") == 3
    with pytest.raises(InputError, match="whole number"):
        V.check_int(2.5, 1, 5, "n")
    with pytest.raises(InputError):
        V.check_int(0, 1, 5, "n")
    assert V.check_choice("a", ("a", "b"), "c") == "a"
    for bad in ("z", 1, None):
        with pytest.raises(InputError, match="not one of"):
            V.check_choice(bad, ("a", "b"), "c")


def test_check_param_every_kind_bounds_and_signs():
    for p in pathway.PARAMS:
        assert V.check_param(p.name, p.lower) == p.lower
        assert V.check_param(p.name, p.upper) == p.upper
        with pytest.raises(InputError, match="out of range"):
            V.check_param(p.name, p.upper + 0.01)
        with pytest.raises(InputError, match="out of range"):
            V.check_param(p.name, p.lower - 0.01)
        with pytest.raises(InputError):
            V.check_param(p.name, float("nan"))
    with pytest.raises(InputError, match="homonymous length gains must be >= 0"):
        V.check_param("kL.GLU.GLU", -0.1)
    with pytest.raises(InputError, match="antagonistic length gains must be <= 0"):
        V.check_param("kL.GLU.ILI", 0.1)
    with pytest.raises(InputError, match="unknown parameter"):
        V.check_param("kL.GLU.XYZ", 0.0)
    with pytest.raises(InputError, match="not a number"):
        V.check_param("c.GLU", "0.1")


def test_position_velocity_speed_ranges():
    assert V.check_position("knee_angle_r", -20) == -20.0
    with pytest.raises(InputError, match=r"initial knee_angle_r = 30 out of range \[-120, 10\] deg"):
        V.check_position("knee_angle_r", 30)
    with pytest.raises(InputError, match="m"):
        V.check_position("pelvis_ty", 0.1)
    assert V.check_velocity("pelvis_tx", 9.9) == 9.9
    with pytest.raises(InputError, match="m/s"):
        V.check_velocity("pelvis_tx", 11)
    with pytest.raises(InputError, match="deg/s"):
        V.check_velocity("hip_flexion_r", 1001)
    with pytest.raises(InputError, match="unknown coordinate"):
        V.check_velocity("elbow", 0)
    assert V.check_speed(0.1) == 0.1 and V.check_speed(4) == 4.0
    for bad in (0.05, 4.5, 0, float("nan"), "2"):
        with pytest.raises(InputError):
            V.check_speed(bad)


# --- state vs preset ------------------------------------------------------------------------------

def test_set_param_restarts_and_marks_dirty(st, preset):
    assert not st.dirty and "matches preset" in st.dirty_text()
    g = st.generation
    assert st.set_param("kF.SOL.SOL", 1.5)
    assert st.generation == g + 1
    assert st.value("kF.SOL.SOL") == 1.5
    assert st.dirty and st.diff().params == ["kF.SOL.SOL"]
    assert "modified" in st.dirty_text() and "1 parameter" in st.dirty_text()
    assert not st.set_param("kF.SOL.SOL", 1.5)  # same value: no restart
    assert st.generation == g + 1
    st.set_param("kF.SOL.SOL", float(preset.params[pathway.PARAM_INDEX["kF.SOL.SOL"]]))
    assert not st.dirty  # back to the preset's value: clean again


def test_invalid_param_changes_nothing(st):
    before, g = st.params.copy(), st.generation
    for name, v in (("kL.GLU.GLU", -0.5), ("c.TA", 1.5), ("kF.TA.TA", float("inf")), ("nope", 0.0),
                    ("c.TA", True)):
        with pytest.raises(InputError):
            st.set_param(name, v)
    assert np.array_equal(st.params, before) and st.generation == g


def test_reset_one_muscle_and_all(st, preset):
    st.set_param("c.GLU", 0.5)
    st.set_param("kF.GLU.RF", -1.0)
    st.set_param("c.TA", 0.3)
    st.set_position("knee_angle_r", -40.0)
    names = st.reset_target("GLU")
    assert names[0] == "c.GLU" and all(n.split(".")[1] == "GLU" for n in names)
    assert len(names) == 1 + 2 * len(pathway.SOURCES["GLU"])
    assert st.value("c.GLU") == preset.params[pathway.PARAM_INDEX["c.GLU"]]
    assert st.value("kF.GLU.RF") == preset.params[pathway.PARAM_INDEX["kF.GLU.RF"]]
    assert st.value("c.TA") == 0.3  # other muscles untouched
    assert st.diff().params == ["c.TA"] and st.diff().positions == ["knee_angle_r"]
    with pytest.raises(InputError):
        st.reset_target("XYZ")
    g = st.generation
    st.reset_all()
    assert not st.dirty and st.generation > g


def test_initial_state_edit_restarts(st):
    g = st.generation
    assert st.set_position("hip_flexion_r", 30.0)
    assert st.generation == g + 1
    assert st.set_velocity("pelvis_tx", 1.3)
    assert st.generation == g + 2
    snap = st.snapshot()
    assert snap.generation == st.generation
    assert snap.coords[COORDS.index("hip_flexion_r")] == pytest.approx(math.radians(30.0))
    assert snap.velocities[COORDS.index("pelvis_tx")] == 1.3  # m/s stay m/s
    with pytest.raises(InputError):
        st.set_position("hip_flexion_r", 200.0)
    assert st.positions["hip_flexion_r"] == 30.0 and st.generation == g + 2
    assert "2 initial values" in st.dirty_text()


def test_import_bad_preset_text_refused(st, preset):
    before = (st.params.copy(), dict(st.positions), st.preset.name, st.generation)
    good = dumps_preset(preset)
    bad_texts = [
        "this is = not [ toml",
        good.replace('"kL.GLU.GLU" = ', '"kL.GLU.GLU" = -1.0 #'),
        good.replace("knee_angle_r = -22.57007", "knee_angle_r = 50.0"),
        good.replace('name = "walk_fwd_mujoco"', 'name = "bad name!"'),
        good.replace("[params]", "[params]\n\"kL.XX.YY\" = 0.0"),
        b"\xff\xfe\x00binary",
        b"x" * (V.MAX_PRESET_BYTES + 1),
        12345,
    ]
    for text in bad_texts:
        with pytest.raises(InputError) as ei:
            st.import_text(text, source="bad.toml")
        assert str(ei.value)
        assert np.array_equal(st.params, before[0]) and st.positions == before[1]
        assert st.preset.name == before[2] and st.generation == before[3]
    with pytest.raises(InputError, match=r"params\.kL\.GLU\.GLU = -1 out of range"):
        st.import_text(bad_texts[1], source="bad.toml")


def test_import_good_preset_and_export_round_trip(st, preset):
    text = dumps_preset(preset).replace('name = "walk_fwd_mujoco"', 'name = "other"').replace(
        '"c.GLU" = ', '"c.GLU" = 0.25 #')
    p = st.import_text(text.encode(), source="other.toml")
    assert p.name == "other" and st.preset.name == "other" and not st.dirty
    assert st.value("c.GLU") == 0.25
    st.set_param("kF.VAS.VAS", 0.777)
    st.set_velocity("knee_angle_l", 12.5)
    out = loads_preset(st.export_text("tuned"))
    assert out.name == "tuned" and out.meta.get("tuned_from") == "other"
    assert np.array_equal(out.params, st.params)
    assert out.init_velocities == st.velocities and out.init_positions == st.positions
    assert out.objective == st.objective
    with pytest.raises(InputError):
        st.export_text("no spaces allowed")


def test_set_params_vector_validated(st):
    x = st.params.copy()
    x[pathway.PARAM_INDEX["kL.TA.TA"]] = -1.0
    with pytest.raises(InputError):
        st.set_params(x)
    with pytest.raises(InputError):
        st.set_params(np.zeros(3))
    y = pathway.clip_vector(np.full(pathway.N_PARAMS, 0.1))
    st.set_params(y)
    assert np.array_equal(st.params, y)


# --- summary text -------------------------------------------------------------------------------------

def test_describe_texts():
    assert RS.describe("fell", 3.2, None, 150.0) == "falls at t = 3.20 s · J = 150"
    assert RS.describe("diverged", 1.0, None).startswith("simulation diverged at t = 1.00 s")
    s = RS.describe("done", 10.0, {"gait": "walk", "velocity": 1.1834}, 12.34)
    assert s == "walks at 1.18 m/s · walk · J = 12.34"
    assert RS.describe("done", 10, {"gait": "run", "velocity": 3.4}).startswith("runs at 3.40 m/s")
    assert RS.describe("done", 10, {"gait": "hop", "velocity": -1.39}).startswith("hops at -1.39 m/s")
    assert RS.describe("done", 10, {"gait": "stand", "velocity": 0.01}).startswith("stands (0.01 m/s)")
    assert "irregular" in RS.describe("done", 10, {"gait": "irregular", "velocity": None})
    from reflexcore.gait import too_short_text
    from reflexcore.summary import headline
    short = {"gait": "too short to classify", "velocity": 1.1, "n_strides": 1, "gait_note": too_short_text(1, 1.0)}
    line = RS.describe("done", 3.0, short)
    assert line.startswith("moves at 1.10 m/s, too short to classify (needs 2 strides of one leg")
    # the page's words are the CLI's
    assert line.split(" · ")[0] == headline(dict(short, diverged=False, fell=False, cost=1.0)).split("  (J")[0]
    assert RS.RunSummary(3.0, dict(short, status="done", t_sim=3.0, cost=1.0)).gait_class == "too short to classify"
    standing = {"gait": "stand", "velocity": 0.01, "n_strides": 0}
    assert RS.describe("done", 10, standing).startswith("stands (0.01 m/s)")


def test_summarise_real_rollout(preset):
    from reflexcore.objective import cost
    from reflexcore.simulator import simulate

    r = simulate(preset.params, preset.qpos_si(), preset.qvel_si(), 2.0)
    obj = TS.objective_for_choice(TS.OWN_OBJECTIVE, preset.objective, 2.0)
    s = RS.summarise(r, obj, 2.0)
    assert s.J == pytest.approx(cost(r.distance, r.t_sim, r.effort, obj))
    if r.status == "fell":
        assert s.text.startswith(f"falls at t = {r.t_sim:.2f} s") and s.gait_class == "fall"
    else:
        assert s.gait_class in ("walk", "run", "hop", "stand", "irregular", "too short to classify")
    from reflexcore.summary import summarize
    assert dict(s.data) == summarize(r, obj)  # the same numbers as `reflexgait simulate`


def test_objective_choices(preset):
    own = preset.objective
    assert TS.objective_for_choice(TS.OWN_OBJECTIVE, own) == own
    o = TS.objective_for_choice("Walk Bkw", own, 5.0)
    assert (o.w_vel, o.v_tgt, o.sv, o.w_act, o.t_max) == (100.0, -1.2, 0, 1000.0, 5.0)
    assert TS.objective_for_choice("Hop Bkw", own).sv == -1
    r, h = TS.objective_for_choice("Run", own), TS.objective_for_choice("Hop Fwd", own)
    assert r == h  # the paper: same objective, different initial state
    with pytest.raises(InputError):
        TS.objective_for_choice("Swim", own)


def test_optimize_form_validation():
    f = TS.OptimizeForm()
    assert f.set("generations", 2.0) == 2 and f.generations == 2
    assert f.set("objective", "Run") == "Run"
    assert f.set("sigma", 0.5) == 0.5
    for k, v in (("generations", 0), ("popsize", 1), ("popsize", 3.5), ("sigma", 0.0), ("sigma", 3),
                 ("duration", -1), ("duration", float("nan")), ("seed", -1), ("objective", "x"), ("nope", 1)):
        before = dict(vars(f))
        with pytest.raises(InputError):
            f.set(k, v)
        assert dict(vars(f)) == before


# --- playback ------------------------------------------------------------------------------------------

def test_playback_clock():
    pb = Playback(0.01)
    pb.advance(1.0, 5.0, False)
    assert pb.t == 0.0  # paused: nothing moves
    pb.play()
    pb.set_speed(2.0)
    pb.advance(0.5, 5.0, False)
    assert pb.t == pytest.approx(1.0)
    pb.advance(10.0, 3.0, False)  # record still growing: wait at its end
    assert pb.t == 3.0 and pb.playing and pb.waiting
    assert pb.advance(1.0, 3.0, True, PB.end_text("fell", 3.0))  # the run fell: stop with a message
    assert not pb.playing and "Fell at t = 3.00 s" in pb.message
    pb.step(3.0)
    assert pb.t == 3.0  # never past the record
    pb.reset()
    assert pb.t == 0.0 and not pb.playing
    pb.step(3.0)
    assert pb.t == pytest.approx(0.01) and not pb.playing
    pb.play()
    pb.advance(0.1, None, False)  # nothing recorded yet
    assert pb.waiting and pb.t == pytest.approx(0.01)
    pb.restart()
    assert pb.t == 0.0 and pb.playing
    with pytest.raises(InputError):
        pb.set_speed(10)
    assert pb.speed == 2.0


def test_sample_index():
    t = np.arange(5) * 0.01
    assert PB.sample_index(t, -1) == (0, 0, 0.0)
    assert PB.sample_index(t, 1.0) == (4, 4, 0.0)
    i, j, w = PB.sample_index(t, 0.025)
    assert (i, j) == (2, 3) and w == pytest.approx(0.5)


# --- background runner ---------------------------------------------------------------------------------

def test_runner_preview_then_final_and_supersede(st):
    from app.ui.sim import SimRunner

    got, done = [], threading.Event()

    def on_update(u):
        got.append(u)
        if u.phase == "final" and u.generation == st.generation:
            done.set()

    r = SimRunner(on_update, preview_horizon=1.0)
    try:
        st.objective = TS.objective_for_choice(TS.OWN_OBJECTIVE, st.objective, 2.0)
        r.request(st.snapshot())
        st.set_param("c.GLU", 0.1)
        r.request(st.snapshot())  # supersedes the first before it is simulated (debounce)
        assert done.wait(60)
        phases = [(u.generation, u.phase) for u in got]
        assert (st.generation, "preview") in phases and (st.generation, "final") in phases
        assert all(g == st.generation for g, _ in phases)
        pre = next(u for u in got if u.phase == "preview")
        fin = next(u for u in got if u.phase == "final")
        assert pre.summary.horizon == 1.0 and fin.summary.horizon == 2.0
        n = len(pre.rollout.time)
        assert np.array_equal(pre.rollout.coords[:n - 1], fin.rollout.coords[:n - 1])  # same run
        assert pre.wall_s < 5.0
    finally:
        r.stop()


# --- optimisation controller with a stand-in job --------------------------------------------------------

class _FakeJob:
    instances: list = []

    def __init__(self, preset, settings, checkpoint):
        self.preset, self.settings, self.checkpoint = preset, settings, checkpoint
        self.running = False
        self.gen = 0
        _FakeJob.instances.append(self)

    def start(self, resume=True):
        self.running = True
        self.resume = resume
        self.checkpoint.write_text("ckpt")

    def poll(self):
        if not self.running:
            return []
        self.gen += 1
        best = np.asarray(self.preset.params, float)
        return [{"generation": self.gen, "best": 10.0 / self.gen, "median": 20.0 / self.gen, "sigma": 0.2,
                 "evals": 4 * self.gen, "evals_per_s": 8.0, "eta_s": 1.0, "done": False, "best_params": best}]

    def best_params(self):
        return np.asarray(self.preset.params, float)

    def stop(self):
        self.running = False

    def history(self):
        return []


class _FakeSettings:
    def __init__(self, generations, seed, sigma, popsize, duration, workers=1):
        self.__dict__.update(locals())


def test_optimizer_controller(monkeypatch, tmp_path, st):
    import types

    from app.ui import optimizer as O

    fake = types.SimpleNamespace(OptimizeSettings=_FakeSettings, OptimizationJob=_FakeJob)
    monkeypatch.setattr(O, "_optimize_module", lambda: fake)
    c = O.OptimizerController(tmp_path)
    form = TS.OptimizeForm(objective="Run", generations=3, popsize=4, duration=1.0)
    ck = c.start(st.current_preset(), form)
    job = _FakeJob.instances[-1]
    assert job.preset.objective.sv == 1 and job.preset.objective.t_max == 1.0
    assert job.settings.popsize == 4 and job.settings.generations == 3
    with pytest.raises(InputError, match="already running"):
        c.start(st.current_preset(), form)
    c.poll()
    c.poll()
    assert c.progress.generation == 2 and c.progress.best == 5.0 and c.progress.history_gen == [1, 2]
    assert np.array_equal(c.best_params(), st.params)
    c.stop()
    assert not c.running
    # same settings: the same checkpoint (resume); more generations too
    assert c.start(st.current_preset(), form) == ck
    c.stop()
    form.generations = 10
    assert c.start(st.current_preset(), form) == ck
    c.stop()
    # the run's best loaded into the sliders: Start still resumes that run (its own starting mean)
    best = pathway.clip_vector(st.params + 0.05)
    st.set_params(best)
    c.note_loaded(best)
    assert c.start(st.current_preset(), form) == ck
    assert np.array_equal(_FakeJob.instances[-1].preset.params, load_preset("walk_fwd_mujoco").params)
    c.stop()
    # best loaded but the initial state edited: a new run, from the sliders (the best)
    st.set_velocity("pelvis_tx", 1.1)
    assert c.start(st.current_preset(), form) != ck
    assert np.array_equal(_FakeJob.instances[-1].preset.params, best)
    c.stop()
    st.set_velocity("pelvis_tx", load_preset("walk_fwd_mujoco").init_velocities["pelvis_tx"])
    # sliders edited by hand, or another seed: a new run from the sliders
    st.set_param("c.GLU", 0.42)
    assert c.start(st.current_preset(), form) != ck
    assert _FakeJob.instances[-1].preset.params[pathway.PARAM_INDEX["c.GLU"]] == 0.42
    c.stop()
    st.set_params(best)
    form.seed = 7
    assert c.start(st.current_preset(), form) != ck


def test_optimizer_missing_module_is_an_input_error(monkeypatch, tmp_path, st):
    from app.ui import optimizer as O

    def missing():
        raise InputError("optimisation is not available: no module")
    monkeypatch.setattr(O, "_optimize_module", missing)
    with pytest.raises(InputError, match="not available"):
        O.OptimizerController(tmp_path).start(st.current_preset(), TS.OptimizeForm())


# --- the serve subcommand ------------------------------------------------------------------------------

def test_serve_parser_defaults_and_bad_preset():
    import argparse

    from app import serve_cmd
    from reflexcore.preset import PresetError

    ap = argparse.ArgumentParser()
    serve_cmd.add_parser(ap.add_subparsers(dest="command"))
    a = ap.parse_args(["serve"])
    assert (a.host, a.port, a.preset, a.rerun_port, a.func) == ("127.0.0.1", 8080, "walk_fwd", None, serve_cmd.run)
    a = ap.parse_args(["serve", "--host", "0.0.0.0", "--port", "0", "--preset", "x", "--rerun-port", "9100"])
    assert (a.host, a.port, a.preset, a.rerun_port) == ("0.0.0.0", 0, "x", 9100)
    with pytest.raises(SystemExit):
        ap.parse_args(["serve", "--port", "70000"])
    with pytest.raises(PresetError, match="unknown preset"):  # refused before any port is bound
        serve_cmd.run(ap.parse_args(["serve", "--preset", "no_such_preset", "--port", "0"]))


def test_every_icon_the_panels_use_exists():
    """viser's Icon enum names icons its archive lacks (PIN_OFF): the page would fail to build."""
    import re
    from pathlib import Path

    import viser
    import viser._icons as icons

    ui = Path(__file__).resolve().parents[2] / "app" / "ui"
    names = set(re.findall(r"viser\.Icon\.(\w+)", "".join(p.read_text() for p in ui.glob("*.py"))))
    assert len(names) > 10
    for n in sorted(names):
        icons.svg_from_icon(getattr(viser.Icon, n))


def test_time_step_choice_refuses_others_and_outlives_a_preset_load(st, preset):
    """set_timestep takes only TIMESTEP_CHOICES' labels (a one-line refusal naming the field and the choices,
    nothing changed); a new step restarts the run and is in the snapshot; it is no preset change (not in the
    diff or undo) and stays when a preset is loaded."""
    from app.ui.tuner_state import TIMESTEP_CHOICES
    gen = st.generation
    with pytest.raises(InputError) as e:
        st.set_timestep("0.7 ms")
    msg = str(e.value)
    assert "time step" in msg and all(k in msg for k in TIMESTEP_CHOICES) and "\n" not in msg
    assert st.timestep == 0.001 and st.generation == gen and not st.set_timestep("1 ms")
    assert st.set_timestep("0.25 ms") and st.generation == gen + 1 and st.snapshot().timestep == 0.00025
    assert not st.dirty and st.timestep_label() == "0.25 ms"
    st.load(preset)
    assert st.timestep == 0.00025
