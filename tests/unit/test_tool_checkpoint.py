"""app.tool_checkpoint: what a resumable tool refuses to resume, and a checkpoint that reads back as written."""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from app.tool_checkpoint import CheckpointError, add_settings_options, read_checkpoint, settings_from, write_checkpoint

START = np.array([0.1, -0.2, 0.3])


@dataclass(frozen=True)
class _Settings:
    step: float = 0.5
    count: int = 3
    flag: bool = False


def test_a_written_checkpoint_reads_back_and_none_is_none(tmp_path):
    path = tmp_path / "out.toml.ckpt.json"
    assert read_checkpoint(path, "fmt-1", {"a": 1}, START) is None
    write_checkpoint(path, "fmt-1", {"a": 1}, START, step=4, x=[1.0, 2.0])
    doc = read_checkpoint(path, "fmt-1", {"a": 1}, START)
    assert doc["step"] == 4 and doc["x"] == [1.0, 2.0] and doc["mujoco"] == mujoco.__version__
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # the atomic write left no temporary file


@pytest.mark.parametrize("change, message", [
    (lambda d: "{not json", "unreadable checkpoint"),
    (lambda d: json.dumps([1, 2]), "not a checkpoint of this tool"),
    (lambda d: json.dumps({**d, "format": "other-1"}), "not a checkpoint of this tool"),
    (lambda d: json.dumps({**d, "settings": {"a": 2}}), "other settings or another start"),
    (lambda d: json.dumps({**d, "start": [0.1, -0.2, 0.4]}), "other settings or another start"),
    (lambda d: json.dumps({**d, "mujoco": "3.1.0"}), "made under MuJoCo 3.1.0"),
])
def test_a_checkpoint_of_another_run_is_refused_in_one_line(tmp_path, change, message):
    path = tmp_path / "out.toml.ckpt.json"
    write_checkpoint(path, "fmt-1", {"a": 1}, START, step=1)
    path.write_text(change(json.loads(path.read_text())))
    with pytest.raises(CheckpointError, match=message) as e:
        read_checkpoint(path, "fmt-1", {"a": 1}, START)
    assert "\n" not in str(e.value)


def test_settings_options_follow_the_dataclass():
    ap = argparse.ArgumentParser()
    add_settings_options(ap, _Settings)
    assert settings_from(ap.parse_args([]), _Settings) == _Settings()
    assert settings_from(ap.parse_args(["--step", "0.25", "--count", "7", "--flag"]), _Settings) == _Settings(0.25, 7, True)
    with pytest.raises(SystemExit):
        ap.parse_args(["--count", "1.5"])
