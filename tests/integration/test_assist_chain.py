"""tools/assist_chain.py: rungs that need no search, the state file, bad input, and a bit-for-bit replay."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from reflexcore.preset import load_preset, save_preset

TOOL = [sys.executable, str(Path(__file__).resolve().parents[2] / "tools" / "assist_chain.py")]


def assisted(name: str, b: float, path: Path, **changes) -> Path:
    p = load_preset(name)
    save_preset(dataclasses.replace(p, name="assisted", physics=dataclasses.replace(p.physics, pitch_assist=b),
                                    **changes), path)
    return path


def test_rungs_the_gait_already_survives_need_no_search_and_the_result_is_unassisted(tmp_path):
    """walk_fwd lasts 1 s at every assist: 4 -> 2 -> 1 -> 0 (below the floor) without a try; final.toml is the
    same walker on the paper's physics with the (empty) lineage; another chain in the folder is refused."""
    start = assisted("walk_fwd", 4.0, tmp_path / "a.toml")
    cmd = TOOL + [str(start), str(tmp_path / "w"), "--factor", "0.5", "--duration", "1"]
    r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    assert [line.split(":")[0] for line in r.stdout.splitlines()[:3]] == ["assist 4 -> 2", "assist 2 -> 1",
                                                                          "assist 1 -> 0"]
    final = load_preset(tmp_path / "w" / "final.toml")
    assert final.physics == load_preset("walk_fwd").physics and np.array_equal(final.params, load_preset("walk_fwd").params)
    assert final.meta["assist_chain"]["steps"] == []
    assert json.loads((tmp_path / "w" / "chain.json").read_text())["assist"] == 0
    for bad, msg in ((["--duration", "2"], "another chain (other settings or start)"),
                     (["--factor", "1.5"], "factor = 1.5 out of range [0.05, 0.99]")):
        r = subprocess.run(cmd[:4] + ["--factor", "0.5", "--duration", "1"] + bad, capture_output=True, text=True)
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = subprocess.run(TOOL + ["walk_fwd", str(tmp_path / "x")], capture_output=True, text=True)
    assert r.returncode == 2 and "has no pitch assist" in r.stderr and "Traceback" not in r.stderr


def test_a_replay_reproduces_the_lineage_bit_for_bit(tmp_path):
    """Two recorded tries (assist 30, then 0) replayed from the start: the second replay gives the first's
    parameters exactly, and a file whose parameters are not the lineage's is told apart (exit 1)."""
    start = assisted("hop_fwd", 50.0, tmp_path / "start.toml")
    steps = [{"pitch_assist": b, "seed": s, "sigma": 0.05, "popsize": 4, "duration": 0.5, "generations": 2}
             for b, s in ((30.0, 5), (0.0, 6))]
    chain = {"start": str(start), "steps": steps}
    wrong = assisted("hop_fwd", 0.0, tmp_path / "wrong.toml", meta={"assist_chain": chain})
    r1 = subprocess.run(TOOL + ["--replay", str(wrong), str(tmp_path / "r1")], capture_output=True, text=True)
    assert r1.returncode == 1 and "the replay differs from the file" in r1.stdout, r1.stderr
    first = load_preset(tmp_path / "r1" / "replay00.toml")
    assert first.physics.pitch_assist == 30.0 and first.meta["optimize"]["generations"] == 2
    got = load_preset(tmp_path / "r1" / "replay01.toml")
    assert got.physics.pitch_assist == 0.0 and not np.array_equal(got.params, load_preset("hop_fwd").params)
    right = assisted("hop_fwd", 0.0, tmp_path / "right.toml", params=got.params, meta={"assist_chain": chain})
    r2 = subprocess.run(TOOL + ["--replay", str(right), str(tmp_path / "r2")], capture_output=True, text=True)
    assert r2.returncode == 0 and "the replay gives the file's parameters" in r2.stdout, r2.stderr
    r3 = subprocess.run(TOOL + ["--replay", str(right), str(tmp_path / "r2")], capture_output=True, text=True)
    assert r3.returncode == 2 and "is not empty" in r3.stderr


def test_adapt_deepens_the_cut_after_each_rung_passed_at_once(tmp_path):
    """--adapt: rungs passed without a try square the cut (0.9, 0.81, 0.6561, then at most x 0.5), so
    8 N m s/rad reaches 0 in five rungs instead of twenty."""
    start = assisted("walk_fwd", 8.0, tmp_path / "a.toml")
    r = subprocess.run(TOOL + [str(start), str(tmp_path / "w"), "--factor", "0.9", "--duration", "1", "--adapt"],
                       capture_output=True, text=True, check=True)
    rungs = [line.split(":")[0] for line in r.stdout.splitlines() if line.startswith("assist ") and "->" in line]
    assert rungs == ["assist 8 -> 7.2", "assist 7.2 -> 5.832", "assist 5.832 -> 3.82638", "assist 3.82638 -> 1.91319",
                     "assist 1.91319 -> 0"]
