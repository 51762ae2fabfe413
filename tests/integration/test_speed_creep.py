"""reflexcore.speed_creep and tools/speed_creep.py on walk_fwd_unclimbed's 4 s runs: the speed gradient against the
speed of real steps, the round's survival filter and choice, and the tool's checkpoint, resume and refusals."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reflexcore import pathway
from reflexcore.evaluate import TRACK_DT, evaluate_batch
from reflexcore.preset import load_preset
from reflexcore.speed_creep import CreepSettings, creep_round, speed_gradient

ROOT = Path(__file__).resolve().parents[2]
SHORT = dict(duration=4.0, speed_from=1.0)  # 4 s walks, speed over the last 3 s
FEW = [pathway.PARAM_INDEX[n] for n in ("c.GLU", "c.HAM", "c.SOL", "kF.SOL.SOL", "kL.TA.TA")]


def _speed(p, X, dt=0.001, s=CreepSettings(**SHORT)):
    """COM speed from speed_from to duration (m/s) and survival, measured here from the COM track."""
    ev = evaluate_batch(np.atleast_2d(X), p, duration=s.duration, timestep=dt, nthread=1)
    i0, i1 = round(s.speed_from / TRACK_DT), round(s.duration / TRACK_DT)
    return (ev.com_track[:, i1] - ev.com_track[:, i0]) / (s.duration - s.speed_from), ev.t_sim >= s.duration - 1e-6


def test_speed_gradient_predicts_the_speed_of_small_steps_along_it():
    p = load_preset("walk_fwd_unclimbed")
    v0, g = speed_gradient(p, p.params, CreepSettings(**SHORT), 1, index=FEW)
    assert np.count_nonzero(g) == len(FEW) and not np.any(np.delete(g, FEW))
    assert v0 == pytest.approx(_speed(p, p.params)[0][0], abs=1e-12)
    u = g / np.linalg.norm(g)
    for a in (0.002, 0.005):
        dv = _speed(p, p.params + a * u)[0][0] - v0
        assert dv == pytest.approx(a * np.linalg.norm(g), rel=0.2), (a, dv)  # linear to 10 % measured


def test_speed_gradient_takes_the_one_sided_difference_at_a_bound():
    p = load_preset("walk_fwd_unclimbed")
    x = p.params.copy()
    i = pathway.PARAM_INDEX["c.GLU"]
    x[i] = pathway.UPPER[i]
    s = CreepSettings(**SHORT)
    _, g = speed_gradient(p, x, s, 1, index=[i])
    below = x.copy()
    below[i] -= s.h
    v, alive = _speed(p, np.array([x, below]))
    assert alive.all() and g[i] == pytest.approx((v[0] - v[1]) / s.h, rel=1e-9) and g[i] != 0


def test_creep_round_moves_to_the_survivor_of_every_step_nearest_the_target():
    p = load_preset("walk_fwd_unclimbed")
    s = CreepSettings(target=1.5, candidates=16, sigma=0.03, step=0.05, seed=3, **SHORT)
    v0, g = speed_gradient(p, p.params, s, 1, index=FEW)
    x, v, n = creep_round(p, p.params, v0, g, np.random.default_rng(s.seed), s, 1)
    # the same candidates, drawn again, each measured here at the three steps
    rng, u = np.random.default_rng(s.seed), g / np.linalg.norm(g)
    C = np.array([pathway.clip_vector(p.params + s.step * rng.uniform() * u + s.sigma * rng.standard_normal(71))
                  for _ in range(s.candidates)])
    speeds, alive = zip(*(_speed(p, C, dt) for dt in (0.001, 0.0005, 0.00025)))
    every = np.logical_and.reduce(alive)
    assert 0 < every.sum() < s.candidates and n == every.sum()  # some fall at a step, some survive all three
    assert (alive[0] & ~every).any()  # some that walk at the own step fall at a finer one, and are left out
    k = np.flatnonzero(every)[np.argmin(np.abs(speeds[0][every] - s.target))]
    assert np.array_equal(x, C[k]) and v == pytest.approx(speeds[0][k], abs=1e-12)
    assert abs(v - s.target) < abs(v0 - s.target)


def test_creep_round_stays_put_when_nothing_survives():
    p = load_preset("walk_fwd_unclimbed")
    s = CreepSettings(target=1.5, candidates=4, sigma=1.0, step=0.0, **SHORT)  # gains scattered over their range
    g = np.ones(71)
    x, v, n = creep_round(p, p.params, 1.1, g, np.random.default_rng(0), s, 1)
    assert n == 0 and np.array_equal(x, p.params) and v == 1.1


@pytest.mark.parametrize("field, value, message", [
    ("candidates", 0, "candidates = 0 out of range [1, 10000]"),
    ("speed_from", 3.5, "speed_from = 3.5 out of range (0, duration - 1 = 3] s"),
    ("speed_from", 0.0, "speed_from = 0.0 out of range (0, duration - 1 = 3] s"),
    ("h", 0.5, "h = 0.5 out of range [1e-06, 0.1]"),
])
def test_settings_name_the_field_and_its_range(field, value, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(").replace(")", r"\)")):
        CreepSettings(**{**SHORT, field: value})


def _tool(*args):
    return subprocess.run([sys.executable, str(ROOT / "tools" / "speed_creep.py"), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def test_tool_resumes_bit_for_bit_and_refuses_what_it_must(tmp_path):
    start = str(ROOT / "presets" / "walk_fwd_unclimbed.toml")
    opts = ["--target", "1.3", "--duration", "3", "--speed-from", "1", "--candidates", "4", "--sigma", "0.01",
            "--threads", "1"]
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    r = _tool(start, str(a), "--rounds", "2", *opts)
    assert r.returncode == 0, r.stderr
    assert _tool(start, str(b), "--rounds", "1", *opts).returncode == 0
    r = _tool(start, str(b), "--rounds", "2", *opts)
    assert r.returncode == 0 and "resuming at round 1" in r.stdout, r.stderr
    da = json.loads(Path(str(a) + ".ckpt.json").read_text())
    db = json.loads(Path(str(b) + ".ckpt.json").read_text())
    assert da["x"] == db["x"] and da["rng"] == db["rng"] and da["round"] == 2
    out = load_preset(a)
    assert np.array_equal(out.params, np.array(da["x"])) and out.meta["search_creep"]["rounds"] == 2
    assert out.meta["search_creep"]["command"].startswith(f"python tools/speed_creep.py {start} {a} ")
    # other settings on the same checkpoint, an existing OUT without a checkpoint, a bad setting
    r = _tool(start, str(a), "--rounds", "3", *opts, "--step", "0.004")
    assert r.returncode == 2 and "other settings" in r.stderr and "Traceback" not in r.stderr
    c = tmp_path / "c.toml"
    c.write_text("keep me")
    r = _tool(start, str(c), "--rounds", "1", *opts)
    assert r.returncode == 2 and "exists" in r.stderr and c.read_text() == "keep me"
    r = _tool(start, str(tmp_path / "d.toml"), *opts, "--speed-from", "2.5")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "speed_from = 2.5 out of range" in r.stderr
    assert not (tmp_path / "d.toml").exists()
