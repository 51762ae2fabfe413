"""reflexcore.tunability and tools/tune_survival.py: the gradient estimate, the survival measure, and the
tool's checkpoint, resume and refusals on short runs."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reflexcore import pathway
from reflexcore.preset import load_preset
from reflexcore.tunability import (AscentSettings, antithetic_gradient, ascent_step, draw_steps, noise_survival,
                                  survival_score)

ROOT = Path(__file__).resolve().parents[2]
SHORT = dict(pairs=3, t_end=1.0, late_from=0.5)  # 6 one-second walks per step


def test_antithetic_gradient_points_up_a_known_slope():
    """On f(x) = -|x - c|^2 the estimate from many pairs lines up with the true gradient at x, and flipping
    the sign of f flips it (a sign error in the pairing would fail both)."""
    rng = np.random.default_rng(0)
    n, sigma, P = 71, 0.01, 4000
    x, c = rng.normal(size=n), rng.normal(size=n)
    eps = rng.normal(size=(P, n))
    X = np.concatenate([x + sigma * eps, x - sigma * eps])
    f = -np.sum((X - c) ** 2, axis=1)
    g = antithetic_gradient(f, eps)
    true = -2 * (x - c)
    cos = g @ true / np.linalg.norm(g) / np.linalg.norm(true)
    assert cos > 0.9, cos
    assert np.allclose(antithetic_gradient(-f, eps), -g)


def test_survival_score_penalises_an_off_target_speed_only_for_survivors():
    """The walker survives a 1 s run with full credit at a generous tolerance; a target far from its
    speed costs speed_weight x the excess; a set that falls is scored by its survival time alone."""
    walk, mean = load_preset("walk_fwd_robust"), load_preset("initial_mean")
    X = np.stack([walk.params, mean.params])
    loose = AscentSettings(t_end=1.5, late_from=0.5, v_tol=5.0)
    f, alive, v = survival_score(walk, X, loose, nthread=1)
    assert alive.tolist() == [True, False] and f[0] == 1.0 and 0 < f[1] < 1
    off = AscentSettings(t_end=1.5, late_from=0.5, v_target=v[0] + 1.0, v_tol=0.5, speed_weight=2.0)
    f2, _, _ = survival_score(walk, X, off, nthread=1)
    assert f2[0] == pytest.approx(1.0 - 2.0 * 0.5, abs=1e-12) and f2[1] == f[1]


def test_noise_survival_uses_the_gait_tests_draws():
    """Seed 0's draws are the gait test's 0.001 * RandomState(0).randn(8, 71), clipped: one of them alone,
    simulated directly, agrees with its entry."""
    walk = load_preset("walk_fwd_robust")
    alive = noise_survival(walk, walk.params, 0.001, [0], t_end=2.0, nthread=1)
    assert alive.shape == (1, 8)
    from reflexcore.evaluate import evaluate_batch
    E = 0.001 * np.random.RandomState(0).randn(8, 71)
    t = evaluate_batch(pathway.clip_vector(walk.params + E[3])[None], walk, duration=2.0, nthread=1).t_sim[0]
    assert alive[0, 3] == (t >= 2.0 - 1e-6)


def test_ascent_step_moves_the_mean_within_the_bounds():
    """One step moves the mean by lr * sigma * the estimate (about sigma per parameter), and stays in
    the parameters' bounds."""
    walk = load_preset("walk_fwd_robust")
    s = AscentSettings(**SHORT)
    x1, f, alive = ascent_step(walk, walk.params, 0, s, nthread=1)
    assert f.shape == (6,) and alive.shape == (6,)
    step = np.abs(x1 - walk.params)
    assert 0 < step.max() < 10 * s.sigma and np.all(x1 >= pathway.LOWER) and np.all(x1 <= pathway.UPPER)


def test_fine_pairs_run_at_half_the_time_step():
    """With fine_pairs = 1 of 2, the last pair's two draws (rows 1 and 3) score as they do simulated at
    0.5 ms, the others as at 1 ms; a set that falls within the run tells the two step sizes apart (its
fall times differ between them in a coarse and a fine row)."""
    mean = load_preset("initial_mean")
    s = AscentSettings(pairs=2, fine_pairs=1, t_end=1.5, late_from=0.5)
    _, f, _ = ascent_step(mean, mean.params, 0, s, nthread=1)
    eps = np.random.RandomState(s.seed).randn(2, pathway.N_PARAMS)
    X = np.concatenate([mean.params + s.sigma * eps, mean.params - s.sigma * eps])
    coarse, _, _ = survival_score(mean, X, s, nthread=1, timestep=0.001)
    fine, _, _ = survival_score(mean, X, s, nthread=1, timestep=0.0005)
    assert np.all(coarse < 1)
    assert np.array_equal(f, np.where([False, True, False, True], fine, coarse))
    assert not np.array_equal(f, coarse) and not np.array_equal(f, fine)  # both step sizes show
    with pytest.raises(ValueError, match=r"fine_pairs = 3 out of range \[0, pairs = 2\]"):
        AscentSettings(pairs=2, fine_pairs=3)


def _tool(*args):
    return subprocess.run([sys.executable, str(ROOT / "tools" / "tune_survival.py"), *args], capture_output=True,
                          text=True, timeout=600, cwd=ROOT)


def test_tool_resumes_bit_for_bit_and_refuses_what_it_must(tmp_path):
    start = str(ROOT / "presets" / "walk_fwd_robust.toml")
    opts = ["--pairs", "3", "--t-end", "1", "--late-from", "0.5"]
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    r = _tool(start, str(a), "--steps", "2", *opts)
    assert r.returncode == 0, r.stderr
    assert _tool(start, str(b), "--steps", "1", *opts).returncode == 0
    r = _tool(start, str(b), "--steps", "2", *opts)
    assert r.returncode == 0 and "resuming at step 1" in r.stdout
    xa = json.loads(Path(str(a) + ".ckpt.json").read_text())["x"]
    xb = json.loads(Path(str(b) + ".ckpt.json").read_text())["x"]
    assert xa == xb
    out = load_preset(a)
    assert np.array_equal(out.params, np.array(xa)) and out.meta["search_tunable"]["steps"] == 2
    # a climb from the climbed preset keeps the first climb's provenance beside its own
    e = tmp_path / "e.toml"
    assert _tool(str(a), str(e), "--steps", "1", *opts).returncode == 0
    chained = load_preset(e).meta
    assert chained["search_tunable_1"] == out.meta["search_tunable"] and chained["search_tunable"]["steps"] == 1
    assert chained["search_tunable"]["command"].startswith(f"python tools/tune_survival.py {a} ")
    # other settings on the same checkpoint, an existing OUT without a checkpoint, a bad setting
    r = _tool(start, str(a), "--steps", "3", "--pairs", "4", "--t-end", "1", "--late-from", "0.5")
    assert r.returncode == 2 and "other settings" in r.stderr and "Traceback" not in r.stderr
    c = tmp_path / "c.toml"
    c.write_text("keep me")
    r = _tool(start, str(c), "--steps", "1", *opts)
    assert r.returncode == 2 and "exists" in r.stderr and c.read_text() == "keep me"
    r = _tool(start, str(tmp_path / "d.toml"), "--sigma", "5", *opts)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "sigma = 5.0 out of range" in r.stderr


def test_the_winter_term_adds_each_survivors_r_about_the_survivors_mean():
    """With winter_weight w, a survivor's score gains w x (its hip R against Winter minus the survivors'
    mean R), R measured here by simulating each draw alone: survivors are reordered by R, the term sums
    to zero over them, and with w = 0 the score and the recorded settings are as before the term."""
    from reflexcore.simulator import simulate
    from reflexcore.summary import summarize
    walk = load_preset("walk_fwd_robust")
    base = dict(pairs=2, t_end=4.0, late_from=1.0)
    x0, f0, alive = ascent_step(walk, walk.params, 0, AscentSettings(**base), nthread=1)
    s = AscentSettings(**base, winter_weight=50.0, winter_curve="hip")
    x1, f1, alive1 = ascent_step(walk, walk.params, 0, s, nthread=1)
    assert alive.all() and np.array_equal(alive, alive1)
    eps = np.random.RandomState(s.seed).randn(2, pathway.N_PARAMS)
    X = np.concatenate([walk.params + s.sigma * eps, walk.params - s.sigma * eps])
    obj = dataclasses.replace(walk.objective, t_max=4.0)
    R = np.array([summarize(simulate(pathway.clip_vector(x), walk.qpos_si(), walk.qvel_si(), 4.0,
                                     physics=walk.physics), obj)["R_hip"] for x in X])
    assert np.all(np.isfinite(R)) and np.ptp(R) > 1e-4
    assert np.allclose(f1 - f0, 50.0 * (R - R.mean()), atol=1e-9)
    assert not np.allclose(x1, x0)  # the term moves the step
    assert "winter_weight" not in AscentSettings(**base).to_dict() and s.to_dict()["winter_curve"] == "hip"
    with pytest.raises(ValueError, match=r"winter_curve = 'elbow' not one of hip, knee, ankle, grf"):
        AscentSettings(winter_curve="elbow")
    with pytest.raises(ValueError, match=r"winter_weight = -1.0 out of range \[0, 1000\]"):
        AscentSettings(winter_weight=-1.0)
    with pytest.raises(ValueError, match=r"v_target = nan out of range \[-10, 10\]"):
        AscentSettings(v_target=float("nan"))  # it would make every draw's score NaN


def _pick(*args):
    return subprocess.run([sys.executable, str(ROOT / "tools" / "pick_neighbour.py"), *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=600)


def test_pick_neighbour_writes_the_surviving_draw_nearest_winters_curve(tmp_path):
    """tools/pick_neighbour.py: of 4 draws of 0.001 noise around walk_fwd_robust over 4 s, the file holds
    the draw that, simulated here alone at 1, 0.5 and 0.25 ms, lasts 4 s at each and has the highest hip
    R; its meta names it. A second call will not overwrite the file, and a bad field is refused."""
    from reflexcore.simulator import simulate
    from reflexcore.stability import neighbours
    from reflexcore.summary import summarize
    walk = load_preset("walk_fwd_robust")
    out = tmp_path / "pick.toml"
    args = ["walk_fwd_robust", str(out), "--seed", "3", "--draws", "4", "--t-end", "4", "--threads", "1"]
    r = _pick(*args)
    assert r.returncode == 0, r.stderr
    X = neighbours(walk.params, 0.001, 4, 3)
    obj = dataclasses.replace(walk.objective, t_max=4.0)
    best, best_r = None, -np.inf
    for i, x in enumerate(X):
        runs = [simulate(x, walk.qpos_si(), walk.qvel_si(), 4.0, timestep=dt, physics=walk.physics)
                for dt in (0.001, 0.0005, 0.00025)]
        if all(not run.fell for run in runs):
            R = summarize(runs[0], obj)["R_hip"]
            if R > best_r:
                best, best_r = i, R
    assert best is not None
    picked = load_preset(out)
    assert np.array_equal(picked.params, X[best])
    assert picked.meta["search_pick"]["draw"] == best and picked.meta["search_pick"]["R"] == pytest.approx(best_r)
    before = out.read_bytes()
    again = _pick(*args)
    assert again.returncode == 2 and "exists; pass --force" in again.stderr and out.read_bytes() == before
    bad = _pick("walk_fwd_robust", str(tmp_path / "b.toml"), "--curve", "elbow")
    assert bad.returncode == 2 and "curve = 'elbow' not one of hip, knee, ankle, grf" in bad.stderr
    assert "Traceback" not in bad.stderr and not (tmp_path / "b.toml").exists()


def test_both_steps_scores_each_draw_by_its_worse_step():
    """With both_steps every draw runs at 1 and 0.5 ms: its score is the lower of the two survival scores and
    it counts as alive only if it survives both; fine_pairs cannot be combined with it."""
    mean = load_preset("initial_mean")
    s = AscentSettings(pairs=2, t_end=1.5, late_from=0.5, both_steps=True)
    _, f, alive = ascent_step(mean, mean.params, 0, s, nthread=1)
    eps = np.random.RandomState(s.seed).randn(2, pathway.N_PARAMS)
    X = np.concatenate([mean.params + s.sigma * eps, mean.params - s.sigma * eps])
    coarse, a1, _ = survival_score(mean, X, s, nthread=1, timestep=0.001)
    fine, a2, _ = survival_score(mean, X, s, nthread=1, timestep=0.0005)
    assert not np.array_equal(coarse, fine)  # the two steps differ here, so the min is a real choice
    assert np.array_equal(f, np.minimum(coarse, fine)) and np.array_equal(alive, a1 & a2)
    assert s.to_dict()["both_steps"] is True and "both_steps" not in AscentSettings().to_dict()
    with pytest.raises(ValueError, match="fine_pairs = 1 must be 0 with both_steps"):
        AscentSettings(pairs=2, fine_pairs=1, both_steps=True)


def test_spread_steps_runs_each_pair_at_its_own_step_between_1_and_0_5_ms():
    """With spread_steps = 3 of 3 pairs, pair i's two draws score as simulated at 1, 0.75 and 0.5 ms (i = 0, 1,
    2), and the climb's settings record it; a set that falls within the run tells the steps apart."""
    mean = load_preset("initial_mean")
    s = AscentSettings(pairs=3, t_end=1.5, late_from=0.5, spread_steps=3)
    assert np.allclose(draw_steps(s), [0.001, 0.00075, 0.0005] * 2, rtol=0, atol=1e-15)
    _, f, _ = ascent_step(mean, mean.params, 0, s, nthread=1)
    eps = np.random.RandomState(s.seed).randn(3, pathway.N_PARAMS)
    X = np.concatenate([mean.params + s.sigma * eps, mean.params - s.sigma * eps])
    by_step = {dt: survival_score(mean, X, s, nthread=1, timestep=dt)[0] for dt in (0.001, 0.00075, 0.0005)}
    expect = np.array([by_step[dt][r] for r, dt in enumerate([0.001, 0.00075, 0.0005] * 2)])
    assert np.array_equal(f, expect)
    assert not np.array_equal(f, by_step[0.001]) and not np.array_equal(f, by_step[0.0005])
    assert s.to_dict()["spread_steps"] == 3 and "spread_steps" not in AscentSettings().to_dict()
    with pytest.raises(ValueError, match=r"spread_steps = 1 out of range: 0 or \[2, pairs = 3\]"):
        AscentSettings(pairs=3, spread_steps=1)
    with pytest.raises(ValueError, match="fine_pairs = 1 must be 0 with spread_steps"):
        AscentSettings(pairs=3, spread_steps=2, fine_pairs=1)
