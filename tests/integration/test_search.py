"""reflexcore.search: the staged search's scores (speed-shaped, robust, stability-shaped), its stage
criterion, the plan's validation, and the staging end to end on short stages."""
from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from reflexcore import evaluate, pathway, search, stability
from reflexcore.preset import load_preset, objective_for
from reflexcore.search import SearchPlan
from reflexcore.simulator import BatchSimulator

ROOT = Path(__file__).resolve().parents[2]
QUIET = lambda message: None  # noqa: E731 - the search's progress lines are not under test


@pytest.fixture(scope="module")
def walk():
    return load_preset("initial_mean")


@pytest.fixture(scope="module")
def hop():
    return load_preset("hop_fwd_mujoco")


def test_stability_score_counts_the_time_after_a_fall_as_unstable(hop):
    """search.stability_shaped: a candidate that falls at once (the initial mean, 0.8 s) ranks below
    the hopper that survives the whole t_max, and the survivor's extra term is exactly weight x growth."""
    short = dataclasses.replace(hop, objective=objective_for(hop, 4.0))
    P = np.stack([hop.params, load_preset("initial_mean").params])
    ev = evaluate.evaluate_batch(P, short, nthread=1)
    assert ev.t_sim[0] == pytest.approx(4.0) and ev.t_sim[1] < 1.0
    zero = lambda P, ev: np.zeros(len(P))
    s = search.stability_shaped(short, zero, 10.0, nthread=1)(P, ev)
    tw = stability.twin_growth(BatchSimulator(4, nthread=1), P, hop.qpos_si(), hop.qvel_si(), 4.0,
                               seed=stability.probe_seeds(P))
    assert tw.survival[0] == pytest.approx(4.0) and tw.survival[1] < 1.0
    assert s[0] == pytest.approx(10.0 * np.clip(tw.growth[0], -1, stability.NO_ESTIMATE))
    assert s[0] < s[1]
    # over a 12 s horizon the hopper's twins fall (at ~4 s, README), and the lost time counts as unstable
    t12 = stability.twin_growth(BatchSimulator(2, nthread=1), P[:1], hop.qpos_si(), hop.qvel_si(), 12.0,
                                seed=stability.probe_seeds(P[:1]))
    assert t12.survival[0] < 12.0
    s12 = search.stability_shaped(short, zero, 10.0, nthread=1, horizon=12.0, periodicity_weight=5.0)(P[:1], ev)
    alive = t12.survival[0] / 12.0
    assert s12[0] == pytest.approx(10.0 * (alive * np.clip(t12.growth[0], -1, 3) + (1 - alive) * stability.NO_ESTIMATE)
                                   + 5.0 * (alive * min(t12.residual[0], 1.0) + (1 - alive) * stability.NO_RESIDUAL))
    assert s12[0] > s[0]


def test_several_probes_score_the_worst_direction(hop):
    """stability_shaped(probes=2): the growth term is the larger of the two directions' growths (seeds
    probe_seeds and probe_seeds + 1), so one direction that misses the dominant multiplier cannot hide it."""
    short = dataclasses.replace(hop, objective=objective_for(hop, 3.0))
    P = hop.params[None]
    ev = evaluate.evaluate_batch(P, short, nthread=1)
    zero = lambda P, ev: np.zeros(len(P))
    k = stability.probe_seeds(P)
    g = [stability.twin_growth(BatchSimulator(2, nthread=1), P, hop.qpos_si(), hop.qvel_si(), 3.0, seed=k + j).growth[0]
         for j in (0, 1)]
    assert g[0] != g[1]
    s2 = search.stability_shaped(short, zero, 10.0, nthread=1, probes=2)(P, ev)
    assert s2[0] == pytest.approx(10.0 * np.clip(max(g), -1, stability.NO_ESTIMATE))


@pytest.mark.parametrize("plan, says", [
    (dict(stability_weight=-1.0), "stability_weight = -1.0 must be >= 0"),
    (dict(periodicity_weight=5.0), "need stability_weight > 0"),
    (dict(stability_probes=3), "need stability_weight > 0"),
    (dict(stability_weight=1.0, stability_probes=0), "stability_probes = 0 must be >= 1"),
    (dict(robust_state_noise=0.1), "robust_state_noise needs robust_variants > 0"),
    (dict(robust_per_candidate=True), "robust_per_candidate needs robust_variants > 0"),
    (dict(robust_variants=2, robust_noise=-0.1), "robust_noise = -0.1 must be >= 0"),
    (dict(knee_weight=3.0), "knee_weight needs knee_limit"),
    (dict(scuff_weight=-2.0), "scuff_weight = -2.0 must be >= 0"),
    (dict(knee_limit=90.0), "knee_limit = 90.0 out of range [-120, 60] deg"),
    (dict(knee_limit=5.0, knee_weight=-1.0), "knee_weight = -1.0 must be >= 0"),
    (dict(timestep=0.02), "timestep = 0.02 out of range [1e-05, 0.01] s"),
    (dict(winter_weight=-5.0), "winter_weight = -5.0 must be >= 0"),
    (dict(winter_weight=1.0, winter_curve="elbow"), "winter_curve = 'elbow' not one of hip, knee, ankle, grf"),
    (dict(winter_min=1.5, stride_criterion=True), "winter_min = 1.5 out of range [-1, 1]"),
    (dict(winter_min=0.9), "winter_min needs stride_criterion"),
    (dict(winter_curve="hip"), "winter_curve needs winter_weight > 0 or winter_min"),
    (dict(speed_weight=float("nan")), "speed_weight = nan out of range [0, 10000]"),
    (dict(winter_weight=float("inf")), "winter_weight = inf must be a finite number"),
    (dict(stride_weight=5.0), "stride_weight and stride_target go together"),
    (dict(stride_target=0.7), "stride_weight and stride_target go together"),
    (dict(stride_weight=5.0, stride_target=0.0), "stride_target = 0.0 out of range (0, 5]"),
    (dict(stride_weight=-1.0, stride_target=0.7), "stride_weight = -1.0 out of range [0, 10000]"),
    (dict(stride_max=0.9), "stride_max needs stride_criterion"),
    (dict(stride_max=float("nan"), stride_criterion=True), "stride_max = nan out of range (0, 5]"),
    (dict(knee_limit=5.0, knee_weight=float("inf")), "knee_weight = inf must be a finite number"),
    (dict(class_weight=10.0), "class_weight and class_criterion need class_target"),
    (dict(class_target="walk"), "class_target needs class_weight > 0 or class_criterion"),
    (dict(class_target="trot", class_weight=1.0), "class_target = 'trot' not one of walk, hop, run"),
    (dict(class_target="walk", class_criterion=True), "class_criterion needs stride_criterion"),
    (dict(class_target="walk", class_weight=-1.0), "class_weight = -1.0 out of range [0, 10000]"),
    (dict(fine_survival_only=True), "fine_survival_only needs both_steps"),
    (dict(sigma=float("nan")), "sigma = nan out of range (0, 2]"),
    (dict(restart_sigma=0.0), "restart_sigma = 0.0 out of range (0, 2]"),
    (dict(hours=0.0), "hours = 0.0 out of range (0, 10000]"),
    (dict(popsize=1), "popsize = 1 out of range [2, 100000]"),
    (dict(stages=[5.0, float("nan")]), "must be one or more t_max in (0, 600] s"),
])
def test_plan_rejects_options_it_would_ignore(plan, says):
    """A negative weight or noise, a number that is not finite or out of its range, or an option whose
    companion is off, is refused naming the field, not run as a silently unshaped (or crashing) search."""
    with pytest.raises(ValueError, match=re.escape(says)):
        SearchPlan(**plan).validate(load_preset("hop_fwd_mujoco"))


@pytest.mark.parametrize("plan, says", [
    (dict(stages=[10.0, 30.0], late_speed=8.5, early_v_tgt=3.0), "late_speed = 8.5 must be in (0, 8) s"),
    (dict(stages=[30.0], late_speed=10.0), "late_speed needs target-speed stages: run's"),
])
def test_plan_refuses_a_late_speed_it_could_not_use(plan, says):
    """late_speed must leave more than 2 s of the shortest stage to measure, and needs target-speed
    stages (a speed objective such as the run's ranks by d / t_max unless early_v_tgt is given)."""
    with pytest.raises(ValueError, match=re.escape(says)):
        SearchPlan(**plan).validate(load_preset("run"))


@pytest.mark.parametrize("args, says", [
    (["--robust-state-noise", "0.1"], "--robust-state-noise needs --robust-variants > 0"),
    (["--timestep", "0"], "--timestep = 0.0 out of range [1e-05, 0.01] s"),
    (["--winter-min", "0.9"], "--winter-min needs --stride-criterion"),
    (["--fine-survival-only"], "--fine-survival-only needs --both-steps"),
    (["--stability-weight", "inf"], "--stability-weight = inf must be a finite number"),
    (["--speed-fraction", "nan"], "--speed-fraction = nan out of range [0, 100]"),
    (["--stride-weight", "4"], "--stride-weight and --stride-target go together"),
])
def test_command_line_names_the_options(args, says, tmp_path):
    """tools/staged_search.py turns a plan's field names into its options in a one-line usage error, exit 2,
    and writes nothing."""
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "staged_search.py"), "hop_fwd_mujoco", str(tmp_path / "out.toml"),
                        *args], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not any(tmp_path.iterdir())


def test_the_tool_says_when_a_search_leaves_the_presets_physics(tmp_path):
    """A new staged search runs on the paper's physics; from hop_bkw (found with implicit limits) it says so on
    stderr with the option that keeps them, and with that option it says nothing and the result keeps them."""
    tool = [sys.executable, str(ROOT / "tools" / "staged_search.py"), "hop_bkw"]
    tiny = ["--stages", "0.2", "--popsize", "4", "--workers", "1", "--sigma", "0.001", "--stage-generations", "1",
            "--keep-at-limit", "--final-generations", "1", "--speed-fraction", "0.01"]
    r = subprocess.run([*tool, str(tmp_path / "a.toml"), *tiny, "--workdir", str(tmp_path / "a")],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    note = [line for line in r.stderr.splitlines() if line.startswith("note: the search runs on")]
    assert len(note) == 1 and "limits explicit (the preset's: implicit)" in note[0]
    assert note[0].endswith("give --limits implicit to search on the preset's")
    assert load_preset(tmp_path / "a.toml").physics.limits == "explicit"
    r = subprocess.run([*tool, str(tmp_path / "b.toml"), *tiny, "--workdir", str(tmp_path / "b"), "--limits", "implicit"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0 and "note: the search runs on" not in r.stderr
    assert load_preset(tmp_path / "b.toml").physics == load_preset("hop_bkw").physics


def test_finer_step_scores_the_worse_of_the_two_step_sizes(walk):
    """search.finer_step: the score is the elementwise max of the base score of a run at the search's
    step (the ev it is given) and of a run at half that step, each simulated here on its own."""
    short = dataclasses.replace(walk, objective=objective_for(walk, 1.5))
    base = lambda P, ev: -np.asarray(ev.t_sim, float)  # lower is better: the shorter life is the worse
    rng = np.random.default_rng(5)
    P = pathway.clip_vector(walk.params + 0.02 * rng.standard_normal((4, 71)))
    coarse = evaluate.evaluate_batch(P, short, nthread=1, timestep=0.002)
    fine = evaluate.evaluate_batch(P, short, nthread=1, timestep=0.001)
    assert np.any(coarse.t_sim != fine.t_sim)  # the step matters
    got = search.finer_step(short, base, 0.002, nthread=1)(P, coarse)
    np.testing.assert_array_equal(got, -np.minimum(coarse.t_sim, fine.t_sim))


def test_finer_step_survival_only_lets_the_half_step_count_only_where_it_falls(walk):
    """search.finer_step(survival_only=True): a candidate whose half-step run lives through t_max scores
    its own step's run alone; one whose half-step run falls scores the worse of the two, as without it.
    Both kinds occur among these draws, and the survivors' two runs score differently."""
    short = dataclasses.replace(walk, objective=objective_for(walk, 0.83))  # it falls at 0.81-0.85 s
    base = lambda P, ev: -np.asarray(ev.distance, float)  # differs between the steps for a survivor too
    rng = np.random.default_rng(11)
    P = pathway.clip_vector(walk.params + 0.03 * rng.standard_normal((8, 71)))
    coarse = evaluate.evaluate_batch(P, short, nthread=1, timestep=0.002)
    fine = evaluate.evaluate_batch(P, short, nthread=1, timestep=0.001)
    lived = fine.t_sim >= 0.83 - 1e-6
    assert lived.any() and not lived.all(), fine.t_sim
    assert np.any(coarse.distance[lived] != fine.distance[lived])
    got = search.finer_step(short, base, 0.002, nthread=1, survival_only=True)(P, coarse)
    want = np.where(lived, -coarse.distance, np.maximum(-coarse.distance, -fine.distance))
    np.testing.assert_array_equal(got, want)
    assert np.any(got != search.finer_step(short, base, 0.002, nthread=1)(P, coarse))


def test_the_criterion_at_both_steps_fails_where_one_step_falls(hop):
    """good_enough_at(search_steps(dt, True)): with t_max between hop_fwd_mujoco's fall times at 1 and 0.5 ms
    (6.2 and 2.8 s), one step passes and the other does not, so the criterion fails and reports
    the failing run."""
    falls = {dt: float(evaluate.evaluate_batch(hop.params[None], dataclasses.replace(
        hop, objective=objective_for(hop, 12.0)), nthread=1, timestep=dt).t_sim[0]) for dt in (0.001, 0.0005)}
    assert abs(falls[0.001] - falls[0.0005]) > 0.5, falls
    t_max = 0.5 * (falls[0.001] + falls[0.0005])
    stage = dataclasses.replace(hop, objective=objective_for(hop, t_max))
    longer = max(falls, key=falls.get)
    assert search.good_enough(stage, hop.params, t_max, 0.0, timestep=longer)[0]
    ok, t_sim, _, _ = search.good_enough_at(search.search_steps(0.001, True), stage, hop.params, t_max, 0.0)
    assert not ok and t_sim == pytest.approx(min(falls.values()), abs=1e-9)
    assert search.search_steps(0.001, False) == (0.001,)


def test_speed_shaped_score_prefers_survival_at_speed(walk):
    """With K = 4 a walker at 1.2 m/s that falls at a quarter of t_max beats a 0.36 m/s survivor, which the
    paper's J (K = 1) ranks first; K = 1 and the speed objectives give no shaping."""
    from reflexcore.objective import cost_terms
    obj = walk.objective.__class__(w_vel=100, v_tgt=1.2, sv=0, w_act=0, t_max=10)
    d, t = np.array([0.36 * 10, 1.2 * 2.5]), np.array([10.0, 2.5])
    j, jv, ja = cost_terms(d, t, np.zeros(2), obj)
    ev = evaluate.Evaluation(j, jv, ja, d, t, np.zeros(2), np.zeros(2, int))
    assert j[0] < j[1]  # the paper's J: the slow survivor wins
    shaped = search.speed_shaped(obj, 4.0)(None, ev)
    assert shaped[1] < shaped[0]
    np.testing.assert_allclose(shaped, 100 * (4 * np.abs(1 - d / np.maximum(t, 2) / 1.2) + 1 - t / 10))
    assert search.speed_shaped(obj, 1.0) is None


def test_speed_shaped_late_speed_ranks_by_the_limit_cycle_speed(walk):
    """speed_shaped(late_from=T0): a candidate lasting > T0 + 2 s is ranked by its COM speed over [T0, end]
    (ev.late_distance / (t_sim - T0)), not by d / t_max with its start-up transient; one that falls
    sooner keeps the objective's v_mean. A slow start with a faster cycle then wins."""
    from reflexcore.objective import cost_terms
    obj = walk.objective.__class__(w_vel=100, v_tgt=3.0, sv=0, w_act=0, t_max=30)
    d, t = np.array([2.95 * 30, 2.90 * 30, 3.0 * 11]), np.array([30.0, 30.0, 11.0])
    late = np.array([2.95 * 20, 2.99 * 20, 3.0 * 1])  # candidate 1: slower start, faster cycle
    j, jv, ja = cost_terms(d, t, np.zeros(3), obj)
    ev = evaluate.Evaluation(j, jv, ja, d, t, np.zeros(3), np.zeros(3, int), late)
    plain = search.speed_shaped(obj, 6.0)(None, ev)
    shaped = search.speed_shaped(obj, 6.0, late_from=10.0)(None, ev)
    assert plain[0] < plain[1] and shaped[1] < shaped[0]
    np.testing.assert_allclose(shaped[:2], 100 * 6 * np.abs(1 - late[:2] / 20 / 3.0))
    np.testing.assert_allclose(shaped[2], plain[2])  # fell within T0 + 2 s: v_mean as before
    assert search.speed_shaped(obj, 1.0, late_from=10.0) is not None


def test_robust_variants_measure_the_late_speed_too(walk):
    """robust(late_from=T0) hands every perturbed variant's late COM travel to a late-speed score: the
    mean equals the score of each variant evaluated on its own with late_from."""
    w = load_preset("walk_fwd_mujoco")  # walks the 3 s, so its late speed counts (t_sim > late_from + 2 s)
    short = dataclasses.replace(w, objective=dataclasses.replace(w.objective, t_max=3.0, w_act=0.0))
    base = search.speed_shaped(short.objective, 4.0, late_from=0.5)
    P = w.params[None]
    ev = evaluate.evaluate_batch(P, short, nthread=1, late_from=0.5)
    assert ev.t_sim[0] == 3.0 and base(P, ev)[0] != search.speed_shaped(short.objective, 4.0)(P, ev)[0]
    got = search.robust(short, base, 2, 0.01, seed=4, nthread=1, late_from=0.5)(P, ev)
    E = np.random.RandomState(4).randn(2, 71)
    each = [base(Pj, evaluate.evaluate_batch(Pj, short, nthread=1, late_from=0.5))
            for Pj in (pathway.clip_vector(P + 0.01 * e) for e in E)]
    np.testing.assert_allclose(got, (base(P, ev) + sum(each)) / 3)


@pytest.mark.parametrize("plan, says", [
    (dict(stages=[6.0, 12.0], steady_speed=5.5), "steady_speed = 5.5 must be in [0, 5] s"),
    (dict(stages=[6.0], steady_speed=1.0, late_speed=2.0, early_v_tgt=3.0), "steady_speed and late_speed are two measures"),
    (dict(stages=[30.0], steady_speed=1.0), "steady_speed needs target-speed stages: run's"),
])
def test_plan_refuses_a_steady_speed_it_could_not_use(plan, says):
    """steady_speed needs one whole window before the shortest stage ends, excludes late_speed, and
    needs target-speed stages."""
    with pytest.raises(ValueError, match=re.escape(says)):
        SearchPlan(**plan).validate(load_preset("run"))


def test_steady_speed_error_is_the_mean_window_error():
    """steady_speed_error against its formula on a hand-made track: 1 s windows from t0, only windows a
    simulation lived through; an accelerating walker whose average is on target scores worse than a
    steady one, and one with no whole window gets NaN (the score then keeps the objective's term)."""
    t = np.arange(0, 8.01, evaluate.TRACK_DT)
    steady = 1.2 * t
    speeding = np.cumsum(np.r_[0, np.linspace(0.9, 1.5, t.size - 1)]) * evaluate.TRACK_DT  # 0.9 -> 1.5 m/s
    early_fall = np.where(t <= 1.5, 1.2 * t, np.nan)
    err = search.steady_speed_error(np.stack([steady, speeding, early_fall]), 1.2, t0=2.0)
    assert err[0] == pytest.approx(0.0, abs=1e-12)
    v = (speeding[6::2] - speeding[4:-2:2]) / 1.0  # windows [2, 3], [3, 4], ..., [7, 8]
    assert err[1] == pytest.approx(np.mean(np.abs(1 - v / 1.2)))
    assert abs(speeding[-1] / 8.0 - 1.2) < 0.02 and err[1] > 0.1  # on target on average, not per window
    assert np.isnan(err[2])


def test_steady_speed_ranks_a_speeding_walker_below_its_average(speeding_walker):
    """speed_shaped(steady_from=T0) on evaluated runs: a walker that speeds up from 1.0 to 1.7 m/s and
    falls at 6.3 s (tests/data); its windows' error (about 0.19) replaces the near-zero error of its average speed,
    and the score is K x that plus the survival term."""
    w = speeding_walker
    stage = dataclasses.replace(w, objective=dataclasses.replace(w.objective, t_max=8.0, w_act=0.0))
    ev = evaluate.evaluate_batch(w.params[None], stage, nthread=1)
    assert ev.com_track.shape == (1, 17) and 6.0 < ev.t_sim[0] < 6.5
    average = search.speed_shaped(stage.objective, 4.0)(None, ev)[0]
    shaped = search.speed_shaped(stage.objective, 4.0, steady_from=1.0)(None, ev)[0]
    err = search.steady_speed_error(ev.com_track, 1.2, 1.0)[0]
    assert 0.15 < err < 0.25
    assert shaped == pytest.approx(100 * (4 * err + 1 - ev.t_sim[0] / 8.0))
    assert shaped > average + 40


def test_knee_excess_is_the_mean_window_excess_over_the_limit():
    """knee_excess against its formula on a hand-made knee track (rad per 0.5 s window): windows from
    t0 on only, hyperextension past the limit counted in degrees, windows after a fall ignored, 0 for
    a run that ended before t0."""
    deg = np.radians
    track = np.array([[deg(-20), deg(30), deg(10), deg(2), deg(-3), deg(12), deg(8)],
                      [deg(-20), deg(30), deg(40), np.nan, np.nan, np.nan, np.nan],
                      [deg(-20), deg(30), np.nan, np.nan, np.nan, np.nan, np.nan]])
    ex = search.knee_excess(track, 5.0, t0=1.0)  # windows (1, 1.5], (1.5, 2], ...: columns 3-6
    assert ex[0] == pytest.approx((0 + 0 + 7 + 3) / 4)
    assert ex[1] == 0.0 and ex[2] == 0.0  # no window lived through after t0
    assert search.knee_excess(track, 5.0, t0=0.0)[1] == pytest.approx((25 + 35) / 2)


def test_knee_shaping_and_criterion_see_walk_fwds_hyperextended_stance():
    """walk_fwd_mujoco bends its knees backwards to about +30 deg in stance: the knee-shaped score adds the
    weight x its excess over a 5 deg limit (over 20 deg on average), and the stage criterion with that
    limit fails it on both measures (recorded run and evaluation), while a 40 deg limit passes it."""
    w = load_preset("walk_fwd_mujoco")
    stage = dataclasses.replace(w, objective=dataclasses.replace(w.objective, t_max=4.0, w_act=0.0))
    ev = evaluate.evaluate_batch(w.params[None], stage, nthread=1)
    ex = search.knee_excess(ev.knee_track, 5.0)[0]
    assert 20.0 < ex < 30.0
    plain = search.speed_shaped(stage.objective, 4.0)(None, ev)[0]
    assert search.knee_shaped(search.speed_shaped(stage.objective, 4.0), 2.0, 5.0)(None, ev)[0] == pytest.approx(plain + 2 * ex)
    for stride in (False, True):
        assert search.good_enough(stage, w.params, 4.0, 0.5, stride)[0]
        assert not search.good_enough(stage, w.params, 4.0, 0.5, stride, knee_limit=5.0)[0]
        assert search.good_enough(stage, w.params, 4.0, 0.5, stride, knee_limit=40.0)[0]


def test_the_winter_term_and_criterion_use_the_recorded_runs_r(walk):
    """winter_shaped adds W x (1 - R), R of each candidate's GRF against Winter's from a run simulated here on
    its own (summarize), 1 x W for a candidate without a whole cycle (the initial mean falls at 0.8 s); the
    criterion with winter_min just under walk_fwd_robust's R passes it, just over fails it, and without
    the recorded run it is refused."""
    from reflexcore.simulator import simulate
    from reflexcore.summary import summarize
    w = load_preset("walk_fwd_robust")
    stage = dataclasses.replace(w, objective=dataclasses.replace(w.objective, t_max=4.0, w_act=0.0))
    P = np.stack([w.params, walk.params])
    ev = evaluate.evaluate_batch(P, stage, nthread=1)
    zero = lambda P, ev: np.zeros(len(P))  # noqa: E731
    got = search.winter_shaped(stage, zero, 50.0, "grf", nthread=1)(P, ev)
    R = summarize(simulate(w.params, w.qpos_si(), w.qvel_si(), 4.0, physics=w.physics), stage.objective)["R_grf"]
    assert 0.5 < R < 1.0
    assert got[0] == pytest.approx(50.0 * (1.0 - R), abs=1e-9) and got[1] == pytest.approx(50.0)
    R2 = summarize(simulate(w.params, w.qpos_si(), w.qvel_si(), 4.0, physics=w.physics, timestep=0.0005),
                   stage.objective)["R_grf"]
    both = search.winter_shaped(stage, zero, 50.0, "grf", nthread=1, steps=(0.001, 0.0005))(P, ev)
    assert R2 != R and both[0] == pytest.approx(50.0 * (1.0 - min(R, R2)), abs=1e-9)  # the worse step's R
    assert search.good_enough(stage, w.params, 4.0, 0.5, True, winter=("grf", R - 0.01))[0]
    assert not search.good_enough(stage, w.params, 4.0, 0.5, True, winter=("grf", R + 0.01))[0]
    with pytest.raises(ValueError, match="stride=True"):
        search.good_enough(stage, w.params, 4.0, 0.5, False, winter=("grf", 0.5))
    plan = SearchPlan(stages=[4.0], winter_weight=50.0, stride_criterion=True, winter_min=0.9).validate(w)
    assert plan.winter() == ("grf", 0.9)
    assert search.stage_score(stage, plan, 0)(P, ev) == pytest.approx(np.asarray(ev.cost) + got)  # J + the term


def test_the_stride_term_and_criterion_use_the_recorded_runs_stride_duration(walk):
    """stride_shaped adds W x min(|T - T*| / T*, 1), T the mean stride duration of a run simulated here on its own
    (gait.analyze), W for a candidate without a whole stride (the initial mean falls at 0.8 s), with two steps the
    larger of the two runs' errors; the criterion
    with stride_max just over T passes, just under fails, and without the recorded run it is refused."""
    from reflexcore import gait
    from reflexcore.simulator import simulate
    w = load_preset("walk_fwd_robust")
    stage = dataclasses.replace(w, objective=dataclasses.replace(w.objective, t_max=4.0, w_act=0.0))
    P = np.stack([w.params, walk.params])
    ev = evaluate.evaluate_batch(P, stage, nthread=1)
    zero = lambda P, ev: np.zeros(len(P))  # noqa: E731
    r = simulate(w.params, w.qpos_si(), w.qvel_si(), 4.0, physics=w.physics)
    T = gait.analyze(r.time, r.coords, r.grf, r.com, r.body_weight, r.fell).stride_duration
    assert 0.8 < T < 1.4
    for target in (0.69, T + 0.2, 3 * T):  # below, above, and capped at 1
        got = search.stride_shaped(stage, zero, 20.0, target, nthread=1)(P, ev)
        assert got[0] == pytest.approx(20.0 * min(abs(T - target) / target, 1.0), abs=1e-9)
        assert got[1] == pytest.approx(20.0)
    r2 = simulate(w.params, w.qpos_si(), w.qvel_si(), 4.0, physics=w.physics, timestep=0.0005)
    T2 = gait.analyze(r2.time, r2.coords, r2.grf, r2.com, r2.body_weight, r2.fell).stride_duration
    assert T2 != T  # the two steps' trajectories differ: the term takes the worse of them
    got = search.stride_shaped(stage, zero, 20.0, 0.69, nthread=1, steps=(0.001, 0.0005))(P, ev)
    assert got[0] == pytest.approx(20.0 * min(max(abs(T - 0.69), abs(T2 - 0.69)) / 0.69, 1.0), abs=1e-9)
    assert search.good_enough(stage, w.params, 4.0, 0.5, True, stride_max=T + 0.01)[0]
    assert not search.good_enough(stage, w.params, 4.0, 0.5, True, stride_max=T - 0.01)[0]
    with pytest.raises(ValueError, match="stride=True"):
        search.good_enough(stage, w.params, 4.0, 0.5, False, stride_max=1.0)
    plan = SearchPlan(stages=[4.0], stride_weight=20.0, stride_target=0.69, stride_criterion=True,
                      stride_max=0.9).validate(w)
    want = np.asarray(ev.cost) + search.stride_shaped(stage, zero, 20.0, 0.69, nthread=1)(P, ev)
    assert search.stage_score(stage, plan, 0)(P, ev) == pytest.approx(want)  # J + the term
    both = SearchPlan(stages=[4.0], stride_weight=20.0, stride_target=0.69, winter_weight=50.0).validate(w)
    want += search.winter_shaped(stage, zero, 50.0, "grf", nthread=1)(P, ev)  # one recorded run serves both terms
    assert search.stage_score(stage, both, 0)(P, ev) == pytest.approx(want)


def test_scuff_shaping_adds_the_weight_times_the_scuffs_per_second():
    """scuff_shaped: the base score plus W x scuffs / (t_sim - 1 s); walk_fwd_paper scuffs about twice a
    stride, so its 6 s score rises by W x more than one per second, and a stage score built from the
    plan applies it."""
    w = load_preset("walk_fwd_paper")
    stage = dataclasses.replace(w, objective=dataclasses.replace(w.objective, t_max=6.0, w_act=0.0))
    ev = evaluate.evaluate_batch(w.params[None], stage, nthread=1)
    rate = search.scuff_rate(ev)[0]
    assert rate == ev.scuffs[0] / (ev.t_sim[0] - 1.0) and 1.0 < rate < 3.0
    plain = search.speed_shaped(stage.objective, 4.0)(None, ev)[0]
    plan = SearchPlan(speed_weight=4.0, scuff_weight=10.0)
    assert search.stage_score(stage, plan, 0)(w.params[None], ev)[0] == pytest.approx(plain + 10.0 * rate)


def test_stride_criterion_tests_the_velocity_that_simulate_reports():
    """good_enough(stride=True) passes on gait.analyze's velocity over whole strides (the gait rows'),
    not on d / t_max: the shipped run's 30 s d / t_max is below its stride velocity."""
    shipped = load_preset("run")
    run = dataclasses.replace(shipped, objective=dataclasses.replace(shipped.objective, sv=0, v_tgt=3.0))
    ok_d, t_d, v_d, _ = search.good_enough(run, run.params, 30.0, 0.99)
    ok_s, t_s, v_s, _ = search.good_enough(run, run.params, 30.0, 0.99, stride=True)
    assert t_d == t_s == 30.0 and v_d < 0.99 * 3.0 <= v_s and not ok_d and ok_s
    from reflexcore.simulator import simulate
    from reflexcore import gait
    r = simulate(run.params, run.qpos_si(), run.qvel_si(), 30.0, physics=run.physics)
    assert v_s == gait.analyze(r.time, r.coords, r.grf, r.com, r.body_weight, r.fell).mean_velocity


def test_robust_score_is_the_mean_over_fixed_perturbations(walk):
    """search.robust: the candidate's score averaged with n perturbed copies (same noise every call)."""
    short = dataclasses.replace(walk, objective=objective_for(walk, 0.6))
    base = lambda P, ev: np.asarray(ev.distance, float)
    score = search.robust(short, base, 2, 0.05, seed=7, nthread=1)
    P = walk.params[None]
    ev = evaluate.evaluate_batch(P, short, nthread=1)
    E = np.random.RandomState(7).randn(2, 71)
    variants = [evaluate.evaluate_batch(pathway.clip_vector(P + 0.05 * e), short, nthread=1).distance for e in E]
    assert all(abs(v[0] - ev.distance[0]) > 1e-3 for v in variants)  # the perturbations matter
    got = score(P, ev)
    np.testing.assert_allclose(got, (ev.distance + sum(variants)) / 3)
    np.testing.assert_array_equal(score(P, ev), got)


def test_robust_per_candidate_draws_each_candidates_own_variants(walk):
    """search.robust(per_candidate=True): candidate i's variant j is P_i + noise Z_ij (and start
    velocities + state_noise Z_ij), Z_ij drawn from the candidate's own values, so equal candidates get
    equal scores (in any batch), other candidates other draws, and the score is the mean over them."""
    short = dataclasses.replace(walk, objective=objective_for(walk, 0.6))
    base = lambda P, ev: np.asarray(ev.distance, float)
    rng = np.random.default_rng(2)
    P = pathway.clip_vector(walk.params + 0.01 * rng.standard_normal((2, 71)))
    ev = evaluate.evaluate_batch(P, short, nthread=1)
    score = search.robust(short, base, 2, 0.02, seed=0, nthread=1, state_noise=0.1, per_candidate=True)
    got = score(P, ev)
    want = []
    for i, s in enumerate(stability.probe_seeds(P)):
        d = [ev.distance[i]]
        for j in range(2):
            z = np.random.RandomState((int(s) + 7919 * (j + 1)) % 2**32).randn(71 + 9)
            Pj = pathway.clip_vector(P[i] + 0.02 * z[:71])
            d.append(evaluate.evaluate_batch(Pj[None], short, nthread=1,
                                             velocities=short.qvel_si() + 0.1 * z[71:]).distance[0])
        assert len(set(d)) == 3  # the draws matter
        want.append(np.mean(d))
    np.testing.assert_allclose(got, want)
    alone = score(P[1:], evaluate.evaluate_batch(P[1:], short, nthread=1))
    assert alone[0] == got[1]  # the draws follow the candidate, not its place in the batch


def test_robust_state_noise_starts_each_variant_from_perturbed_velocities(walk):
    """search.robust(state_noise=S): variant j runs the same parameters from the initial velocities
    + S D_j (m/s, rad/s), D_j drawn once after the parameter noise, and the score is their mean."""
    from reflexcore.stability import perturbed_start  # its unit conversion: tests/test_stability.py
    short = dataclasses.replace(walk, objective=objective_for(walk, 0.6))
    base = lambda P, ev: np.asarray(ev.distance, float)
    P = walk.params[None]
    ev = evaluate.evaluate_batch(P, short, nthread=1)
    rng = np.random.RandomState(3)
    rng.randn(2, 71)
    D = rng.randn(2, 9) * 0.2
    dist = [evaluate.evaluate_batch(P, perturbed_start(short, d), nthread=1).distance for d in D]
    assert all(abs(x[0] - ev.distance[0]) > 1e-3 for x in dist)  # the start matters
    got = search.robust(short, base, 2, 0.0, seed=3, nthread=1, state_noise=0.2)(P, ev)
    np.testing.assert_allclose(got, (ev.distance + sum(dist)) / 3)


def test_staged_search_passes_a_stage_at_its_first_new_best_and_records_its_speed_weight(tmp_path):
    """End to end on hop_fwd_mujoco: its lengthening stage (--early-v-tgt, so sv = 0) is passed by generation 1's
    best (the criterion is tested on every new best, not every 5th generation), its record says the
    speed weight it used (2, not 1), and the written preset keeps the paper's Hop Fwd objective, names
    the MuJoCo build and keeps hop_fwd_mujoco's own search as search_1."""
    import json
    out = tmp_path / "hop.toml"
    plan = SearchPlan(stages=[0.4], popsize=4, workers=1, sigma=0.001, early_v_tgt=1.2, speed_weight=2.0,
                      speed_fraction=0.1, final_generations=1, hours=0.1)
    rc = search.run_search(load_preset("hop_fwd_mujoco"), out, plan, work=tmp_path / "work", log=QUIET)
    assert rc == 0
    lengthen, final = json.loads((tmp_path / "work" / "stages.json").read_text())
    assert (lengthen["stop"], lengthen["generations"], lengthen["speed_weight"]) == ("criterion", 1, 2.0)
    assert lengthen["t_sim"] >= 0.4 - 1e-6 and lengthen["velocity"] >= 0.12
    assert final["effort"] and final["speed_weight"] == 1.0
    shipped = load_preset(out)
    assert shipped.objective == load_preset("hop_fwd_mujoco").objective
    assert [s["stage"] for s in shipped.meta["search"]["stages"]] == [0, 1]
    assert shipped.meta["search"]["mujoco"] == mujoco.__version__  # the build that made the trajectories
    assert shipped.meta["search_1"] == load_preset("hop_fwd_mujoco").meta["search"]  # the start's own search is kept


def test_staged_search_provenance_counts_the_attempts_it_restarted(tmp_path):
    """A stage whose criterion is out of reach restarts until --hours is spent, then the call returns (it
    used to restart forever). The written preset's meta lists every restarted attempt from its checkpoint
    (1 generation each here) and adds them to the totals: provenance does not hide dropped attempts."""
    out = tmp_path / "hop.toml"
    plan = SearchPlan(stages=[0.2], popsize=4, workers=1, sigma=0.001, stage_generations=1, speed_fraction=100.0,
                      hours=0.002)
    rc = search.run_search(load_preset("hop_fwd_mujoco"), out, plan, work=tmp_path / "work", log=QUIET)
    assert rc == 0
    m = load_preset(out).meta["search"]
    (kept,) = m["stages"]
    assert kept["attempt"] >= 1, "the 7 s budget should fit more than one 1-generation attempt"
    assert [(r["stage"], r["attempt"], r["generations"]) for r in m["abandoned"]] == [
        (0, j, 1) for j in range(kept["attempt"])]
    assert m["generations_with_abandoned"] == kept["generations"] + kept["attempt"]
    assert m["wall_s_with_abandoned"] == pytest.approx(m["wall_s"] + sum(r["wall_s"] for r in m["abandoned"]), abs=0.1)


def test_staged_search_at_both_steps_records_them_and_passes_at_each(tmp_path):
    """End to end with both_steps: the written preset records both time steps, and its stage's result
    survives the stage at 1 ms and at 0.5 ms (the criterion was tested at each)."""
    out = tmp_path / "hop.toml"
    plan = SearchPlan(stages=[0.4], popsize=4, workers=1, sigma=0.001, early_v_tgt=1.2, speed_fraction=0.1,
                      final_generations=1, hours=0.1, both_steps=True)
    assert search.run_search(load_preset("hop_fwd_mujoco"), out, plan, work=tmp_path / "work", log=QUIET) == 0
    lengthen, final = json.loads((tmp_path / "work" / "stages.json").read_text())
    assert lengthen["stop"] == "criterion"
    shipped = load_preset(out)
    assert shipped.meta["search"]["timesteps"] == [0.001, 0.0005]
    stage = dataclasses.replace(shipped, objective=dataclasses.replace(shipped.objective, sv=0, v_tgt=1.2, w_act=0.0))
    for dt in (0.001, 0.0005):
        assert search.good_enough(stage, np.asarray(lengthen["params"]), 0.4, 0.1, timestep=dt)[0]


def test_keep_at_limit_ends_a_stage_at_its_generation_limit_instead_of_restarting(tmp_path):
    """--keep-at-limit: a stage whose criterion is out of reach ends after --stage-generations (no restarted
    attempt, stop 'generations') and the search goes on to the final stage, which keeps the effort-free
    best because it also misses the criterion; the written preset carries exactly those two stages."""
    import json
    out = tmp_path / "hop.toml"
    plan = SearchPlan(stages=[0.2], popsize=4, workers=1, sigma=0.001, min_sigma=0.0001, stage_generations=2,
                      speed_fraction=100.0, keep_at_limit=True, final_generations=1, hours=0.1)
    rc = search.run_search(load_preset("hop_fwd_mujoco"), out, plan, work=tmp_path / "work", log=QUIET)
    assert rc == 0
    lengthen, final = json.loads((tmp_path / "work" / "stages.json").read_text())
    assert (lengthen["attempt"], lengthen["stop"], lengthen["generations"]) == (0, "generations", 2)
    assert final["effort"] and final["generations"] == 1
    m = load_preset(out).meta["search"]
    assert m["abandoned"] == [] and m["generations"] == 3
    assert np.allclose(load_preset(out).params, lengthen["params"])


def test_the_class_term_and_criterion_use_the_recorded_runs_phase_flight_and_double_support(walk):
    """class_term adds W x gait.class_error of a run simulated here on its own (gait.analyze's phase, flight
    and double support), 3 W for a candidate without a whole stride (the initial mean falls at 0.8 s); the
    criterion passes a walker asked to walk and fails it asked to run, and without the recorded run it is refused."""
    from reflexcore import gait
    from reflexcore.simulator import simulate
    w = load_preset("walk_fwd_robust")
    stage = dataclasses.replace(w, objective=dataclasses.replace(w.objective, t_max=6.0, w_act=0.0))
    P = np.stack([w.params, walk.params])
    ev = evaluate.evaluate_batch(P, stage, nthread=1)
    r = simulate(w.params, w.qpos_si(), w.qvel_si(), 6.0, physics=w.physics)
    g = gait.analyze(r.time, r.coords, r.grf, r.com, r.body_weight, r.fell)
    assert g.gait_class == "walk" and g.phase != 0.5 and g.double_support > 0
    for target in gait.CLASSES:
        plan = SearchPlan(stages=[6.0], class_weight=10.0, class_target=target).validate(w)
        got = search.stage_score(stage, plan, 0)(P, ev) - np.asarray(ev.cost)  # J + the term
        want = 10.0 * gait.class_error(target, g.phase, g.flight, g.double_support)
        assert got[0] == pytest.approx(want, abs=1e-9)
        assert got[1] == pytest.approx(30.0)
    assert 0 < got[0] < 30.0
    assert search.good_enough(stage, w.params, 6.0, 0.5, True, gait_class="walk")[0]
    assert not search.good_enough(stage, w.params, 6.0, 0.5, True, gait_class="run")[0]
    with pytest.raises(ValueError, match="stride=True"):
        search.good_enough(stage, w.params, 6.0, 0.5, False, gait_class="walk")
    plan = SearchPlan(stages=[6.0], class_weight=1.0, class_target="run", stride_criterion=True,
                      class_criterion=True).validate(w)
    assert plan.gait_class() == "run"
    assert SearchPlan(stages=[6.0], class_weight=1.0, class_target="run").gait_class() is None
