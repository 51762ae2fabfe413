"""CMA-ES optimiser: improvement, bounds, bit-for-bit resume (SIGKILL, stop request), independence from
threads and from the Dask backend, clear errors, CLI, provenance, background job. Short simulations
(0.5-1 s) and few generations keep this under ~2 minutes on 2 cores."""
import argparse
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from reflexcore import evaluate, optimize as opt, pathway
from app.provenance import result_preset
from reflexcore.optimize import (CheckpointError, OptimizationJob, OptimizeSettings, SchedulerError, load_checkpoint,
                                 optimize, optimize_seeds)
from reflexcore.optimize import backends, checkpoint as ckpt_mod
from reflexcore.pathway import LOWER, UPPER
from reflexcore.preset import load_preset, save_preset

ROOT = Path(__file__).resolve().parents[2]
# Kill/stop/resume reference: popsize 8, 0.5 s simulations, one thread (one batch of 8 per generation).
REF = dict(popsize=8, duration=0.5, seed=3, workers=1)
N_REF = 6


@pytest.fixture(scope="module")
def walk():
    return load_preset("initial_mean")


@pytest.fixture(scope="module")
def reference(walk, tmp_path_factory):
    """An uninterrupted N_REF-generation run (with checkpoint and log)."""
    d = tmp_path_factory.mktemp("ref")
    return optimize(walk, OptimizeSettings(generations=N_REF, **REF), checkpoint=d / "ref.ckpt", log_csv=d / "ref.csv")


def same(a, b):
    """Bit-for-bit equal outcome of two runs."""
    return (a.best_cost == b.best_cost and np.array_equal(a.best_params, b.best_params)
            and a.generations == b.generations and a.evaluations == b.evaluations
            and [r["best"] for r in a.history] == [r["best"] for r in b.history]
            and [r["sigma"] for r in a.history] == [r["sigma"] for r in b.history])


# --- settings and stop rule ------------------------------------------------------------------------
@pytest.mark.parametrize("field,value,words", [
    ("generations", 0, "generations = 0 out of range [1, inf)"),
    ("popsize", 1, "popsize = 1 out of range [2"),
    ("sigma", 0.0, "sigma = 0.0 out of range (0, 2]"),
    ("duration", -1.0, "duration = -1.0 out of range (0, 600] s"),
    ("workers", 0, "workers = 0 out of range [1, 4096]"),
    ("window", 0, "window = 0 out of range [1, inf)"),
    ("min_progress", -1e-3, "min_progress = -0.001 out of range [0, inf)"),
    ("wall_time", 0, "wall_time = 0 out of range (0, inf) s"),
    ("timestep", 0.1, "timestep = 0.1 out of range [1e-05, 0.01] s"),
    ("seed", True, "seed = True out of range [0, 4294967295]"),
])
def test_settings_validate_names_field_and_range(field, value, words):
    with pytest.raises(ValueError) as e:
        OptimizeSettings(**{field: value}).validate()
    assert words in str(e.value)
    assert OptimizeSettings().validate().resolved_popsize == 16


def test_stop_rule_mean_relative_improvement():
    # 1% better each generation: mean relative improvement exactly 0.01
    b = [100 * 0.99 ** k for k in range(12)]
    assert opt.mean_relative_improvement(b, 12) is None  # needs window + 1 generations
    assert opt.mean_relative_improvement(b, 11) == pytest.approx(0.01, rel=1e-12)
    assert not opt.converged(b, 11, 0.009) and opt.converged(b, 11, 0.011)
    flat = [5.0] * 6 + [4.0] + [4.0] * 5
    assert opt.mean_relative_improvement(flat, 5) == 0.0 and opt.converged(flat, 5, 1e-5)
    assert opt.mean_relative_improvement(flat, 6) == pytest.approx(0.2 / 6)
    neg = [-1.0, -2.0]  # negative J (sv = +-1): relative to |b|
    assert opt.mean_relative_improvement(neg, 1) == pytest.approx(1.0)


def test_converged_stops_run(walk, monkeypatch):
    """A flat objective stops by the paper's rule after window + 1 generations."""
    def flat(P, preset, **kw):
        n = len(P)
        return evaluate.Evaluation(np.full(n, 7.0), *(np.zeros(n) for _ in range(5)), np.zeros(n, np.int64))
    monkeypatch.setattr(evaluate, "evaluate_batch", flat)
    r = optimize(walk, OptimizeSettings(generations=100, popsize=4, window=3, min_progress=1e-5, duration=0.5))
    assert r.stop_reason == "converged" and r.generations == 4


# --- a small real run ------------------------------------------------------------------------------
def test_small_run_improves_and_stays_in_bounds(walk, tmp_path, monkeypatch):
    seen = []
    real = evaluate.evaluate_batch

    def recording(P, preset, **kw):
        seen.append(np.array(P, copy=True))
        return real(P, preset, **kw)

    monkeypatch.setattr(evaluate, "evaluate_batch", recording)
    events = []
    s = OptimizeSettings(generations=5, popsize=8, duration=1.0, seed=1)
    r = optimize(walk, s, checkpoint=tmp_path / "c.ckpt", log_csv=tmp_path / "c.csv", progress=events.append)
    monkeypatch.undo()
    j0 = float(evaluate.evaluate_batch(np.tile(walk.params, (2, 1)), walk, duration=1.0).cost[0])
    assert r.best_cost < j0, (r.best_cost, j0)
    assert r.generations == 5 and r.evaluations == 40 and r.stop_reason == "generations" and r.seed == 1
    assert len(seen) == 5 and all(P.shape == (8, 71) for P in seen)  # one evaluate_batch call per generation
    X = np.concatenate(seen)
    assert np.all(X >= LOWER) and np.all(X <= UPPER)
    for x in X:
        pathway.validate_vector(x)
    assert any(np.array_equal(x, r.best_params) for x in X)
    # events: one per generation, then done
    assert [e["generation"] for e in events] == [1, 2, 3, 4, 5, 5]
    assert events[-1]["done"] and events[-1]["stop_reason"] == "generations"
    for k in ("generation", "best", "gen_best", "median", "sigma", "evals", "evals_per_s", "wall_s", "eta_s"):
        assert k in events[0]
    assert events[0]["evals"] == 8 and events[-1]["best"] == r.best_cost and events[0]["eta_s"] > 0
    assert all(a["best"] >= b["best"] for a, b in zip(events, events[1:]))
    rows = list(csv.DictReader(open(tmp_path / "c.csv")))
    assert [int(x["generation"]) for x in rows] == [1, 2, 3, 4, 5]
    assert list(rows[0]) == list(opt.LOG_COLUMNS)
    assert float(rows[-1]["best"]) == r.best_cost


def test_bounds_hold_under_large_steps(walk, monkeypatch):
    """sigma 1.5 towards an optimum outside the box: every evaluated candidate stays inside it."""
    seen = []
    target = np.where(UPPER > 0, UPPER + 1.0, LOWER - 1.0)

    def corner(P, preset, **kw):
        seen.append(np.array(P, copy=True))
        n = len(P)
        return evaluate.Evaluation(np.sum((P - target) ** 2, axis=1), *(np.zeros(n) for _ in range(5)),
                                   np.zeros(n, np.int64))
    monkeypatch.setattr(evaluate, "evaluate_batch", corner)
    optimize(walk, OptimizeSettings(generations=8, popsize=16, sigma=1.5, duration=0.5))
    X = np.concatenate(seen)
    assert X.shape == (128, 71)
    assert np.all(X >= LOWER) and np.all(X <= UPPER)
    for x in X:
        pathway.validate_vector(x)
    near = (X - LOWER < 0.05) | (UPPER - X < 0.05)
    assert near.mean() > 0.05  # the bound transform was exercised, not merely never needed


# --- resume bit for bit ----------------------------------------------------------------------------
_SCRIPT = """
import json, sys, time
sys.path.insert(0, {root!r})
from reflexcore.optimize import OptimizeSettings, optimize
from reflexcore.preset import load_preset
s = OptimizeSettings(**json.loads(sys.argv[1]))
optimize(load_preset("initial_mean"), s, checkpoint=sys.argv[2], log_csv=sys.argv[3],
         progress=lambda e: time.sleep(0.25))
"""


def test_sigkill_and_resume_equals_uninterrupted(walk, reference, tmp_path):
    ck, log = tmp_path / "k.ckpt", tmp_path / "k.csv"
    script = tmp_path / "run.py"
    script.write_text(_SCRIPT.format(root=str(ROOT)))
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, str(script), json.dumps(dict(REF, generations=1000)), str(ck), str(log)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90
        gen = 0
        while time.monotonic() < deadline and proc.poll() is None:
            if ck.exists():
                gen = load_checkpoint(ck)["generation"]
                if gen >= 2:
                    break
            time.sleep(0.02)
        assert proc.poll() is None, proc.communicate()[0].decode()[-2000:]
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    killed_at = load_checkpoint(ck)["generation"]
    assert 2 <= killed_at < N_REF
    r = optimize(walk, OptimizeSettings(generations=N_REF, **dict(REF, workers=1)), checkpoint=ck, resume=True,
                 log_csv=log)
    assert same(r, reference), (r.best_cost, reference.best_cost)
    assert not list(tmp_path.glob(".k.*.tmp"))  # no temp file of a killed write is left
    rows = list(csv.DictReader(open(log)))
    assert [int(x["generation"]) for x in rows] == list(range(1, N_REF + 1))
    assert [float(x["best"]) for x in rows] == [h["best"] for h in reference.history]


def test_stop_event_then_resume_equals_uninterrupted(walk, reference, tmp_path):
    ck = tmp_path / "s.ckpt"
    stop = threading.Event()
    events = []

    def progress(e):
        events.append(e)
        if e["generation"] >= 2:
            stop.set()

    s = OptimizeSettings(generations=N_REF, **REF)
    r1 = optimize(walk, s, checkpoint=ck, progress=progress, stop_event=stop)
    assert r1.stop_reason == "stopped" and r1.generations == 2 and events[-1]["done"]
    assert load_checkpoint(ck)["generation"] == 2
    r2 = optimize(walk, s, checkpoint=ck, resume=True)
    assert same(r2, reference)
    # a finished run resumed with a higher limit continues; with the same limit it stops at once
    r3 = optimize(walk, s, checkpoint=ck, resume=True)
    assert same(r3, reference) and r3.stop_reason == "generations"


def test_wall_time_stops_after_a_generation(walk):
    r = optimize(walk, OptimizeSettings(generations=50, wall_time=1e-6, **REF))
    assert r.stop_reason == "wall_time" and r.generations == 1


# --- independence from threads and backend --------------------------------------------------------
def test_result_independent_of_workers(walk, reference):
    r2 = optimize(walk, OptimizeSettings(generations=N_REF, **dict(REF, workers=2)))
    assert same(r2, reference), "evaluate_batch must give each candidate the same J whatever its batch"


def test_best_params_reproduce_alone(walk, reference):
    """The J the optimiser reports for its best candidate is the J of that candidate simulated alone."""
    e = evaluate.evaluate_batch(reference.best_params[None, :], walk, duration=REF["duration"])
    assert float(e.cost[0]) == reference.best_cost


@pytest.fixture(scope="module")
def cluster():
    import distributed
    c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                 dashboard_address=None)
    try:
        yield c
    finally:
        c.close()


def test_dask_equals_local(walk, reference, cluster):
    s = OptimizeSettings(generations=N_REF, scheduler=cluster.scheduler_address, **REF)
    r = optimize(walk, s)
    assert same(r, reference)


def test_dask_measures_late_distance_like_local(walk, cluster):
    """late_from reaches the Dask workers: the score sees the same COM travel as on local threads."""
    seen = {}

    def run(key, **kw):
        seen[key] = []
        optimize(walk, OptimizeSettings(generations=1, late_from=0.2, **REF, **kw),
                 score=lambda P, ev: (seen[key].append(np.array(ev.late_distance)), ev.cost)[1])
    run("local")
    run("dask", scheduler=cluster.scheduler_address)
    assert np.all(seen["local"][0] != 0) and np.array_equal(seen["dask"][0], seen["local"][0])


def flaky_evaluate(P, preset, duration, timestep, marker_dir=None):
    """Dask task that loses its 'worker' (CommClosedError) on the first try of every chunk."""
    from distributed.comm.core import CommClosedError
    key = Path(marker_dir) / f"{float(P[0, 0])!r}-{len(P)}"
    if not key.exists():
        key.write_text("x")
        raise CommClosedError("simulated lost worker")
    return backends.remote_evaluate(P, preset, duration, timestep)


def always_lost(P, preset, duration, timestep):
    from distributed.comm.core import CommClosedError
    raise CommClosedError("worker gone for good")


def test_dask_resubmits_lost_chunks(walk, cluster, tmp_path):
    import functools
    s = OptimizeSettings(duration=0.5, scheduler=cluster.scheduler_address)
    rng = np.random.default_rng(5)
    P = pathway.clip_vector(walk.params + 0.1 * rng.standard_normal((6, 71)))
    fn = functools.partial(flaky_evaluate, marker_dir=str(tmp_path))
    b = backends.dask_backend(cluster.scheduler_address, walk, s, fn=fn)
    try:
        assert [sl.stop - sl.start for sl in b.chunks(6)] == [3, 3]
        got = b(P)
        assert len(list(tmp_path.iterdir())) == 2  # both chunks were lost once and resubmitted
        local = evaluate.evaluate_batch(P, walk, duration=0.5, nthread=1)
        assert np.array_equal(got.cost, local.cost) and np.array_equal(got.t_sim, local.t_sim)
        b.fn = always_lost
        with pytest.raises(SchedulerError, match=r"failed 4 times .*CommClosedError"):
            b(P)
    finally:
        b.close()


def test_unreachable_scheduler(walk, monkeypatch):
    monkeypatch.setattr(backends, "SCHEDULER_TIMEOUT", 2.0)
    with socket.socket() as sk:
        sk.bind(("127.0.0.1", 0))
        port = sk.getsockname()[1]
    with pytest.raises(SchedulerError, match=rf"cannot reach the Dask scheduler at 'tcp://127.0.0.1:{port}' within 2 s"):
        optimize(walk, OptimizeSettings(generations=1, duration=0.5, scheduler=f"tcp://127.0.0.1:{port}"))


# --- bad checkpoints -------------------------------------------------------------------------------
def test_corrupt_and_missing_checkpoint(walk, reference, tmp_path):
    s = OptimizeSettings(generations=N_REF, **REF)
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"garbage that is not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt or not a reflexgait checkpoint"):
        optimize(walk, s, checkpoint=bad, resume=True)
    ok = Path(reference_ckpt(reference, tmp_path))
    half = tmp_path / "half.ckpt"
    half.write_bytes(ok.read_bytes()[: ok.stat().st_size // 2])  # truncated write
    with pytest.raises(CheckpointError, match="corrupt"):
        optimize(walk, s, checkpoint=half, resume=True)
    (tmp_path / "other.ckpt").write_text('{"a": 1}')
    with pytest.raises(CheckpointError, match="not a reflexgait optimisation checkpoint"):
        load_checkpoint(tmp_path / "other.ckpt")
    deep = tmp_path / "deep.ckpt"
    deep.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(CheckpointError, match="corrupt or not a reflexgait checkpoint"):
        load_checkpoint(deep)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        optimize(walk, s, checkpoint=tmp_path / "none.ckpt", resume=True)
    with pytest.raises(CheckpointError, match="resume needs a checkpoint"):
        optimize(walk, s, resume=True)


@pytest.mark.parametrize("field,value,words", [
    ("generation", -1, "generation is not a count"),
    ("best_params", [0.0] * 70, "best_params is not 71 numbers"),
    ("best_params", ["x"] * 71, "best_params is not 71 numbers"),
    ("costs", [[0.0] * 8], "costs do not match"),
    ("history", "abc", "history does not match"),
    ("fingerprint", [], "fingerprint is not a table"),
    ("wall_s", "1", "wall_s or best_cost is not a number"),
])
def test_checkpoint_fields_are_checked_on_load(reference, tmp_path, field, value, words):
    """A checkpoint whose fields have the wrong type or shape is refused with one line, before use."""
    doc = json.loads(Path(reference_ckpt(reference, tmp_path)).read_text())
    doc[field] = value
    f = tmp_path / "edited.ckpt"
    f.write_text(json.dumps(doc))
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(f)
    assert words in str(e.value) and "\n" not in str(e.value)


MALICIOUS = """
import os, pickle, sys
class Evil:
    def __reduce__(self):
        return (os.system, ("touch " + sys.argv[2],))
open(sys.argv[1], "wb").write(pickle.dumps({"format": "reflexgait-optimize-checkpoint", "version": 1, "es": Evil()}))
"""


def test_pickle_checkpoint_is_never_unpickled(tmp_path):
    """An old-style (pickle) checkpoint crafted to create a marker file when unpickled: --resume refuses
    it in one line, and the marker is never created."""
    ck, marker = tmp_path / "evil.ckpt", tmp_path / "pwned"
    subprocess.run([sys.executable, "-c", MALICIOUS, str(ck), str(marker)], check=True)
    assert ck.read_bytes()[:1] == b"\x80" and not marker.exists()
    r = subprocess.run([sys.executable, "-m", "app", "optimize", "initial_mean", "--checkpoint", str(ck), "--resume",
                        "--generations", "1", "--popsize", "4", "--duration", "0.5"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "pickle" in err[0] and str(ck) in err[0], r.stderr
    assert not marker.exists()
    with pytest.raises(CheckpointError, match="not read because a pickle can run code"):
        load_checkpoint(ck)
    assert not marker.exists()


def test_checkpoint_from_another_cma_build_is_refused(walk, reference, tmp_path):
    """The CMA-ES state is rebuilt by replaying the run, which needs the same cma."""
    state = load_checkpoint(reference_ckpt(reference, tmp_path))
    other = tmp_path / "other_cma.ckpt"
    opt.save_checkpoint(other, {**state, "versions": {**state["versions"], "cma": "3.0.0"}})
    with pytest.raises(CheckpointError, match=r"written with cma 3.0.0, this is cma"):
        optimize(walk, OptimizeSettings(generations=N_REF, **REF), checkpoint=other, resume=True)


def test_restored_es_equals_the_running_one(walk, tmp_path):
    """Replaying the told costs rebuilds CMA-ES exactly: mean, step size and covariance bit for bit."""
    s = OptimizeSettings(generations=3, **REF)
    es = ckpt_mod._new_es(walk, s)
    rng = np.random.default_rng(0)
    costs = []
    for g in range(3):
        if g > 0:
            es.stop()
        X = ckpt_mod._ask(es, g)
        c = rng.normal(size=len(X)).tolist()
        es.tell(X, c)
        costs.append(c)
    again = opt.restore_es(walk, s, costs)
    assert np.array_equal(again.mean, es.mean) and again.sigma == es.sigma
    assert np.array_equal(again.sm.C, es.sm.C)
    assert np.array_equal(np.array(again.ask()), np.array(es.ask()))


def reference_ckpt(reference, tmp_path):
    """A valid checkpoint file of the reference settings (2 generations, quick)."""
    p = tmp_path / "valid.ckpt"
    if not p.exists():
        optimize(load_preset("initial_mean"), OptimizeSettings(generations=2, **REF), checkpoint=p)
    return p


@pytest.mark.parametrize("change,words", [
    (dict(seed=4), "made with seed 3, this run has seed 4"),
    (dict(sigma=0.3), "made with sigma 0.2, this run has sigma 0.3"),
    (dict(popsize=10), "made with popsize 8, this run has popsize 10"),
    (dict(duration=0.6), "duration (s) differs"),
    (dict(timestep=0.002), "timestep (s) differs"),
    ("params", "preset parameters (starting mean) differs"),
    ("objective", "objective differs"),
    ("init", "preset initial state differs"),
    ("name", "preset name differs"),
])
def test_mismatched_checkpoint(walk, reference, tmp_path, change, words):
    ck = reference_ckpt(reference, tmp_path)
    s = OptimizeSettings(generations=N_REF, **REF)
    p = walk
    if isinstance(change, dict):
        s = OptimizeSettings(generations=N_REF, **dict(REF, **change))
    else:
        import dataclasses
        if change == "params":
            x = walk.params.copy()
            x[0] = 0.5
            p = dataclasses.replace(walk, params=x)
        elif change == "objective":
            p = dataclasses.replace(walk, objective=dataclasses.replace(walk.objective, w_act=0.0))
        elif change == "init":
            p = dataclasses.replace(walk, init_positions=dict(walk.init_positions, hip_flexion_r=20.0))
        else:
            p = dataclasses.replace(walk, name="other")
    with pytest.raises(CheckpointError) as e:
        optimize(p, s, checkpoint=ck, resume=True)
    assert words in str(e.value) and str(ck) in str(e.value)
    # settings that do not change the search may differ
    ok = OptimizeSettings(generations=2, window=7, min_progress=0.0, wall_time=100.0, **dict(REF, workers=2))
    assert optimize(walk, ok, checkpoint=ck, resume=True).generations == 2


def test_checkpoint_from_another_mujoco_build_is_refused(walk, reference, tmp_path):
    """The same parameters give other trajectories under another MuJoCo build: no splicing of searches."""
    state = load_checkpoint(reference_ckpt(reference, tmp_path))
    assert state["versions"]["mujoco"] == mujoco.__version__
    other = tmp_path / "other_build.ckpt"
    opt.save_checkpoint(other, {**state, "versions": {**state["versions"], "mujoco": "3.9.9"}})
    with pytest.raises(CheckpointError) as e:
        optimize(walk, OptimizeSettings(generations=N_REF, **REF), checkpoint=other, resume=True)
    msg = str(e.value)
    assert str(other) in msg and "MuJoCo 3.9.9" in msg and f"this is MuJoCo {mujoco.__version__}" in msg
    assert "mujoco==3.9.9" in msg and "\n" not in msg
    assert load_checkpoint(other)["generation"] == state["generation"]  # refused, not overwritten


# --- CLI -------------------------------------------------------------------------------------------
def cli(argv):
    from app import optimize_cmd
    ap = argparse.ArgumentParser(prog="reflexgait")
    sub = ap.add_subparsers()
    optimize_cmd.add_parser(sub)
    a = ap.parse_args(["optimize", *argv])
    return a.func(a)


def test_cli_run_out_and_resume(tmp_path, capsys):
    out, ck = tmp_path / "best.toml", tmp_path / "run.ckpt"
    args = ["initial_mean", "--generations", "2", "--popsize", "4", "--duration", "0.5", "--seed", "9",
            "--checkpoint", str(ck), "--out", str(out), "--workers", "1"]
    assert cli(args) == 0
    p = load_preset(out)
    m = p.meta["optimize"]
    assert m["seed"] == 9 and m["generations"] == 2 and m["evaluations"] == 8 and m["duration"] == 0.5
    assert m["timestep"] == 0.001 and m["J"] == load_checkpoint(ck)["best_cost"]
    assert m["mujoco"] == mujoco.__version__ == load_checkpoint(ck)["versions"]["mujoco"]
    assert np.array_equal(p.params, load_checkpoint(ck)["best_params"])
    assert m["command"].startswith("reflexgait optimize initial_mean --generations 2 --seed 9 --sigma 0.2 --popsize 4")
    assert (tmp_path / "run.csv").exists()  # default log next to the checkpoint
    capsys.readouterr()
    assert cli(args) == 2  # existing checkpoint without --resume
    assert "add --resume" in capsys.readouterr().err
    args[2] = "3"
    assert cli(args + ["--resume"]) == 2  # the resume would replace --out
    assert "--out" in capsys.readouterr().err
    assert cli(args + ["--resume", "--force"]) == 0
    assert load_preset(out).meta["optimize"]["generations"] == 3
    assert len(list(csv.DictReader(open(tmp_path / "run.csv")))) == 3


def test_cli_checks_outputs_before_the_first_generation(tmp_path, capsys):
    """Unwritable outputs are refused before any simulation: nothing is created, one line, exit 2."""
    src = tmp_path / "start.toml"
    save_preset(load_preset("initial_mean"), src)
    base = ["--generations", "1", "--popsize", "4", "--duration", "0.5", "--workers", "1"]
    cases = [
        (["initial_mean", "--out", str(tmp_path / "missing" / "b.toml")], "folder"),
        (["initial_mean", "--out", str(tmp_path)], "is a folder"),
        ([str(src), "--out", str(src)], "is the input preset; add --force"),
        (["initial_mean", "--checkpoint", str(tmp_path / "no" / "c.ckpt")], "does not exist"),
        (["initial_mean", "--out", str(tmp_path / "b.toml"), "--log", "/dev/full"], "not a regular file"),
    ]
    before = sorted(tmp_path.iterdir())
    for argv, words in cases:
        assert cli(argv + base) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err
    assert sorted(tmp_path.iterdir()) == before


SMALL_FILES = """
import resource, signal, sys
from app.cli import main
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # a write past the limit fails with EFBIG, as on a full disk
resource.setrlimit(resource.RLIMIT_FSIZE, (4000, 4000))  # the checkpoint (2.7 kB) fits, the preset (4.9 kB) not
sys.exit(main(sys.argv[1:]))
"""


def test_cli_failed_final_write_is_recovered_with_resume(tmp_path, capsys, monkeypatch):
    """With --out and no --checkpoint the run keeps a checkpoint beside --out: when the final write
    fails (files limited to 4 kB, as a nearly full disk would), the same command with --resume writes
    the result without simulating again."""
    out, ck = tmp_path / "best.toml", tmp_path / "best.ckpt"
    argv = ["initial_mean", "--generations", "2", "--popsize", "4", "--duration", "0.5", "--workers", "1",
            "--out", str(out)]
    r = subprocess.run([sys.executable, "-c", SMALL_FILES, "optimize", *argv], capture_output=True, text=True,
                       timeout=600, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()[-1]  # after the progress bar
    assert err.startswith("reflexgait optimize: error: cannot write --out")
    assert str(ck) in err and "--resume" in err
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] != []
    state = load_checkpoint(ck)
    assert state["generation"] == 2
    calls = []
    monkeypatch.setattr(evaluate, "evaluate_batch", lambda *a, **k: calls.append(1))
    assert cli(argv + ["--resume"]) == 0
    assert calls == []  # nothing simulated again
    p = load_preset(out)
    assert np.array_equal(p.params, state["best_params"]) and p.meta["optimize"]["J"] == state["best_cost"]


@pytest.mark.parametrize("argv,words", [
    (["nope_gait"], "unknown preset 'nope_gait'"),
    (["initial_mean", "--generations", "0"], "--generations = 0 out of range [1, inf)"),
    (["initial_mean", "--popsize", "1"], "--popsize = 1 out of range"),
    (["initial_mean", "--resume"], "--resume needs --checkpoint FILE"),
    (["initial_mean", "--resume", "--checkpoint", "/nonexistent/x.ckpt"], "no checkpoint /nonexistent/x.ckpt"),
    (["initial_mean", "--seeds", "0"], "--seeds = 0 out of range"),
])
def test_cli_bad_input(argv, words, capsys):
    assert cli(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("reflexgait optimize: error: ") and words in err[0], err


def test_cli_bad_checkpoints_and_scheduler(tmp_path, capsys, monkeypatch):
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint")
    assert cli(["initial_mean", "--checkpoint", str(bad), "--resume"]) == 2
    assert "corrupt or not a reflexgait checkpoint" in capsys.readouterr().err
    ck = tmp_path / "m.ckpt"
    assert cli(["initial_mean", "--checkpoint", str(ck), "--generations", "1", "--popsize", "4", "--duration", "0.5",
                "--seed", "1", "--workers", "1"]) == 0
    capsys.readouterr()
    assert cli(["initial_mean", "--checkpoint", str(ck), "--resume", "--popsize", "4", "--duration", "0.5",
                "--seed", "2"]) == 2
    assert "made with seed 1, this run has seed 2" in capsys.readouterr().err
    # the same run on other physics (the preset's own, not the paper's) is another search
    assert cli(["initial_mean", "--checkpoint", str(ck), "--resume", "--popsize", "4", "--duration", "0.5",
                "--seed", "1", "--contact", "mujoco"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "physics (contact, activation, start) differs" in err[0], err
    monkeypatch.setattr(backends, "SCHEDULER_TIMEOUT", 1.0)
    with socket.socket() as sk:
        sk.bind(("127.0.0.1", 0))
        port = sk.getsockname()[1]
    assert cli(["initial_mean", "--generations", "1", "--duration", "0.5", "--scheduler", f"tcp://127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("reflexgait optimize: error: cannot reach the Dask scheduler")


def test_cli_ctrl_c_keeps_checkpoint(tmp_path, capsys, monkeypatch):
    ck = tmp_path / "i.ckpt"
    real = evaluate.evaluate_batch
    calls = []

    def interrupt_third(P, preset, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(P, preset, **kw)
    monkeypatch.setattr(evaluate, "evaluate_batch", interrupt_third)
    assert cli(["initial_mean", "--generations", "5", "--popsize", "4", "--duration", "0.5", "--checkpoint", str(ck)]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "--resume" in err and str(ck) in err
    assert load_checkpoint(ck)["generation"] == 2


# --- seeds and provenance --------------------------------------------------------------------------
def test_seeds_and_result_preset(walk, tmp_path):
    s = OptimizeSettings(generations=2, popsize=4, duration=0.5, seed=5)
    runs = optimize_seeds(walk, s, 2, checkpoint=tmp_path / "m.ckpt", log_csv=tmp_path / "m.csv")
    assert [r.seed for r in runs] == [5, 6]
    assert (tmp_path / "m.ckpt.seed5").exists() and (tmp_path / "m.ckpt.seed6").exists()
    assert (tmp_path / "m.seed5.csv").exists() and (tmp_path / "m.seed6.csv").exists()
    single = optimize(walk, OptimizeSettings(generations=2, popsize=4, duration=0.5, seed=6))
    assert same(single, runs[1])  # each seed is an ordinary independent run
    p = result_preset(walk, runs, s, source="initial_mean")
    best = min(runs, key=lambda r: r.best_cost)
    assert np.array_equal(p.params, best.best_params) and p.meta["optimize"]["J"] == best.best_cost
    assert p.meta["optimize"]["seeds"] == [5, 6] and "--seeds 2" in p.meta["optimize"]["command"]
    q = load_preset(save_preset(p, tmp_path / "best.toml"))
    assert q == p and q.objective == walk.objective


# --- background job --------------------------------------------------------------------------------
def _wait(job, pred, seen, timeout=90.0):
    t = time.monotonic() + timeout
    while time.monotonic() < t:
        seen += job.poll()
        if pred():
            return True
        time.sleep(0.05)
    return False


def test_job_start_poll_stop_resume(walk, tmp_path):
    ck = tmp_path / "job.ckpt"
    s = OptimizeSettings(generations=1000, **REF)
    job = OptimizationJob(walk, s, ck)
    assert not job.running and job.best_params() is None and job.poll() == []
    polled = []
    job.start()
    try:
        gens = lambda: [e["generation"] for e in job.history() if not e.get("done")]
        assert _wait(job, lambda: len(gens()) >= 2, polled), job.history()
        assert job.running
        bp = job.best_params()
        assert bp is not None and bp.shape == (71,)
        pathway.validate_vector(bp)
        job.stop(timeout=20)
        assert not job.running
        polled += job.poll()
        hist = job.history()
        assert polled == hist  # poll hands out every event exactly once
        assert hist[-1]["done"] and hist[-1]["stop_reason"] == "stopped"
        g_stop = load_checkpoint(ck)["generation"]
        assert g_stop == max(gens()) >= 2
        assert all(len(e["best_params"]) == 71 for e in hist if not e.get("done"))
        assert np.array_equal(job.best_params(), load_checkpoint(ck)["best_params"])
        job.start(resume=True)  # the same job again: continues the checkpoint
        assert _wait(job, lambda: max(gens()) >= g_stop + 2, polled)
        job.stop(timeout=20)
        polled += job.poll()
        assert polled == job.history()
        g = gens()
        assert g == list(range(1, len(g) + 1))  # continuous: no generation lost or repeated
        g_end = load_checkpoint(ck)["generation"]
        assert g_end == g[-1]
        # a new job object on the checkpoint starts with the checkpoint's history
        job3 = OptimizationJob(walk, s, ck)
        job3.start()
        first = job3.poll()
        job3.stop(timeout=20)
        assert [e["generation"] for e in first] == list(range(1, g_end + 1)) and all(e["resumed"] for e in first)
        assert np.array_equal(job3.best_params(), load_checkpoint(ck)["best_params"])
        # a mismatched checkpoint is refused before any process starts
        job2 = OptimizationJob(walk, dataclasses_replace(s, seed=4), ck)
        with pytest.raises(CheckpointError, match="seed"):
            job2.start()
        assert not job2.running
    finally:
        job.stop(timeout=5)


def dataclasses_replace(s, **kw):
    import dataclasses
    return dataclasses.replace(s, **kw)


def test_score_hook_ranks_by_the_given_cost(walk):
    """optimize(score=...) ranks by the supplied cost: maximising survival time, the best kept is the
    longest survivor seen, and it reproduces alone."""
    s = OptimizeSettings(generations=3, popsize=8, duration=1.0, seed=5, workers=1)
    r = optimize(walk, s, score=lambda P, ev: -np.asarray(ev.t_sim))
    again = evaluate.evaluate_batch(r.best_params[None], walk, duration=1.0, nthread=1)
    assert r.best_cost == -float(again.t_sim[0]) and r.best_cost < -0.5


def test_late_distance_is_the_com_travel_that_gait_analysis_measures():
    """evaluate_batch(late_from=T0): the whole-body COM's x travel from T0 to the end, equal to the recorded
    trajectory's (what gait.analyze's velocity is made of); 0 for a candidate that fell before T0; the
    objective's J is unchanged by the extra measurement; a T0 outside (0, t_max) is refused by name."""
    from reflexcore.simulator import simulate
    w = load_preset("walk_fwd_mujoco")
    P = np.stack([w.params, pathway.LOWER])  # the lower bounds fall at 0.39 s
    ev = evaluate.evaluate_batch(P, w, duration=3.0, late_from=1.0, nthread=2)
    plain = evaluate.evaluate_batch(P, w, duration=3.0, nthread=2)
    r = simulate(w.params, w.qpos_si(), w.qvel_si(), 3.0)
    assert r.time[100] == pytest.approx(1.0) and ev.t_sim[0] == 3.0 and ev.t_sim[1] < 1.0
    assert ev.late_distance[0] == pytest.approx(r.com[-1, 0] - r.com[100, 0], abs=1e-9)
    assert 1.5 < ev.late_distance[0] < ev.distance[0] and ev.late_distance[1] == 0.0
    np.testing.assert_array_equal(ev.cost, plain.cost)
    assert plain.late_distance is None
    with pytest.raises(ValueError, match=r"late_from = 3.0 out of range \(0, t_max = 3\) s"):
        evaluate.evaluate_batch(P, w, duration=3.0, late_from=3.0)


def test_late_from_is_part_of_the_checkpoint_fingerprint(walk, reference, tmp_path):
    """A checkpoint written without late_from (all before the field existed) resumes only without it,
    and one written with it only with the same value: the scores of the two runs differ."""
    ck = reference_ckpt(reference, tmp_path)
    with pytest.raises(CheckpointError, match=r"late_from \(s\) differs \(checkpoint None, this run 0.2\)"):
        optimize(walk, OptimizeSettings(generations=N_REF, late_from=0.2, **REF), checkpoint=ck, resume=True)
    late = tmp_path / "late.ckpt"
    optimize(walk, OptimizeSettings(generations=1, late_from=0.2, **REF), checkpoint=late)
    with pytest.raises(CheckpointError, match=r"late_from \(s\) differs \(checkpoint 0.2, this run None\)"):
        optimize(walk, OptimizeSettings(generations=2, **REF), checkpoint=late, resume=True)
    assert optimize(walk, OptimizeSettings(generations=2, late_from=0.2, **REF), checkpoint=late,
                    resume=True).generations == 2


def test_first_candidate_is_the_starting_mean(walk, monkeypatch):
    """Generation 1 evaluates the preset's own parameters first, so best J <= J(start)."""
    seen = []
    real = evaluate.evaluate_batch
    monkeypatch.setattr(evaluate, "evaluate_batch", lambda P, preset, **kw: (seen.append(np.array(P)), real(P, preset, **kw))[1])
    r = optimize(walk, OptimizeSettings(generations=1, popsize=4, duration=0.5, seed=9, workers=1))
    monkeypatch.undo()
    assert np.array_equal(seen[0][0], walk.params) and not np.array_equal(seen[0][1], walk.params)
    j0 = float(evaluate.evaluate_batch(walk.params[None], walk, duration=0.5, nthread=1).cost[0])
    assert r.best_cost <= j0


