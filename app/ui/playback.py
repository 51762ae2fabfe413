"""The playback clock over a recorded run (simulated seconds), and lookup of record samples."""
from __future__ import annotations

from typing import Any

import numpy as np

from .validation import check_speed

TRANSPORT = ("Play", "Pause", "Back", "Step", "Reset")  # the playback buttons

class Playback:
    """Where playback of the recorded run is (simulated s), whether it plays, and how fast.

    The record grows while the simulation runs; `advance` never passes its end: it waits there while
    the run is still going and stops with a message when the run has ended (done, fell, diverged).
    """

    def __init__(self, record_dt: float = 0.01):
        self.record_dt = record_dt
        self.t = 0.0
        self.playing = False
        self.speed = 1.0
        self.message = ""
        self.waiting = False

    def set_speed(self, value: Any) -> float:
        self.speed = check_speed(value)
        return self.speed

    def play(self) -> None:
        self.playing = True
        self.message = ""

    def pause(self) -> None:
        self.playing = False
        self.waiting = False

    def reset(self) -> None:
        """Back to t = 0, paused."""
        self.t = 0.0
        self.playing = False
        self.waiting = False
        self.message = ""

    def restart(self) -> None:
        """A new simulation started: back to t = 0, keep playing if it was."""
        self.t = 0.0
        self.message = ""
        self.waiting = False

    def step(self, avail_end: float) -> None:
        """Pause and move one record sample forward (not past the record's end)."""
        self.playing = False
        self.t = min(self.t + self.record_dt, max(avail_end, 0.0))

    def step_back(self) -> None:
        """Pause and move one record sample back (not before 0)."""
        self.playing = False
        self.waiting = False
        self.t = max(0.0, self.t - self.record_dt)

    def seek(self, t: float, avail_end: float) -> float:
        """Pause at time t (s), limited to the recorded part [0, avail_end]; returns the time set."""
        self.playing = False
        self.waiting = False
        self.message = ""
        self.t = min(max(0.0, float(t)), max(avail_end, 0.0))
        return self.t

    def advance(self, wall_dt: float, avail_end: float | None, ended: bool, end_text: str = "") -> bool:
        """Move the clock by speed * wall_dt; returns True if it stopped at the end of an ended run.

        avail_end: last recorded time (None: nothing recorded yet); ended: the run is over, so the
        record will not grow; end_text: the message shown when stopping there."""
        if not self.playing:
            return False
        if avail_end is None:
            self.waiting = True
            return False
        t = self.t + self.speed * max(0.0, wall_dt)
        if t >= avail_end - 1e-9:
            self.t = avail_end
            if ended:
                self.playing = False
                self.waiting = False
                self.message = end_text
                return True
            self.waiting = True
            return False
        self.waiting = False
        self.t = t
        return False


def end_text(status: str, t_end: float) -> str:
    """Message shown when playback stops at the end of a run."""
    if status == "fell":
        return f"Fell at t = {t_end:.2f} s: playback stopped."
    if status == "diverged":
        return f"Simulation diverged at t = {t_end:.2f} s: playback stopped."
    return f"Reached the end of the run (t = {t_end:.2f} s)."


def sample_index(time: np.ndarray, t: float) -> tuple[int, int, float]:
    """(i, j, w): the record samples around t and the weight of j, for linear interpolation."""
    n = len(time)
    if n == 0:
        raise ValueError("empty record")
    if n == 1 or t <= time[0]:
        return 0, 0, 0.0
    if t >= time[-1]:
        return n - 1, n - 1, 0.0
    j = int(np.searchsorted(time, t, side="right"))
    i = j - 1
    dt = time[j] - time[i]
    return i, j, float((t - time[i]) / dt) if dt > 0 else 0.0
