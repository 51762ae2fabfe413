"""Validation of every value a browser sends: each check returns the accepted value or raises
InputError (a ValueError) with a one-line message naming the field and the allowed range."""
from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np

from reflexcore import pathway
from reflexcore.names import COORDS, TRANSLATIONAL
from reflexcore.pathway import PARAM_INDEX, fmt_number, short_list, short_repr
from reflexcore.preset import ANGULAR_VELOCITY_MAX, LINEAR_VELOCITY_MAX, POSITION_RANGE

SPEED_RANGE = (0.1, 4.0)  # playback speed (x real time)
MAX_PRESET_BYTES = 1_000_000  # an uploaded preset larger than this is refused unread


class InputError(ValueError):
    """A value from the browser was refused; str(e) says why (shown as a notification)."""


# --- validation of single values ----------------------------------------------------------------

def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def check_vector3(value: Any, what: str, *, nonzero: bool = False, limit: float = 1e6) -> np.ndarray:
    """Three finite numbers within +-limit (a click ray's origin or direction); nonzero: not all 0."""
    if not isinstance(value, (tuple, list)) or len(value) != 3 or not all(_is_number(v) for v in value):
        raise InputError(f"{what} = {short_repr(value)} is not three numbers")
    a = np.array(value, float)
    if not np.all(np.isfinite(a)) or np.any(np.abs(a) > limit):
        raise InputError(f"{what} = {short_repr(value)}: each number must be finite and within +-{limit:g}")
    if nonzero and not np.any(a):
        raise InputError(f"{what} must not be zero")
    return a


def check_click(origin: Any, direction: Any, instance: Any) -> tuple[np.ndarray, np.ndarray, int | None]:
    """A 3D-scene click as a browser sends it: (ray origin, ray direction (nonzero), instance index
    (None or a whole number in [0, 1e6))), else InputError."""
    o = check_vector3(origin, "click ray origin")
    d = check_vector3(direction, "click ray direction", nonzero=True)
    if instance is not None and (not isinstance(instance, int) or isinstance(instance, bool)
                                 or not 0 <= instance < 1_000_000):
        raise InputError(f"click instance index {short_repr(instance)} is not a whole number in [0, 1e6)")
    return o, d, instance


def check_number(value: Any, lo: float, hi: float, what: str, unit: str = "", *,
                 lo_open: bool = False) -> float:
    """float(value) if it is a finite number in [lo, hi] ((lo, hi] with lo_open), else InputError."""
    if not _is_number(value):
        raise InputError(f"{what} = {short_repr(value)} is not a number")
    try:
        v = float(value)
    except OverflowError:
        v = math.inf if value > 0 else -math.inf
    if not math.isfinite(v):
        raise InputError(f"{what} = {v!r} is not finite")
    u = f" {unit}" if unit else ""
    if v > hi or v < lo or (lo_open and v == lo):
        br = "(" if lo_open else "["
        raise InputError(f"{what} = {fmt_number(v)} out of range {br}{fmt_number(lo)}, {fmt_number(hi)}]{u}")
    return v


def check_int(value: Any, lo: int, hi: int, what: str) -> int:
    """int(value) if it is an integral number in [lo, hi] (2.0 is accepted, 2.5 is not), else InputError."""
    v = check_number(value, lo, hi, what)
    if not float(v).is_integer():
        raise InputError(f"{what} = {fmt_number(v)} is not a whole number")
    return int(v)


def check_choice(value: Any, choices: Iterable[str], what: str) -> str:
    """value if it is one of `choices` (strings), else InputError listing them."""
    choices = list(choices)
    if not isinstance(value, str) or value not in choices:
        raise InputError(f"{what} = {short_repr(value)} is not one of: {short_list(choices)}")
    return value


def check_param(name: Any, value: Any) -> float:
    """A reflex parameter value within its bounds and sign (pathway.PARAMS), else InputError."""
    if not isinstance(name, str) or name not in PARAM_INDEX:
        raise InputError(f"unknown parameter {short_repr(name)}")
    check_number(value, -math.inf, math.inf, name)  # type and finiteness, with a short message
    msg = pathway.range_message(name, value)
    if msg:
        raise InputError(msg)
    return float(value)


def position_range(coord: str) -> tuple[float, float, str]:
    """(lower, upper, unit) of an initial position: deg, or m for pelvis_tx/ty (as preset files)."""
    return POSITION_RANGE[coord]


def velocity_range(coord: str) -> tuple[float, float, str]:
    """(lower, upper, unit) of an initial velocity: deg/s, or m/s for pelvis_tx/ty (as preset files)."""
    if coord in TRANSLATIONAL:
        return -LINEAR_VELOCITY_MAX, LINEAR_VELOCITY_MAX, "m/s"
    return -ANGULAR_VELOCITY_MAX, ANGULAR_VELOCITY_MAX, "deg/s"


def check_position(coord: Any, value: Any) -> float:
    if not isinstance(coord, str) or coord not in COORDS:
        raise InputError(f"unknown coordinate {short_repr(coord)}")
    lo, hi, unit = position_range(coord)
    return check_number(value, lo, hi, f"initial {coord}", unit)


def check_velocity(coord: Any, value: Any) -> float:
    if not isinstance(coord, str) or coord not in COORDS:
        raise InputError(f"unknown coordinate {short_repr(coord)}")
    lo, hi, unit = velocity_range(coord)
    return check_number(value, lo, hi, f"initial velocity {coord}", unit)


def check_speed(value: Any) -> float:
    return check_number(value, SPEED_RANGE[0], SPEED_RANGE[1], "playback speed", "x")
