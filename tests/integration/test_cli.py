"""`reflexgait simulate` and `bench` end to end through the console entry point."""
from __future__ import annotations

import csv
import json
import pathlib
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from reflexcore.names import COORDS, MUSCLES


def cli(*args, check=True):
    r = subprocess.run([sys.executable, "-m", "app", *args], capture_output=True, text=True, timeout=600)
    if check and r.returncode != 0:
        raise AssertionError(f"exit {r.returncode}: {r.stderr}")
    return r


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    r = cli("simulate", "initial_mean", "--duration", "2", "--json", "--csv", str(d / "run.csv"), "--rrd", str(d / "run.rrd"))
    return json.loads(r.stdout), d


def test_simulate_json_summary(simulated):
    s, _ = simulated
    for key in ("fell", "diverged", "t_sim", "distance", "velocity", "stride_length", "stride_duration", "gait", "cost",
                "R_hip", "shift_hip", "R_knee", "R_ankle", "R_grf"):
        assert key in s
    assert s["preset"] == "initial_mean" and s["t_max"] == 2.0
    assert s["fell"] and s["gait"] == "fall" and 0 < s["t_sim"] < 2.0  # the unoptimised starting mean falls
    # J recomputed from the summary's own numbers (sv = 0 formula; effort window starts at 2/3 s)
    v = s["distance"] / max(s["t_sim"], 2.0)
    j_act = s["effort"] / max(abs(s["distance"]), 1e-3)
    assert s["cost"] == pytest.approx(100 * (abs(1 - v / 1.2) + 1 - s["t_sim"] / 2.0) + 1000 * j_act, rel=1e-9)


def test_short_run_says_too_short_to_classify_not_stand():
    """walk_fwd_mujoco walks, but 3 s leave 2 s after the skipped first third: one stride, no class."""
    js = json.loads(cli("simulate", "walk_fwd_mujoco", "--duration", "3", "--json").stdout)
    assert not js["fell"] and js["velocity"] > 1.0
    assert js["gait"] == "too short to classify" and js["strides_analysed"] < js["strides_needed"] == 2
    assert js["gait_note"].startswith("too short to classify (needs 2 strides")
    line = cli("simulate", "walk_fwd_mujoco", "--duration", "3").stdout.splitlines()[0]
    assert "too short to classify" in line and "stand" not in line
    # the duration it suggests is enough: the same preset then classifies as a walk
    n = int(re.search(r"simulate (\d+) s or more", js["gait_note"]).group(1))
    assert json.loads(cli("simulate", "walk_fwd_mujoco", "--duration", str(n), "--json").stdout)["gait"] == "walk"


def test_simulate_is_deterministic(simulated):
    s, _ = simulated
    again = json.loads(cli("simulate", "initial_mean", "--duration", "2", "--json").stdout)
    assert again == s


def test_csv_columns_and_rows(simulated):
    s, d = simulated
    with open(d / "run.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[:10] == ["time", *COORDS]
    assert header[10:14] == ["grf_r_x", "grf_r_y", "grf_l_x", "grf_l_y"]
    assert header[14:18] == [f"{MUSCLES[0]}.{k}" for k in ("excitation", "activation", "length", "force")]
    assert len(header) == 14 + 4 * 18
    data = np.array(rows[1:], float)
    assert np.allclose(np.diff(data[:, 0]), 0.01)               # one row per 10 ms
    assert data[-1, 0] == pytest.approx(s["t_sim"], abs=0.01)
    hip = data[:, header.index("hip_flexion_r")]
    assert np.max(np.abs(hip)) > 5                                # degrees, not radians
    grf = data[:, header.index("grf_r_y")] + data[:, header.index("grf_l_y")]
    assert 0.5 < np.mean(grf[:40]) < 2.0                          # body weights, standing-ish start
    act = data[:, [header.index(f"{m}.activation") for m in MUSCLES]]
    assert act.min() >= 0.01 - 1e-9 and act.max() <= 1.0


def test_rrd_has_signals_and_blueprint(simulated):
    from rerun.chunk import RrdReader
    _, d = simulated
    rd = RrdReader(str(d / "run.rrd"))
    summary = rd.store().summary()
    for entity in ("/muscles/soleus_r/activation", "/muscles/vasti_l/fiber_length", "/muscles/tib_ant_r/force",
                   "/muscles/gastroc_r/excitation", "/grf/r_y", "/joint_angle/knee_angle_r"):
        assert entity in summary
    assert "sim_time" in summary
    assert len(rd.blueprints()) == 1


@pytest.mark.parametrize("args, needle", [
    (("simulate", "no_such_preset"), "unknown preset"),
    (("simulate", "/nonexistent/file.toml"), "file.toml"),
    (("simulate", "walk_fwd_mujoco", "--duration", "-3"), "--duration"),
])
def test_bad_input_exits_2_with_one_line(args, needle):
    r = cli(*args, check=False)
    assert r.returncode == 2
    assert needle in r.stderr
    assert r.stdout == ""


@pytest.mark.parametrize("step", ["2e-06", "0.02", "0"])
def test_every_entry_point_refuses_the_same_time_steps(step, tmp_path):
    """simulate, bench, optimize and the staged search share reflexcore.physics.TIMESTEP_RANGE: a step
    outside [1e-05, 0.01] s is refused by each in one line naming the option and that range, exit 2."""
    root = pathlib.Path(__file__).resolve().parents[2]
    runs = [cli("simulate", "walk_fwd_mujoco", "--timestep", step, check=False),
            cli("bench", "--timestep", step, check=False),
            cli("optimize", "walk_fwd_mujoco", "--timestep", step, "--out", str(tmp_path / "o.toml"), check=False),
            subprocess.run([sys.executable, str(root / "tools" / "staged_search.py"), "walk_fwd_mujoco", str(tmp_path / "s.toml"),
                            "--timestep", step], capture_output=True, text=True, timeout=120, cwd=root)]
    for r in runs:
        line = r.stderr.strip()
        assert r.returncode == 2 and "--timestep" in line and "[1e-05, 0.01] s" in line, line
        assert len(line.splitlines()) == 1 and "Traceback" not in line
    assert not any(tmp_path.iterdir())


def test_bad_toml_names_the_line(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("name = 'x'\n[params\n")
    r = cli("simulate", str(f), check=False)
    assert r.returncode == 2 and "bad.toml" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_bench_json(tmp_path):
    out = tmp_path / "bench.json"
    cli("bench", "--batch-size", "4", "--steps", "50", "--repeats", "1", "--no-generation", "--json", str(out))
    res = json.loads(out.read_text())
    assert set(res["contacts"]) == {"mujoco", "hunt_crossley"}
    for contact, b in res["contacts"].items():
        assert b["physics"]["contact"] == contact
        for key in ("bare_us_per_step", "full_us_per_step", "tendon_us_per_step", "batch_size", "batch_threads",
                    "batch_us_per_sim_step", "realtime_factor_per_core"):
            assert key in b and b[key] > 0
        assert b["tendon_share_of_bare"] == pytest.approx(b["tendon_us_per_step"] / b["bare_us_per_step"], rel=0.01)
        assert b["batch_size"] == 4
        assert b["realtime_factor_per_core"] == pytest.approx(  # bench rounds it to 2 decimals
            res["timestep"] / (b["batch_us_per_sim_step"] * b["batch_threads"] * 1e-6), rel=0.02, abs=0.005)
    r = res["ratios"]
    assert r["bare_step_hunt_crossley_to_mujoco"] == pytest.approx(
        res["contacts"]["hunt_crossley"]["bare_us_per_step"] / res["contacts"]["mujoco"]["bare_us_per_step"], rel=0.01)


# --- output files --------------------------------------------------------------------------------
@pytest.mark.parametrize("flag, target, words", [
    ("--csv", "{d}", "is a folder"),
    ("--csv", "/dev/full", "is not a regular file"),
    ("--rrd", "/dev/full", "is not a regular file"),
    ("--rrd", "{d}/missing/run.rrd", "does not exist"),
    ("--csv", "{d}/old.csv", "exists; add --force"),
])
def test_unwritable_output_is_refused_before_simulating(tmp_path, flag, target, words):
    (tmp_path / "old.csv").write_text("old\n")
    r = cli("simulate", "initial_mean", "--duration", "0.2", flag, target.format(d=tmp_path), check=False)
    assert r.returncode == 2 and r.stdout == ""
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and flag in err[0] and words in err[0], err
    assert (tmp_path / "old.csv").read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["old.csv"]


def test_force_replaces_an_existing_output(tmp_path):
    (tmp_path / "old.csv").write_text("old\n")
    cli("simulate", "initial_mean", "--duration", "0.2", "--csv", str(tmp_path / "old.csv"), "--force")
    assert (tmp_path / "old.csv").read_text().startswith("time,pelvis_tilt,")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.csv"]  # no temp file left


FULL_DISK = """
import resource, signal, sys
from app.cli import main
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # a write past the limit fails with EFBIG, as on a full disk
resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("flag", ["--csv", "--rrd"])
def test_a_failed_write_keeps_the_old_file_and_the_summary(tmp_path, flag):
    """A write that fails half way (files limited to 4 kB, as a full disk would) leaves the old file as it
    was and no temp file; the JSON summary was already printed; one line on stderr, exit 2."""
    old = tmp_path / "out.dat"
    old.write_text("old\n")
    cli("simulate", "initial_mean", "--duration", "0.2")  # the compiled kernels are cached before the limit
    r = subprocess.run([sys.executable, "-c", FULL_DISK, "simulate", "initial_mean", "--duration", "1", "--json",
                        flag, str(old), "--force"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 2
    assert json.loads(r.stdout)["preset"] == "initial_mean"
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and f"cannot write {flag}" in err[0] and "the old file is unchanged" in err[0], err
    assert old.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["out.dat"]


def test_duration_range_is_the_objectives(tmp_path):
    """simulate --duration takes what the objective takes, (0, 600] s, and says so in one line."""
    from reflexcore.preset import T_MAX_MAX
    r = cli("simulate", "initial_mean", "--duration", str(T_MAX_MAX + 1), check=False)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and f"out of range (0, {T_MAX_MAX:g}] s" in err[0], err


def test_report_writes_figures_and_refuses_to_replace_them(tmp_path):
    out = tmp_path / "rep"
    cli("report", "initial_mean", "--duration", "1", "--out", str(out))
    rows = json.loads((out / "report.json").read_text())
    assert rows["initial_mean"]["t_max"] == 1.0 and (out / "initial_mean_cycle.png").read_bytes()[:4] == b"\x89PNG"
    # it falls before a full gait cycle: the report and the figure say so (one short panel, not eight empty ones)
    note = rows["initial_mean"]["figure_note"]
    assert note.startswith("no complete gait cycle after the first third") and "it falls at t = " in note
    from PIL import Image
    w, h = Image.open(out / "initial_mean_cycle.png").size
    assert h < w / 4, (w, h)
    r = cli("report", "initial_mean", "--duration", "1", "--out", str(out), check=False)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and "exists; add --force" in err[0], err
    cli("report", "initial_mean", "--duration", "1", "--out", str(out), "--force")
    assert sorted(p.name for p in out.iterdir()) == ["initial_mean_cycle.png", "report.json", "step_sweep.png"]
    # the step sweep alone is refused too, before any simulation; --step-sweep 0 writes no sweep
    (out / "report.json").unlink()
    (out / "initial_mean_cycle.png").unlink()
    r = cli("report", "initial_mean", "--duration", "1", "--out", str(out), check=False)
    assert r.returncode == 2 and "step_sweep.png: exists; add --force" in r.stderr and not (out / "report.json").exists()
    other = tmp_path / "rep0"
    cli("report", "initial_mean", "--duration", "1", "--out", str(other), "--step-sweep", "0")
    assert sorted(p.name for p in other.iterdir()) == ["initial_mean_cycle.png", "report.json"]
    assert "step_sweep" not in json.loads((other / "report.json").read_text())["initial_mean"]


def test_cycle_figure_has_curves_only_when_there_is_a_cycle():
    """A walk with cycles gets 8 panels of finite curves; a run that falls first gets one panel
    with the reason in words and no plotted line."""
    import matplotlib.pyplot as plt

    from app.report_cmd import cycle_figure
    from reflexcore.preset import load_preset, objective_for
    from reflexcore.simulator import simulate
    from reflexcore.summary import summarize

    figs = {}
    for name, dur in (("walk_fwd_mujoco", 6.0), ("initial_mean", 1.0)):
        p = load_preset(name)
        r = simulate(p.params, p.qpos_si(), p.qvel_si(), dur, physics=p.physics)
        figs[name] = cycle_figure(name, r, summarize(r, objective_for(p, dur)))
    walk, fall = figs["walk_fwd_mujoco"], figs["initial_mean"]
    assert len(walk.axes) == 8
    assert all(np.isfinite(ln.get_ydata()).all() for ax in walk.axes for ln in ax.get_lines())
    assert len(fall.axes) == 1 and not fall.axes[0].axison and not fall.axes[0].get_lines()
    words = " ".join(t.get_text() for t in fall.axes[0].texts)
    assert "no complete gait cycle" in words and "it falls at t = " in words
    plt.close("all")


def test_cli_refuses_bad_presets_in_one_line_with_exit_2(tmp_path):
    """A preset whose params is a string, and a folder given as a preset: one line, exit 2, no output."""
    import tomli_w
    from reflexcore.preset import dumps_preset, load_preset
    f = tmp_path / "all.toml"
    doc = tomllib.loads(dumps_preset(load_preset("initial_mean")))
    f.write_text(tomli_w.dumps({**doc, "params": "all"}))
    (tmp_path / "dir.toml").mkdir()
    for arg in (f, tmp_path / "dir.toml"):
        r = subprocess.run([sys.executable, "-m", "app", "simulate", str(arg)], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 2 and r.stdout == ""
        assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("reflexgait simulate: error: ")
