"""Orbital stability of the shipped gaits (reflexcore.stability on real simulations): the hop's measured
instability as a property of its orbit (the same growth for perturbations 100x apart), the walkers'
basins, the neighbourhoods of the parameters."""
import math

import numpy as np
import pytest

from reflexcore import stability
from reflexcore.names import COORDS
from reflexcore.preset import load_preset
from reflexcore.simulator import BatchSimulator


@pytest.fixture(scope="module")
def hop():
    return load_preset("hop_fwd_mujoco")


def test_hop_fwd_mujoco_is_orbitally_unstable_and_its_twins_fall_when_the_growth_says(hop):
    """The shipped hop_fwd_mujoco (it falls at 2.8-4.3 s under 0.001 parameter noise, README) grows a perturbation
    by e^~1 per hop. The estimate is the orbit's, not the probe's: perturbations of 1e-4, 1e-5 and 1e-6
    (two directions each) agree within 0.1. And it predicts the falls: a perturbation 100x smaller
    must grow ln(100) longer, so the twins fall later by ln(100) / (growth / hop period)."""
    sim = BatchSimulator(2, nthread=1)
    tw = {(eps, s): stability.twin_growth(sim, hop.params, hop.qpos_si(), hop.qvel_si(), 8.0, eps=eps, seed=s)
          for eps in (1e-4, 1e-5, 1e-6) for s in (0, 1)}
    g = [float(t.growth[0]) for t in tw.values()]
    assert min(g) > 0.7
    assert max(g) - min(g) < 0.1
    period = hop_period(hop)
    later = np.mean([tw[1e-6, s].survival[0] - tw[1e-4, s].survival[0] for s in (0, 1)])
    predicted = math.log(100) / (np.mean(g) / period)
    assert later == pytest.approx(predicted, rel=0.25)


def hop_period(preset) -> float:
    """Mean hop period (s) of the preset's first 6 s, from the gait analysis's stride duration."""
    from reflexcore.simulator import simulate
    from reflexcore.gait import analyze
    r = simulate(preset.params, preset.qpos_si(), preset.qvel_si(), 6.0)
    return analyze(r.time, r.coords, r.grf, r.com, r.body_weight, r.fell).stride_duration


def test_each_candidate_has_its_own_probe_and_a_per_row_seed_is_its_single_run(hop):
    """probe_seeds: the same for equal rows, different for different rows; twin_growth with per-row seeds
    gives each row what a run with that row's seed alone gives (no cross-talk between rows)."""
    from reflexcore import pathway
    other = pathway.clip_vector(hop.params + 1e-3)
    P = np.stack([hop.params, other, hop.params])
    k = stability.probe_seeds(P)
    assert k[0] == k[2] != k[1]
    both = stability.twin_growth(BatchSimulator(6, nthread=1), P, hop.qpos_si(), hop.qvel_si(), 2.0, seed=k)
    one = stability.twin_growth(BatchSimulator(2, nthread=1), other, hop.qpos_si(), hop.qvel_si(), 2.0, seed=int(k[1]))
    assert both.growth[1] == one.growth[0] and both.survival[1] == one.survival[0]
    assert both.growth[0] == both.growth[2]


def test_perturbed_start_adds_si_velocities_and_start_basin_is_deterministic():
    """perturbed_start adds m/s to pelvis_tx/ty and rad/s (stored as deg/s) to the angles; with zero
    noise start_basin repeats the nominal fall time, and the same seed gives the same starts."""
    hop = load_preset("hop_fwd_mujoco")
    dv = np.linspace(-0.2, 0.2, len(COORDS))
    np.testing.assert_allclose(stability.perturbed_start(hop, dv).qvel_si(), hop.qvel_si() + dv, atol=1e-12)
    nominal = stability.start_basin(hop, hop.params, 0.0, n=2, t_end=3.0)
    assert np.all(nominal == 3.0)
    a = stability.start_basin(hop, hop.params, 0.05, n=3, t_end=3.0, seed=5)
    np.testing.assert_array_equal(a, stability.start_basin(hop, hop.params, 0.05, n=3, t_end=3.0, seed=5))


def test_the_shipped_walker_settles_from_perturbed_starts_and_the_hop_does_not():
    """README: from initial velocities perturbed by 0.01 (m/s, rad/s), walk_fwd_mujoco walks on for 5 s from most
    starts, hop_fwd_mujoco (6.23 s from its exact start) falls from every one within 3.5 s: its survival
    is tied to one trajectory."""
    walk, hop = load_preset("walk_fwd_mujoco"), load_preset("hop_fwd_mujoco")
    w = stability.start_basin(walk, walk.params, 0.01, n=6, t_end=5.0)
    h = stability.start_basin(hop, hop.params, 0.01, n=6, t_end=5.0)
    assert np.sum(w >= 5.0) >= 4, w
    assert np.all(h < 3.5), h


def test_walk_fwd_robust_keeps_walking_from_twin_starts_and_walk_fwd_mujoco_does_not():
    """README: twins 2e-4 rad/s apart along 6 probe directions (seeds 0-5). All of walk_fwd_robust's walk the
    full 30 s; walk_fwd_mujoco's first twin falls before 30 s in most directions (5 of 6 measured, at 6.7-27.5 s),
    so walk_fwd_mujoco's 30 s is a tuned trajectory and walk_fwd_robust the one that settles."""
    out = {}
    for name in ("walk_fwd_robust", "walk_fwd_mujoco"):
        p = load_preset(name)
        P = np.repeat(p.params[None], 6, axis=0)
        out[name] = stability.twin_growth(BatchSimulator(12, nthread=2), P, p.qpos_si(), p.qvel_si(), 30.0,
                                          seed=np.arange(6)).survival
    assert np.all(out["walk_fwd_robust"] >= 30.0 - 1e-6), out
    assert np.sum(out["walk_fwd_mujoco"] < 30.0) >= 4, out


def test_the_backward_walker_settles_from_most_perturbed_starts_and_outlasts_the_early_searches_at_half_the_step():
    """README (walk_bkw_mujoco's provenance): from 8 starts perturbed by 0.01 (m/s, rad/s), walk_bkw_mujoco reaches 10 s
    from most (5 of 8 measured), and at half the time step (0.5 ms) it still walks well past the
    3 s where the earlier searches stalled (measured: falls at 19.1 s). It is still a trajectory of the 1 ms
    step: it falls at every other step from 0.95 to 0.5 ms (docs/results.md, "Time steps")."""
    from reflexcore.evaluate import evaluate_batch
    bkw = load_preset("walk_bkw_mujoco")
    assert np.sum(stability.start_basin(bkw, bkw.params, 0.01, n=8, t_end=10.0) >= 10.0) >= 4
    assert evaluate_batch(bkw.params[None], bkw, timestep=0.0005).t_sim[0] >= 15.0


def test_parameter_neighbourhood_at_zero_sigma_repeats_the_centre_and_is_seeded():
    """sigma 0 gives n copies of the centre's own fall time; the same seed gives the same neighbours."""
    hop = load_preset("hop_bkw_mujoco")
    np.testing.assert_allclose(stability.parameter_neighbourhood(hop, hop.params, 0.0, n=2, t_end=10.0), 8.362,
                               atol=0.01)
    a = stability.parameter_neighbourhood(hop, hop.params, 0.01, n=3, t_end=4.0, seed=7)
    np.testing.assert_array_equal(a, stability.parameter_neighbourhood(hop, hop.params, 0.01, n=3, t_end=4.0, seed=7))
    assert np.all(np.diff(a) >= 0)


def test_the_hops_neighbours_all_fall_early_and_the_runs_do_not():
    """README (hop provenance): 48 neighbours at sigma 0.002 (seed 1). hop_bkw_mujoco's all fall by 5.6 s
    (measured max 5.57 s) although it survives 8.36 s itself: a lucky trajectory, which is why its
    lengthening stages stall. 20 of run_mujoco's 48 run the full 30 s, and 47 outlast hop_bkw_mujoco's longest (median
    17.66 s); both on MuJoCo's contact, where they were found."""
    hop, run = load_preset("hop_bkw_mujoco"), load_preset("run_mujoco")
    h = stability.parameter_neighbourhood(hop, hop.params, 0.002, t_end=10.0, nthread=2)
    r = stability.parameter_neighbourhood(run, run.params, 0.002, t_end=30.0, nthread=2)
    assert h[-1] < 6.5 and np.median(h) < 4.5, h
    assert np.sum(r >= 30.0 - 1e-6) >= 14 and np.sum(r >= h[-1]) >= 36, (r, h)


def test_the_hop_cycles_grow_too_fast_to_last_30_s():
    """README: along 3 probe directions (seeds 0-2) the twins of the hops found on MuJoCo's contact (hop_bkw_mujoco,
    hop_fwd_mujoco) grow by 0.83-1.07 per hop, far above
    the 0.42 per hop (37 e-folds, double precision to order 1, in 88 hops of 0.34 s) that a 30 s hop allows."""
    for name in ("hop_bkw_mujoco", "hop_fwd_mujoco"):
        p = load_preset(name)
        tw = stability.twin_growth(BatchSimulator(6, nthread=2), np.repeat(p.params[None], 3, axis=0), p.qpos_si(),
                                   p.qvel_si(), 10.0, seed=np.arange(3))
        assert np.all(tw.growth > 0.7), (name, tw.growth)
        assert np.all(tw.survival < 6.0), (name, tw.survival)


def test_the_report_tells_a_settled_run_from_an_unstable_hop(tmp_path):
    """`reflexgait report` (its Stability table and report.json, docs/results.md): run_robust's twins all
    last 30 s with every growth below its strides' 30 s bound (0.70), so it settles; hop_fwd_mujoco's growth
    along each probe is above its bound (0.44), its twins fall before the preset itself does (6.23 s),
    and it does not. Its time-step sweep (--step-sweep 3: 1, 0.75, 0.5 ms) repeats each row's own run at 1 ms,
    and hop_fwd_mujoco falls at every step."""
    import json
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "app", "report", "run_robust", "hop_fwd_mujoco", "--out", str(tmp_path),
                        "--step-sweep", "3"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rows = json.loads((tmp_path / "report.json").read_text())
    run, hop = rows["run_robust"], rows["hop_fwd_mujoco"]
    assert run["twins_settle"] and max(run["growth_per_stride"]) < run["growth_bound"], run
    assert min(hop["growth_per_stride"]) > hop["growth_bound"] and max(hop["twins_fall_at"]) < hop["t_sim"], hop
    assert not hop["twins_settle"]
    assert "| run_robust | 30.0, 30.0, 30.0 |" in r.stdout and r.stdout.count("| yes |") == 1, r.stdout
    for row in (run, hop):
        sweep = row["step_sweep"]
        assert [s["timestep"] for s in sweep] == [0.001, 0.00075, 0.0005]
        assert (sweep[0]["t_sim"], sweep[0]["velocity"], sweep[0]["fell"]) == (row["t_sim"], row["velocity"], row["fell"])
    assert all(s["fell"] and s["t_sim"] < 10 for s in hop["step_sweep"]), hop["step_sweep"]
    assert "| hop_fwd_mujoco | 0 of 3 |" in r.stdout and (tmp_path / "step_sweep.png").stat().st_size > 10_000


def test_a_probe_that_leaves_the_linear_regime_at_once_is_measured_again_smaller():
    """preset_twins's ladder on walk_fwd (10 s): along some probes its twins 1e-4 rad/s apart jump past the linear
    regime's cap within three heel strikes (no estimate); preset_twins measures exactly those again at 1e-6, along
    the same direction, and gives what twin_growth gives there, and keeps the 1e-4 result of the others."""
    p = load_preset("walk_fwd")
    P = np.repeat(p.params[None], 3, axis=0)
    seeds = np.arange(3)
    big = stability.twin_growth(BatchSimulator(6, nthread=1, physics=p.physics), P, p.qpos_si(), p.qvel_si(), 10.0,
                                eps=1e-4, seed=seeds)
    small = stability.twin_growth(BatchSimulator(6, nthread=1, physics=p.physics), P, p.qpos_si(), p.qvel_si(), 10.0,
                                  eps=1e-6, seed=seeds)
    tw = stability.preset_twins(p, 10.0, probes=3, nthread=1)
    redo = big.growth >= stability.NO_ESTIMATE
    assert 0 < redo.sum() < 3, big.growth
    assert np.all(small.growth < stability.NO_ESTIMATE), small.growth
    np.testing.assert_array_equal(tw.eps, np.where(redo, 1e-6, 1e-4))
    np.testing.assert_array_equal(tw.growth, np.where(redo, small.growth, big.growth))
    np.testing.assert_array_equal(tw.survival, np.where(redo, small.survival, big.survival))
