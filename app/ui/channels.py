"""Every signal of a record that the page can plot: per muscle its excitation, activation, fibre
length and force; per joint its angle and velocity; ground reaction forces; the centre of mass.

A channel is (signal, which): e.g. ("activation", "SOL") gives the right and left soleus, so that
both legs of one muscle or joint are always drawn together (right solid, left in another colour).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from reflexcore.names import COORDS, MUSCLE_BASES, MUSCLES
from reflexcore.pathway import KEY_OF_BASE

from .validation import check_choice

MUSCLE_SIGNALS = {  # signal -> (Rollout field, unit)
    "excitation": ("excitation", ""),
    "activation": ("activation", ""),
    "fibre length": ("fiber_length", "L/l_opt"),
    "force": ("force", "F/F_max"),
}
JOINTS = ("hip_flexion", "knee_angle", "ankle_angle")
SIGNALS = (*MUSCLE_SIGNALS, "joint angle", "joint velocity", "ground reaction force", "centre of mass")
MUSCLE_KEYS = tuple(KEY_OF_BASE[b] for b in MUSCLE_BASES)
GRF_PARTS = ("vertical", "fore-aft")
COM_PARTS = ("height", "forward")
SIDES = (("r", "right"), ("l", "left"))


def choices(signal: str) -> tuple[str, ...]:
    """The `which` options of a signal."""
    if signal in MUSCLE_SIGNALS:
        return MUSCLE_KEYS
    if signal in ("joint angle", "joint velocity"):
        return tuple(j.split("_")[0] for j in JOINTS)
    if signal == "ground reaction force":
        return GRF_PARTS
    return COM_PARTS


def check_channel(signal: Any, which: Any) -> tuple[str, str]:
    s = check_choice(signal, SIGNALS, "signal")
    return s, check_choice(which, choices(s), f"{s} channel")


def unit(signal: str) -> str:
    if signal in MUSCLE_SIGNALS:
        return MUSCLE_SIGNALS[signal][1]
    return {"joint angle": "deg", "joint velocity": "deg/s", "ground reaction force": "BW",
            "centre of mass": "m"}[signal]


def series(rollout, signal: str, which: str, idx: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """[(label, values at record samples idx)]: right then left for per-leg channels."""
    signal, which = check_channel(signal, which)
    if signal in MUSCLE_SIGNALS:
        arr = getattr(rollout, MUSCLE_SIGNALS[signal][0])
        base = MUSCLE_BASES[MUSCLE_KEYS.index(which)]
        return [(f"{which} {name}", arr[idx, MUSCLES.index(f"{base}_{s}")]) for s, name in SIDES]
    if signal in ("joint angle", "joint velocity"):
        joint = JOINTS[choices(signal).index(which)]
        arr = rollout.coords if signal == "joint angle" else rollout.velocities
        return [(f"{which} {name}", np.degrees(arr[idx, COORDS.index(f"{joint}_{s}")])) for s, name in SIDES]
    if signal == "ground reaction force":
        k = 1 if which == "vertical" else 0
        return [(f"GRF {which} {name}", rollout.grf[idx, leg, k] / rollout.body_weight)
                for leg, (_, name) in enumerate(SIDES)]
    k = 1 if which == "height" else 0
    return [(f"COM {which}", rollout.com[idx, k])]
