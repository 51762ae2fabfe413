"""Locate the bundled models/ and presets/ folders, from a clone or an installed wheel."""
from __future__ import annotations

import sys
from pathlib import Path

_REPO_ROOT = Path(__file__).resolve().parent.parent


def _data_dir(kind: str) -> Path:
    """Return the folder `kind` ('models' or 'presets'): the clone's first, else <prefix>/share/reflexgait/."""
    candidates = [_REPO_ROOT / kind, Path(sys.prefix) / "share" / "reflexgait" / kind]
    for c in candidates:
        if c.is_dir():
            return c
    raise FileNotFoundError(f"reflexgait data folder '{kind}' not found in: " + ", ".join(map(str, candidates)))


def models_dir() -> Path:
    return _data_dir("models")


def presets_dir() -> Path:
    return _data_dir("presets")


def model_path() -> Path:
    """The H0918v3 MJCF file."""
    return models_dir() / "h0918v3.xml"
