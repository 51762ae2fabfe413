"""The five gait presets: defined as the paper's Table 3 says (objectives, initial states), and
each simulated for its full 30 s against its target row (docs/results.md: no fall, velocity,
gait class).

A row that no preset reaches yet is marked xfail(strict=True) in REACHED: the test still runs and
must fail, so a preset that starts to pass (or a claimed one that stops) turns the suite red until
the table, the README and this list agree.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from reflexcore.names import COORDS
from reflexcore.preset import list_presets, load_preset
from reflexcore.simulator import simulate
from reflexcore.objective import TABLE3
from reflexcore.summary import summarize

ROOT = Path(__file__).resolve().parents[2]




def test_the_engine_is_the_build_the_presets_were_tuned_on():
    """The presets are chaotic trajectories tuned on one MuJoCo build (pyproject's pin): under 4.1.0
    walk_fwd_mujoco goes 1.28 m/s, out of its row (README, 'Gait presets'). Say so plainly, not as a gait failure."""
    import re
    from pathlib import Path

    import mujoco
    pin = re.search(r'"mujoco==([0-9.]+)"', (Path(__file__).parents[2] / "pyproject.toml").read_text())
    assert pin, "pyproject.toml must pin mujoco to the build the presets were tuned on"
    assert mujoco.__version__ == pin.group(1), (
        f"mujoco {mujoco.__version__} is installed; the presets were tuned on {pin.group(1)}: "
        f"pip install -e . installs it")


def test_all_five_presets_ship():
    assert set(TABLE3) <= set(list_presets())


@pytest.mark.parametrize("name", sorted(TABLE3))
def test_objective_is_table3(name):
    o = load_preset(name).objective
    assert o == TABLE3[name]


def test_walk_bkw_is_walk_fwd_time_reversed():
    fwd, bkw = load_preset("initial_mean"), load_preset("walk_bkw")
    assert bkw.init_positions == fwd.init_positions
    assert all(bkw.init_velocities[c] == -fwd.init_velocities[c] for c in COORDS)


@pytest.mark.parametrize("name, direction", [("hop_fwd", 1), ("hop_fwd_mujoco", 1), ("hop_bkw_mujoco", -1)])
def test_hops_start_with_legs_in_phase(name, direction):
    p = load_preset(name)
    for j in ("hip_flexion", "knee_angle", "ankle_angle"):
        assert p.init_positions[f"{j}_r"] == p.init_positions[f"{j}_l"]
        assert p.init_velocities[f"{j}_r"] == p.init_velocities[f"{j}_l"]
    assert direction * p.init_velocities["pelvis_tx"] >= 1.0


def test_run_starts_fast_with_legs_apart():
    p = load_preset("run")
    assert p.init_velocities["pelvis_tx"] >= 3.0
    assert abs(p.init_positions["knee_angle_r"] - p.init_positions["knee_angle_l"]) > 45


# the target rows (docs/results.md): preset -> (velocity check, gait class)
ROWS = {
    "walk_fwd": (lambda v: abs(v - 1.20) <= 0.05, "walk"),
    "walk_bkw": (lambda v: abs(v + 1.20) <= 0.05, "walk"),
    "hop_fwd": (lambda v: v >= 1.0, "hop"),
    "hop_bkw": (lambda v: v <= -1.0, "hop"),
    "run": (lambda v: v >= 3.0, "run"),
}
REACHED = {"walk_fwd", "walk_bkw", "run", "hop_bkw"}  # presets that meet their row today (README, 'Gait presets')


@functools.cache
def _thirty_s(name: str) -> dict:
    """summarize() of the preset's 30 s run (every Table 3 objective's t_max) at the product's time step on its
    own physics (as `simulate --json`); computed once per preset for all the tests of this module."""
    p = load_preset(name)
    return summarize(simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=p.physics), p.objective)


@pytest.fixture(scope="module")
def thirty_seconds():
    """_thirty_s of each row's preset."""
    assert all(TABLE3[name].t_max == 30.0 for name in ROWS)
    return {name: _thirty_s(name) for name in ROWS}


@pytest.mark.parametrize("name", [n if n in REACHED else pytest.param(
    n, marks=pytest.mark.xfail(strict=True, reason="no preset meets this row yet")) for n in ROWS])
def test_preset_meets_its_row(name, thirty_seconds):
    s = thirty_seconds[name]
    speed_ok, klass = ROWS[name]
    assert not s["fell"] and s["t_sim"] >= 30.0 - 1e-6, f"{name} falls at {s['t_sim']} s"
    assert s["velocity"] is not None and speed_ok(s["velocity"]), f"{name}: velocity {s['velocity']} m/s"
    assert s["gait"] == klass, f"{name}: gait class {s['gait']!r}, expected {klass!r}"


@functools.cache
def _survivors(name: str) -> int:
    """How many of the gait test's 8 draws of 0.001 noise on all 71 parameters (RandomState(0), clipped)
    keep the preset going 30 s (reflexcore.tunability.noise_survival, seed 0); computed once per preset."""
    from reflexcore.tunability import noise_survival
    p = load_preset(name)
    return int(noise_survival(p, p.params, 0.001, [0]).sum())


def _nudged_survivors(*names: str) -> dict:
    """_survivors of each preset, by name."""
    return {n: _survivors(n) for n in names}


@pytest.fixture(scope="module")
def nudged_survivors():
    """_nudged_survivors of the three forward walkers, computed once for their tests."""
    return _nudged_survivors("walk_fwd_mujoco", "walk_fwd_robust", "walk_fwd_tunable")


def _thirty_s_at_both_steps(name: str) -> dict:
    """summarize() of the preset's 30 s at 1 ms, after asserting it also lasts 30 s at dt 0.5 ms."""
    from reflexcore.evaluate import evaluate_batch
    p = load_preset(name)
    assert evaluate_batch(p.params[None], p, timestep=0.0005).t_sim[0] >= 30.0 - 1e-6, f"{name} falls at 0.5 ms"
    return _thirty_s(name)


def test_walk_fwd_robust_walks_and_outlasts_walk_fwd_mujoco_under_perturbations(nudged_survivors):
    """walk_fwd_robust walks 30 s, also at dt 0.5 ms, and more of 8 fixed 0.001-noise copies of it keep
    walking for 30 s than of walk_fwd_mujoco, which it was refined from (README, 'Gait presets')."""
    s = _thirty_s_at_both_steps("walk_fwd_robust")
    assert not s["fell"] and s["gait"] == "walk" and 1.0 < s["velocity"] < 1.3
    assert nudged_survivors["walk_fwd_robust"] > nudged_survivors["walk_fwd_mujoco"], nudged_survivors


def test_walk_fwd_tunable_keeps_walking_after_most_nudges(nudged_survivors):
    """walk_fwd_tunable (docs/results.md, 'Fragility') walks 30 s at 1.0-1.3 m/s, also at dt 0.5 ms, and of the
    gait test's 8 draws of 0.001 noise on all 71 parameters at least 6 keep walking 30 s (measured: 6),
    more than walk_fwd_robust's (4)."""
    s = _thirty_s_at_both_steps("walk_fwd_tunable")
    assert not s["fell"] and s["gait"] == "walk" and 1.0 < s["velocity"] < 1.3, s
    alive = nudged_survivors
    assert alive["walk_fwd_tunable"] >= 6 and alive["walk_fwd_tunable"] > alive["walk_fwd_robust"], alive


def test_the_run_runs_with_flight_and_the_papers_stride(thirty_seconds):
    """README ('Gait presets'): the run (its row is tested above, on the paper's physics) has flight
    phases and no double support, alternates its feet, and its strides are near the paper's Table 1
    run (1.94 m in 0.57 s): measured 1.76 m in 0.58 s, 24 % flight."""
    from reflexcore.physics import PAPER
    assert load_preset("run").physics == PAPER
    s = thirty_seconds["run"]
    assert s["flight"] > 0.15 and s["double_support"] < 0.005, s  # README: 23 %, none
    assert abs(s["phase_lr"] - 0.5) < 0.05, s["phase_lr"]
    assert 1.65 < s["stride_length"] < 1.95 and 0.54 < s["stride_duration"] < 0.64, s


@pytest.fixture(scope="module")
def run_twins():
    """stability.twin_growth of run and run_robust: 30 s twins 1e-4 rad/s apart along probes 0-2."""
    from reflexcore import stability
    from reflexcore.physics import PAPER
    from reflexcore.simulator import BatchSimulator
    return {q.name: stability.twin_growth(BatchSimulator(6, nthread=2, physics=PAPER),
                                          np.repeat(q.params[None], 3, axis=0), q.qpos_si(), q.qvel_si(), 30.0,
                                          seed=np.arange(3)) for q in map(load_preset, ("run", "run_robust"))}


@pytest.fixture(scope="module")
def run_nudged():
    """_nudged_survivors of the two runs, computed once for their tests."""
    return _nudged_survivors("run", "run_robust")


def test_the_run_is_near_a_cycle_and_survives_most_nudges(run_twins, run_nudged):
    """README ('Gait presets'): the Run row's preset also runs 30 s at dt 0.5 ms. Its twins along probes 0-2
    last at least 28 s (measured 28.7, 30, 30 s; the staged search's run, before its climb: 10-15 s), and
    grow a perturbation by less than the 30 s bound of docs/results.md ('Stability'), 0.7 e-folds per stride
    for a run's 52 strides (measured 0.45, 0.56, 0.22). Of the gait test's 8 draws of 0.001 parameter noise
    at least 5 run on 30 s (measured 5; before the climb: 1)."""
    s = _thirty_s_at_both_steps("run")
    assert not s["fell"] and s["gait"] == "run" and s["velocity"] >= 3.0, s
    tw = run_twins["run"]
    assert np.all(tw.survival >= 28.0) and np.all(tw.growth < 0.7), (tw.survival, tw.growth)
    assert run_nudged["run"] >= 5, run_nudged


def test_run_robust_is_the_most_robust_run(run_twins, run_nudged):
    """README ('Gait presets'): run_robust runs 30 s on the paper's physics at 2.9-3.0 m/s (run class), also
    at dt 0.5 ms, just below the row. Its twins 1e-4 rad/s apart along probes 0-2 all run 30 s, and of the
    gait test's 8 draws of 0.001 parameter noise at least 6 run on 30 s (measured 8), at least as many as of
    run's, which was climbed from it towards the row."""
    from reflexcore.physics import PAPER
    _found_on("run_robust", PAPER, "run")
    s = _thirty_s_at_both_steps("run_robust")
    assert not s["fell"] and s["gait"] == "run" and 2.9 < s["velocity"] < 3.0, s
    assert np.all(run_twins["run_robust"].survival >= 30.0 - 1e-6), run_twins["run_robust"].survival
    assert run_nudged["run_robust"] >= 6 and run_nudged["run_robust"] >= run_nudged["run"], run_nudged


def test_the_paper_physics_walker_is_what_its_description_says():
    """walk_fwd_paper (README, 'Gait presets'): found on the paper's physics and played there; walks
    more than 6 s near the target speed before it falls (not yet a gait), and on MuJoCo's contact
    its parameters fall sooner."""
    from reflexcore.physics import LEGACY, PAPER
    p = _found_on("walk_fwd_paper", PAPER, "walk_fwd")
    s = _thirty_s("walk_fwd_paper")
    assert s["fell"] and 6.0 < s["t_sim"] < 30.0, s["t_sim"]
    assert 1.0 < s["v_mean_objective"] < 1.4, s["v_mean_objective"]
    legacy = simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=LEGACY)
    assert legacy.fell and legacy.t_sim < s["t_sim"]


def test_the_hunt_crossley_walker_meets_the_walk_fwd_row_on_the_papers_contact_and_activation():
    """walk_fwd_hc (README, 'Gait presets'): found on Hunt-Crossley contact and Hyfydy's activation with the
    relaxed muscle start. It walks 30 s there in the Walk Fwd row's speed (1.20 +- 0.05 m/s over whole
    strides; measured 1.185), also at dt 0.5 and 0.25 ms, and all four curves correlate with Winter at least
    as the paper's did (.90/.89/.79/.93; measured .901/.919/.931/.944). With SCONE's start, and on MuJoCo's
    contact, its parameters fall within 2 s."""
    from reflexcore.physics import Physics
    p = load_preset("walk_fwd_hc")
    _meets_the_walk_fwd_row(_at_three_steps("walk_fwd_hc", Physics("hunt_crossley", "hyfydy", "relaxed"), "walk_fwd"))
    for other in (Physics("hunt_crossley", "hyfydy", "controller"), Physics("mujoco", "hyfydy", "relaxed")):
        r = simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=other)
        assert r.fell and r.t_sim < 2.0, (other, r.t_sim)


def test_the_scone_start_walker_walks_at_the_rows_speed_on_the_papers_whole_physics():
    """walk_fwd_scone (README, 'Gait presets'): continued from walk_fwd_hc by blending its relaxed muscle
    start into SCONE's, then searched for the row's speed and Winter's ground force. On the paper's contact,
    activation and start it walks 30 s at 1 ms (and at 0.5 ms) in the walk class at the Walk Fwd row's
    1.20 +- 0.05 m/s (measured 1.197); hip, knee and ankle correlate with Winter at least as the paper's did
    (.90/.89/.79; measured .95/.94/.89; GRF .917 against the paper's .93 is not asserted: not met), its
    twins along three probes grow slower per stride than the 30 s bound, 6 of the gait test's 8 nudges walk
    on (the issue's tunability aim), and walk_fwd_hc's parameters fall within 2 s here."""
    from reflexcore import stability
    from reflexcore.physics import PAPER
    p = _found_on("walk_fwd_scone", PAPER, "walk_fwd")
    s = _thirty_s_at_both_steps("walk_fwd_scone")
    assert not s["fell"] and s["gait"] == "walk" and abs(s["velocity"] - 1.20) <= 0.05, s
    assert s["R_hip"] >= 0.90 and s["R_knee"] >= 0.89 and s["R_ankle"] >= 0.79, s
    tw = stability.preset_twins(p, 30.0, probes=3)
    assert np.all(tw.growth < stability.growth_bound(30.0, abs(s["stride_duration"]))), tw.growth
    assert _nudged_survivors("walk_fwd_scone")["walk_fwd_scone"] >= 6
    old = load_preset("walk_fwd_hc")
    r = simulate(old.params, old.qpos_si(), old.qvel_si(), 30.0, physics=PAPER)
    assert r.fell and r.t_sim < 2.0, r.t_sim


def test_walk_fwd_meets_the_whole_walk_fwd_row_and_takes_most_nudges():
    """walk_fwd (README, 'Gait presets'): found fresh from the shared initial mean on the paper's contact,
    activation and start (walk_fwd_unclimbed), climbed for survival under parameter noise of 0.001, then blended
    back 0.25 of the way. It walks 30 s at 1 ms in the walk class at the Walk Fwd row's 1.20 +- 0.05 m/s
    (measured 1.242) with all four curves correlating with Winter at least as the paper's did (.90/.89/.79/.93;
    measured .909/.908/.867/.942); it also walks 30 s at 0.5 and 0.25 ms, its twins along three probes grow slower
    per stride than the 30 s bound, at least 6 of the gait test's 8 nudges walk on (the issue's tunability aim;
    measured 7), more than of walk_fwd_unclimbed's (4), and the initial mean falls within 2 s from the same start."""
    from reflexcore.physics import PAPER
    _meets_the_walk_fwd_row(_walker("walk_fwd", PAPER, "walk_fwd", 6, "initial_mean"))
    alive = _nudged_survivors("walk_fwd", "walk_fwd_unclimbed")
    assert alive["walk_fwd"] > alive["walk_fwd_unclimbed"], alive


def test_walk_fwd_unclimbed_meets_the_whole_walk_fwd_row_too():
    """walk_fwd_unclimbed (the search's walker before the climb): the whole Walk Fwd row at 1 ms (measured 1.232 m/s,
    R .908/.908/.866/.943), 30 s at 0.5 and 0.25 ms, twins below the 30 s bound, at least 4 of the 8 nudges."""
    from reflexcore.physics import PAPER
    _meets_the_walk_fwd_row(_walker("walk_fwd_unclimbed", PAPER, "walk_fwd", 4, "initial_mean"))


def _meets_the_walk_fwd_row(s: dict) -> None:
    """The Walk Fwd row beyond no fall and walk class: 1.20 +- 0.05 m/s over whole strides, and hip, knee, ankle
    and GRF correlating with Winter at least as the paper's did (.90/.89/.79/.93)."""
    assert abs(s["velocity"] - 1.20) <= 0.05, s
    assert s["R_hip"] >= 0.90 and s["R_knee"] >= 0.89 and s["R_ankle"] >= 0.79 and s["R_grf"] >= 0.93, s


def _found_on(name: str, physics, row: str):
    """The preset, after asserting it is on `physics` with `row`'s objective (a TABLE3 key)."""
    p = load_preset(name)
    assert p.physics == physics and p.objective == TABLE3[row]
    return p


def _parent_falls(p, parent: str) -> None:
    """`parent`'s parameters fall within 2 s from p's start on p's physics."""
    r = simulate(load_preset(parent).params, p.qpos_si(), p.qvel_si(), 30.0, physics=p.physics)
    assert r.fell and r.t_sim < 2.0, r.t_sim


def _at_three_steps(name: str, physics, row: str) -> dict:
    """The preset is on `physics` with `row`'s objective (a TABLE3 key) and walks 30 s in the walk class at 1 ms,
    also lasting 30 s at 0.5 and 0.25 ms. Returns the 30 s summary at 1 ms."""
    from reflexcore.evaluate import evaluate_batch
    p = _found_on(name, physics, row)
    s = _thirty_s_at_both_steps(name)
    assert evaluate_batch(p.params[None], p, timestep=0.00025).t_sim[0] >= 30.0 - 1e-6, "falls at 0.25 ms"
    assert not s["fell"] and s["gait"] == "walk", s
    return s


def _walker(name: str, physics, row: str, nudges: int, parent: str) -> dict:
    """The checks of a walker found on the paper's contact: its physics and `row`'s objective (a TABLE3 key); 30 s
    at 1, 0.5 and 0.25 ms, walk class; twins along three probes growing slower per stride than the 30 s bound; at
    least `nudges` of the gait test's 8 nudges walking on; `parent`'s parameters falling within 2 s on this physics
    from this preset's start. Returns the 30 s summary at 1 ms."""
    from reflexcore import stability
    p = load_preset(name)
    s = _at_three_steps(name, physics, row)
    tw = stability.preset_twins(p, 30.0, probes=3)
    assert np.all(tw.growth < stability.growth_bound(30.0, abs(s["stride_duration"]))), tw.growth
    assert _nudged_survivors(name)[name] >= nudges
    _parent_falls(p, parent)
    return s


def _backward_walker(name: str, physics, v_max: float, nudges: int, parent: str) -> dict:
    """_walker's checks with Walk Bkw's objective (every backward preset's start: the time-reversed Gait10
    state), and a velocity <= v_max (m/s). Returns the 30 s summary at 1 ms."""
    s = _walker(name, physics, "walk_bkw", nudges, parent)
    assert s["velocity"] <= v_max, s
    return s


def test_the_scone_start_backward_walker_walks_30_s_on_the_papers_whole_physics():
    """walk_bkw_scone (README, 'Gait presets'): continued from walk_bkw_hc by blending its relaxed muscle
    start into SCONE's, then two speed stages. On the paper's contact, activation and start it walks
    backwards 30 s at 1, 0.5 and 0.25 ms in the walk class at -1.12 m/s or faster (measured -1.14 at 1 ms;
    the row's -1.20 +- 0.05 is not met), its twins along three probes grow slower per stride than the 30 s
    bound, at least 4 of the gait test's 8 nudges walk on, and walk_bkw_hc's parameters fall within 2 s here."""
    from reflexcore.physics import PAPER
    _backward_walker("walk_bkw_scone", PAPER, -1.12, 4, "walk_bkw_hc")


def test_the_fresh_backward_walker_shuffles_on_the_papers_whole_physics_and_takes_every_nudge():
    """walk_bkw_short (README, 'Gait presets'): found fresh from the shared initial mean on the paper's whole
    physics. It walks backwards 30 s at 1, 0.5 and 0.25 ms in the walk class, slower than the row (measured
    -0.79 m/s at 1 ms), in strides far shorter and quicker than walk_bkw_scone's (measured 0.49 m in 0.61 s
    against 1.80 m in 1.58 s); its twins along three probes grow slower per stride than the 30 s bound; all 8
    of the gait test's nudges walk on (walk_bkw_scone: 4); and the initial mean's parameters, which its search
    started from, fall within 2 s from the same start."""
    from reflexcore.physics import PAPER
    s = _backward_walker("walk_bkw_short", PAPER, -0.7, 8, "initial_mean")
    assert s["velocity"] > -1.0, s
    assert -0.8 < s["stride_length"] < 0 and 0 < s["stride_duration"] < 0.8, s


def test_the_fresh_backward_walker_at_the_rows_speed_lasts_30_s_at_two_steps_and_takes_most_nudges():
    """walk_bkw_fresh (README, 'Gait presets'; a search in progress): found fresh from the shared initial mean on
    the paper's whole physics with walk_fwd's recipe. It walks backwards 30 s at 1 and 0.5 ms at the Walk Bkw
    row's speed or faster (measured -1.26 m/s over whole strides at 1 ms), in strides between walk_bkw_short's
    and walk_bkw_scone's and near the paper's 0.83 m in 0.69 s (measured 0.93 m in 0.73 s), and at least 6 of
    the gait test's 8 nudges walk on (measured 7); the initial mean's parameters, which its search started
    from, fall within 2 s from the same start. Its class (irregular: some flight, a limp) is not the row's."""
    from reflexcore.physics import PAPER
    p = _found_on("walk_bkw_fresh", PAPER, "walk_bkw")
    s = _thirty_s_at_both_steps("walk_bkw_fresh")
    assert not s["fell"] and s["velocity"] <= -1.2, s
    assert -1.2 < s["stride_length"] < -0.6 and 0.6 < s["stride_duration"] < 0.9, s
    assert _survivors("walk_bkw_fresh") >= 6
    _parent_falls(p, "initial_mean")


def _half_step_survivors(preset) -> int:
    """How many of 32 draws of 0.001 noise on all 71 parameters (RandomState(0), clipped; the gait test's 8 first)
    walk 30 s from the preset's start at dt 0.5 ms."""
    from reflexcore.evaluate import evaluate_batch
    from reflexcore.stability import neighbours
    ev = evaluate_batch(neighbours(preset.params, 0.001, 32, seed=0), preset, duration=30.0, timestep=0.0005)
    return int((ev.t_sim >= 30.0 - 1e-6).sum())


def test_the_long_stride_backward_walker_walks_at_three_steps_and_takes_every_nudge():
    """walk_bkw_long (README, 'Gait presets'; a search in progress): walk_bkw_fresh's search with another seed at
    its last step, then stages that rank the walk class, then the survival climb with every draw at 1 and 0.5 ms.
    On the paper's whole physics it walks backwards 30 s in the walk class at 1, 0.5 and 0.25 ms, at the Walk Bkw
    row's speed or faster (measured -1.28 m/s at 1 ms, 0.03 past the band), with double support and no flight, in
    strides longer than the paper's 0.83 m in 0.69 s (measured 1.28 m in 1.00 s) and its stance knee at most 5 deg
    past straight (measured +4.5); its twins along three probes grow slower per stride than the 30 s bound; all 8
    of the gait test's nudges walk on; the initial mean's parameters fall within 2 s from its start. At 0.5 ms most
    nudged copies walk on too (measured 28 of 32), where the set before the climb (a search file) walked on a
    sliver (measured 12 of 32)."""
    from reflexcore.physics import PAPER
    s = _backward_walker("walk_bkw_long", PAPER, -1.2, 8, "initial_mean")
    assert s["double_support"] > 0.1 and s["flight"] == 0.0, s
    assert -1.7 < s["stride_length"] < -1.2 and 0.9 < s["stride_duration"] < 1.3, s
    assert s["knee_stance_peak"] <= 5.0, s
    climbed = _half_step_survivors(load_preset("walk_bkw_long"))
    before = _half_step_survivors(load_preset(ROOT / "docs" / "search-files" / "walk_bkw_long_unclimbed.toml"))
    assert climbed >= 24 and before <= climbed - 8, (climbed, before)


def test_the_hunt_crossley_backward_walker_walks_30_s_at_three_step_sizes():
    """walk_bkw_hc (README, 'Gait presets'): found on Hunt-Crossley contact and Hyfydy's activation with the
    relaxed muscle start, every candidate of its contact step at 1 and 0.5 ms (--both-steps). It walks 30 s
    there at 1, 0.5 and 0.25 ms, backwards in the walk class at -1.05 m/s or faster (measured -1.10; the row's
    -1.20 +- 0.05 is not met), its twins along three probes grow slower per stride than the 30 s bound, and
    at least 5 of the gait test's 8 nudges walk on. walk_bkw_mujoco's parameters fall within 2 s on this physics."""
    from reflexcore.physics import Physics
    _backward_walker("walk_bkw_hc", Physics("hunt_crossley", "hyfydy", "relaxed"), -1.05, 5, "walk_bkw_mujoco")


def test_walk_bkw_is_a_limit_cycle_of_the_default_step_slowed_from_walk_bkw_long():
    """walk_bkw (README, 'Gait presets'), the Walk Bkw row's preset (test_preset_meets_its_row: 30 s, walk class,
    -1.20 +- 0.05 m/s): walk_bkw_long climbed for survival under parameter noise at 1 ms with a speed target inside
    the row's band. On the paper's whole physics its twins along three probes grow slower per stride than the 30 s
    bound and all three walk 30 s, at least 6 of the gait test's 8 nudges walk on (measured 7), and walk_bkw_long itself walks faster than
    the band, so the climb is what brought it in. It is a gait of the 1 ms model: at 0.5 ms it falls within 5 s
    (measured 2.6 s; docs/results.md, 'Time steps'). walk_bkw_mujoco, the row's walker on MuJoCo's contact, still meets
    the row there, and each falls within 2 s on the other's physics."""
    from reflexcore import stability
    from reflexcore.evaluate import evaluate_batch
    from reflexcore.physics import PAPER
    p = _found_on("walk_bkw", PAPER, "walk_bkw")
    s = _thirty_s("walk_bkw")
    tw = stability.preset_twins(p, 30.0, probes=3)
    assert np.all(tw.growth < stability.growth_bound(30.0, abs(s["stride_duration"]))), tw.growth
    assert np.all(tw.survival >= 30.0 - 1e-6), tw.survival
    assert _survivors("walk_bkw") >= 6
    assert _thirty_s("walk_bkw_long")["velocity"] < -1.25
    assert evaluate_batch(p.params[None], p, timestep=0.0005).t_sim[0] < 5.0
    old = _thirty_s("walk_bkw_mujoco")
    assert not old["fell"] and old["gait"] == "walk" and abs(old["velocity"] + 1.20) <= 0.05, old
    _parent_falls(p, "walk_bkw_mujoco")
    _parent_falls(load_preset("walk_bkw_mujoco"), "walk_bkw")


def test_each_run_runs_on_its_own_physics_only():
    """README ('Gait presets'): run_mujoco, the run found on MuJoCo's contact, still runs 30 s there at
    >= 3.0 m/s (run class) and falls within 2 s on the paper's physics; run's parameters, found on the
    paper's physics, fall within 2 s on MuJoCo's contact."""
    from reflexcore.physics import LEGACY, PAPER
    old, new = load_preset("run_mujoco"), load_preset("run")
    assert old.physics == LEGACY and old.objective == TABLE3["run"]
    s = summarize(simulate(old.params, old.qpos_si(), old.qvel_si(), 30.0, physics=LEGACY), old.objective)
    assert not s["fell"] and s["gait"] == "run" and s["velocity"] >= 3.0, s
    for p, other in ((old, PAPER), (new, LEGACY)):
        r = simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=other)
        assert r.fell and r.t_sim < 2.0, (p.name, r.t_sim)


def test_a_backward_hop_with_a_basin_at_the_finer_steps_falls_at_the_default_step():
    """docs/search-files/hop_bkw_fine.toml (docs/results.md, 'Hops at the finer time steps'): Hop Bkw's objective on
    the paper's whole physics. At 0.5 ms it hops backwards 30 s (hop class, both feet in phase) at the row's speed
    (<= -1.0 m/s; measured -1.336) and its twins along three probes grow slower per stride than the 30 s bound: a
    limit cycle, where every hop before grew a perturbation 2.3-2.9x per hop. At 0.25 ms it hops on at nearly the
    same speed (within 0.05 m/s; measured -1.349). At the default step it falls (measured 8.1 s), so the Hop Bkw
    row, which asks for 30 s at 1 ms, is not met by it."""
    from reflexcore import stability
    from reflexcore.physics import PAPER
    from reflexcore.simulator import BatchSimulator
    p = load_preset(ROOT / "docs" / "search-files" / "hop_bkw_fine.toml")
    assert p.physics == PAPER and p.objective == TABLE3["hop_bkw"]
    fine = {dt: summarize(simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=p.physics, timestep=dt),
                          p.objective) for dt in (0.0005, 0.00025)}
    for s in fine.values():
        assert not s["fell"] and s["gait"] == "hop" and s["velocity"] <= -1.0, s
    assert abs(fine[0.0005]["velocity"] - fine[0.00025]["velocity"]) < 0.05
    sim = BatchSimulator(6, nthread=2, physics=p.physics, timestep=0.0005)
    tw = stability.twin_growth(sim, np.repeat(p.params[None], 3, axis=0), p.qpos_si(), p.qvel_si(), 30.0,
                               seed=np.arange(3))
    assert np.all(tw.growth < stability.growth_bound(30.0, abs(fine[0.0005]["stride_duration"]))), tw.growth
    assert np.all(tw.survival >= 30.0 - 1e-6), tw.survival
    assert simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=p.physics).fell


@pytest.mark.parametrize("path", [ROOT / "presets" / "hop_fwd.toml", ROOT / "docs" / "search-files" / "hop_fwd_p16101.toml"],
                         ids=["hop_fwd", "hop_fwd_p16101"])
def test_the_hop_fwd_leads_ride_unstable_cycles(path):
    """presets/hop_fwd.toml and docs/search-files/hop_fwd_p16101.toml (docs/results.md, 'Hop Fwd on the paper's
    physics'): the longest forward hops found on the paper's physics with implicit limits, Hop Fwd's objective, from a
    standing and from the apex start. Why the row is not met: each hops forward with both feet in phase (its strides
    before the fall are of the hop class) at the row's speed (>= 1.0 m/s over its strides; measured 1.32 and 1.06)
    and falls after more than 5 s (measured 8.12 and 7.27 s), while its twins along three probes grow faster per
    stride than the 30 s bound (measured 0.88, 0.73, 0.64 against 0.47; 1.09, 1.15, 1.07 against 0.44) and fall
    sooner than it does (measured 4.9-5.3 and 4.2-4.8 s): its survival is the start's transient fitted to an unstable
    cycle, not a limit cycle."""
    import dataclasses
    from reflexcore import stability
    from reflexcore.gait import classify
    from reflexcore.physics import PAPER
    p = load_preset(path)
    assert p.physics == dataclasses.replace(PAPER, limits="implicit") and p.objective == TABLE3["hop_fwd"]
    r = simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=p.physics)
    s = summarize(r, p.objective)
    strides = classify(False, s["n_strides"], s["velocity"], s["phase_lr"], s["double_support"], s["flight"])
    assert s["fell"] and 5.0 < r.t_sim < 30.0 and strides == "hop" and s["velocity"] >= 1.0, s
    tw = stability.preset_twins(p, 30.0, probes=3)
    assert np.all(tw.growth > stability.growth_bound(30.0, s["stride_duration"])), tw.growth
    assert np.all(tw.survival < r.t_sim), tw.survival


def test_a_forward_hop_with_a_pitch_assist_is_a_limit_cycle_that_needs_the_assist():
    """docs/search-files/hop_fwd_assist27.toml (docs/results.md, 'Hop Fwd with a pitch assist'): Hop Fwd's objective
    from the standing start with a damper of 27.2 N m s/rad on the trunk's pitch (not the paper's physics; found at
    100 and lowered rung by rung, tools/assist_chain.py). With it the model hops forward 30 s with both feet in phase
    (measured 0.56 m/s, 48 % flight) and its twins along three probes grow slower per hop than the 30 s bound (measured
    0.23, 0.11, 0.07 against 0.47): a limit cycle, as no unassisted forward hop is. Without the assist the same
    parameters fall within 2 s (measured 1.0-1.35 s for every rung of the chain): the hop still leans on it."""
    import dataclasses
    from reflexcore import stability
    from reflexcore.physics import PAPER
    p = load_preset(ROOT / "docs" / "search-files" / "hop_fwd_assist27.toml")
    assert p.physics == dataclasses.replace(PAPER, limits="implicit", pitch_assist=27.2491)
    assert p.objective == TABLE3["hop_fwd"]
    s = summarize(simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=p.physics), p.objective)
    assert not s["fell"] and s["gait"] == "hop" and s["velocity"] > 0.3, s
    tw = stability.preset_twins(p, 30.0, probes=3)
    assert np.all(tw.growth < stability.growth_bound(30.0, s["stride_duration"])), tw.growth
    bare = dataclasses.replace(p.physics, pitch_assist=0.0)
    assert simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=bare, record_dt=None).t_sim < 2.0


def test_hop_bkw_hops_backwards_at_three_steps_with_its_limits_solved_with_the_contact():
    """hop_bkw (README, 'Gait presets'): the fine-step hop searched again at 1 ms on the paper's whole physics with the
    joint limits solved with the contact (Physics.limits = 'implicit'), then climbed for survival. It hops backwards
    30 s in the hop class at 1, 0.5 and 0.25 ms at the row's speed (<= -1.0 m/s; measured -1.351, -1.353, -1.347),
    the three within 0.05 m/s of each other; its twins along three probes hop 30 s and grow slower per hop than the
    30 s bound (measured 0.26, 0.27, 0.18 against 0.77); at least 6 of the gait test's 8 nudges hop on (measured 7);
    and the same parameters with the explicit limits fall within 10 s at 1 ms (measured 8.1 s)."""
    import dataclasses
    from reflexcore import stability
    from reflexcore.physics import PAPER
    p = load_preset("hop_bkw")
    assert p.physics == dataclasses.replace(PAPER, limits="implicit") and p.objective == TABLE3["hop_bkw"]
    runs = {dt: summarize(simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=p.physics, timestep=dt),
                          p.objective) for dt in (0.001, 0.0005, 0.00025)}
    for s in runs.values():
        assert not s["fell"] and s["gait"] == "hop" and s["velocity"] <= -1.0, s
    v = [s["velocity"] for s in runs.values()]
    assert max(v) - min(v) < 0.05, v
    tw = stability.preset_twins(p, 30.0, probes=3)
    assert np.all(tw.growth < stability.growth_bound(30.0, abs(runs[0.001]["stride_duration"]))), tw.growth
    assert np.all(tw.survival >= 30.0 - 1e-6), tw.survival
    assert _nudged_survivors("hop_bkw")["hop_bkw"] >= 6
    r = simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=PAPER)
    assert r.fell and r.t_sim < 10.0, r.t_sim
