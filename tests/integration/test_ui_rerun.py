"""The Rerun recording holds the 3D model beside the signals: segments, muscle paths coloured by
activation, GRF arrows, at every recorded sample (checked with `rerun rrd print`)."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reflexcore.preset import load_preset


@pytest.fixture(scope="module")
def rollout():
    from reflexcore.simulator import simulate

    p = load_preset("walk_fwd_mujoco")
    return simulate(p.params, p.qpos_si(), p.qvel_si(), 1.0)


def _rerun() -> str:
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(exe).exists():
        pytest.fail("the `rerun` command (rerun-sdk) is missing", pytrace=False)
    return exe


def test_recording_holds_the_3d_model(rollout, tmp_path):
    from app.rerun_log import write_rrd

    path = write_rrd(rollout, tmp_path / "run.rrd")
    out = subprocess.run([_rerun(), "rrd", "print", str(path)], capture_output=True, text=True, timeout=120).stdout
    rows = {}
    for m in re.finditer(r"with (\d+) rows .* - (/model/\w+) - data columns: \[([^\]]*)\]", out):
        rows.setdefault(m.group(2), [0, set()])
        rows[m.group(2)][0] += int(m.group(1))
        rows[m.group(2)][1] |= set(m.group(3).split())
    n = len(rollout.time)
    assert rows["/model/segments"][0] == n and "LineStrips3D:strips" in rows["/model/segments"][1]
    assert rows["/model/muscles"][0] >= n and "LineStrips3D:colors" in rows["/model/muscles"][1]
    assert rows["/model/grf"][0] == n and "Arrows3D:vectors" in rows["/model/grf"][1]
    assert "/muscles/soleus_r/activation" in out  # the signals stay


def test_each_muscle_holds_its_four_signals(rollout, tmp_path):
    """muscles/<name>/{excitation, activation, fiber_length, force} for all 18 muscles, one row per
    sample, and a blueprint view per muscle (origin muscles/<name>) that shows the four together."""
    from app.rerun_log import write_rrd
    from reflexcore.names import MUSCLES

    path = write_rrd(rollout, tmp_path / "run.rrd")
    out = subprocess.run([_rerun(), "rrd", "print", str(path)], capture_output=True, text=True, timeout=120).stdout
    rows: dict[str, int] = {}
    for m in re.finditer(r"with (\d+) rows .* - (/muscles/[\w/]+) - data columns: \[([^\]]*)\]", out):
        rows[m.group(2)] = rows.get(m.group(2), 0) + int(m.group(1))
    signals = ("excitation", "activation", "fiber_length", "force")
    assert set(rows) == {f"/muscles/{m}/{s}" for m in MUSCLES for s in signals}
    assert set(rows.values()) == {len(rollout.time)}
    assert not re.search(r" - /(activation|excitation|fiber_length|force)/", out)  # the old layout is gone
    verbose = subprocess.run([_rerun(), "rrd", "print", "-vvv", str(path)], capture_output=True, text=True,
                             timeout=120).stdout
    origins = set(re.findall(r"\[TimeSeries\]\s*┆\s*\[(\w+)\]\s*┆\s*\[(/muscles/\w+)\]", verbose))
    assert origins == {(m, f"/muscles/{m}") for m in MUSCLES}


def test_muscle_colours_follow_activation(rollout):
    from app.ui.scene import activation_rgb

    c = activation_rgb(np.array([0.0, 0.5, 1.0]))
    assert tuple(c[0]) == (40, 80, 255) and tuple(c[2]) == (255, 30, 30) and c[1, 0] > c[0, 0]
