"""A push on the model from the page: a constant force on the pelvis or torso for a while, and what
the gait did afterwards (fell, or recovered and after how many strides).

The force acts at the body's centre of mass in the sagittal plane (MuJoCo's xfrc_applied, world
frame): direction 0 deg pushes forward (+x), 90 deg up, 180 deg backward, -90 deg down.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

from .validation import InputError, check_choice, check_number

BODIES = ("pelvis", "torso")
FORCE_MAX = 3000.0     # N
DURATION_RANGE = (0.001, 2.0)  # s
RECOVERY_TOL = 0.05    # a stride counts as recovered within 5 % of the pre-push mean stride duration


@dataclass(frozen=True)
class Push:
    body: str = "torso"
    force: float = 200.0     # N
    direction: float = 0.0   # deg, see module docstring
    start: float = 2.0       # s
    duration: float = 0.2    # s

    @property
    def end(self) -> float:
        return self.start + self.duration

    def vector(self) -> tuple[float, float, float]:
        """(fx, fy, fz) N in the world frame."""
        a = math.radians(self.direction)
        return (self.force * math.cos(a), 0.0, self.force * math.sin(a))

    def text(self) -> str:
        return (f"{self.force:g} N on the {self.body} at {self.direction:g} deg, t = {self.start:g} to "
                f"{self.end:g} s")


def check_push(body: Any, force: Any, direction: Any, start: Any, duration: Any, t_max: float) -> Push:
    """A Push from browser values (t_max: the run's length, s); InputError naming the field."""
    b = check_choice(body, BODIES, "push body")
    f = check_number(force, 0.0, FORCE_MAX, "push force", "N")
    d = check_number(direction, -180.0, 180.0, "push direction", "deg")
    dur = check_number(duration, DURATION_RANGE[0], DURATION_RANGE[1], "push duration", "s")
    s = check_number(start, 0.0, t_max, "push start", "s")
    if s >= t_max:
        raise InputError(f"push start = {s:g} s must be before the run's end ({t_max:g} s)")
    return Push(b, f, d, s, dur)


def recovery(push: Push, heel_strikes: Sequence[float], status: str, t_end: float,
             tol: float = RECOVERY_TOL) -> dict:
    """What the gait did after `push`: fell (and how long after the push's start), or survived with
    `strides_after` strides completed after the push, recovered after `recovery_strides` of them
    (the first stride from which every stride lasts within tol of the mean before the push; None if
    that never happens or there was no stride before the push to compare with)."""
    if status in ("fell", "diverged"):
        return dict(fell=True, t_fall=t_end, after_push_s=t_end - push.start, strides_after=None,
                    recovery_strides=None)
    hs = [float(t) for t in heel_strikes]
    before = [b - a for a, b in zip(hs, hs[1:]) if b <= push.start]
    after_strikes = [t for t in hs if t >= push.end]
    after = [b - a for a, b in zip(after_strikes, after_strikes[1:])]
    rec = None
    if before and after:
        ref = sum(before[-3:]) / len(before[-3:])
        for k in range(len(after)):
            if all(abs(d - ref) <= tol * ref for d in after[k:]):
                rec = k + 1
                break
    return dict(fell=False, t_fall=None, after_push_s=None, strides_after=len(after), recovery_strides=rec)


def recovery_text(push: Push, r: dict) -> str:
    if r["fell"]:
        return f"Falls at t = {r['t_fall']:.2f} s, {r['after_push_s']:.2f} s after the push started."
    n = r["strides_after"]
    if r["recovery_strides"] is None:
        return f"Survives the push: {n} strides after it, stride time not back within 5 % of before."
    return (f"Recovers: stride time back within 5 % of before after {r['recovery_strides']} "
            f"stride{'s' if r['recovery_strides'] != 1 else ''} ({n} strides after the push).")
