"""The settings options and checkpoint file of a resumable search tool (tools/tune_survival.py, tools/speed_creep.py).

The checkpoint is one atomic JSON document beside the tool's output. A resume is refused, with a one-line
reason, when it was written by another tool, with other settings, from another start or under another MuJoCo
build: continuing such a run would not be the run its command line names.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np

from reflexcore.atomic import atomic_write


class CheckpointError(ValueError):
    """A checkpoint that must not be resumed; the message is one line."""


def add_settings_options(ap: argparse.ArgumentParser, cls) -> None:
    """One --field-name option per field of the settings dataclass cls, defaulting to its default (a bool
    field is a flag)."""
    d = cls()
    for f in dataclasses.fields(cls):
        v = getattr(d, f.name)
        if isinstance(v, bool):
            ap.add_argument("--" + f.name.replace("_", "-"), action="store_true")
        else:
            ap.add_argument("--" + f.name.replace("_", "-"), type=type(v), default=v)


def settings_from(args: argparse.Namespace, cls):
    """The settings dataclass cls from the parsed options (its own checks raise ValueError)."""
    return cls(**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls)})


def read_checkpoint(path: Path, fmt: str, settings: dict, start: np.ndarray) -> dict | None:
    """The checkpoint's document, or None where there is none; CheckpointError where it must not be resumed."""
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise CheckpointError(f"{path}: unreadable checkpoint ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise CheckpointError(f"{path}: not a checkpoint of this tool")
    if doc.get("settings") != settings or doc.get("start") != start.tolist():
        raise CheckpointError(f"{path}: made with other settings or another start; use another OUT")
    if doc.get("mujoco") != mujoco.__version__:
        raise CheckpointError(f"{path}: made under MuJoCo {doc.get('mujoco')}, this is {mujoco.__version__}")
    return doc


def write_checkpoint(path: Path, fmt: str, settings: dict, start: np.ndarray, **state) -> None:
    """Write the checkpoint atomically: the tool's format, settings, start and MuJoCo build, and its state."""
    atomic_write(path, json.dumps({"format": fmt, "settings": settings, "start": start.tolist(),
                                   "mujoco": mujoco.__version__, **state}))
