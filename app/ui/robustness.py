"""How hard a push the current gait survives: for a forward and a backward push of fixed duration on
one body at a set phase (the first right heel strike after PHASE_AFTER_S), the largest force after
which the model still has not fallen AFTER_S seconds later, found by bisection in a background
thread (a newer request abandons the running one).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

from .background import LatestJob
from .push import Push
from .sim import pushable_simulator, step_with_push
from .tuner_state import Snapshot

PHASE_AFTER_S = 2.0   # s: the push starts at the first right heel strike after this
AFTER_S = 5.0         # s simulated after the push's start: surviving means not falling within them
FORCE_MAX = 1000.0    # N: the bisection's upper bracket
TOLERANCE = 5.0       # N: the bracket's width at the end
DURATION = 0.1        # s
DIRECTIONS = (("forward", 0.0), ("backward", 180.0))


@dataclass
class Robustness:
    """Result so far: per direction the largest force survived (N) and the smallest that fell
    (None: not bracketed yet or nothing fell up to FORCE_MAX)."""
    body: str
    t_push: float | None = None
    survived: dict = dataclasses.field(default_factory=dict)
    fell: dict = dataclasses.field(default_factory=dict)
    runs: int = 0
    done: bool = False
    message: str = ""

    def text(self) -> str:
        if self.message:
            return self.message
        if self.t_push is None:
            return "*robustness: finding the push phase…*"
        parts = []
        for name, _ in DIRECTIONS:
            if name not in self.survived:
                parts.append(f"{name} *…*")
                continue
            lo, hi = self.survived[name], self.fell.get(name)
            if hi is None and self.done:
                parts.append(f"{name} ≥ {lo:.0f} N")
            else:
                parts.append(f"{name} {lo:.0f} N" + ("" if self.done else " *…*"))
        return (f"**Largest push survived** ({DURATION:g} s on the {self.body} at the heel strike t = "
                f"{self.t_push:.2f} s, upright {AFTER_S:g} s later): " + " · ".join(parts)
                + ("" if self.done else f" <small>({self.runs} runs)</small>"))


def push_phase(rollout) -> float | None:
    """The first right heel strike after PHASE_AFTER_S of a run that did not fall before it."""
    from reflexcore import gait

    g = gait.analyze(rollout.time, rollout.coords, rollout.grf, rollout.com, rollout.body_weight, rollout.fell)
    later = [t for t in g.heel_strikes_r if t >= PHASE_AFTER_S]
    return float(later[0]) if later else None


def largest_push(snap: Snapshot, body: str, direction: float, t_push: float, cancelled: Callable[[], bool],
                 on_step: Callable[[float, float | None], None] | None = None, *, sim=None) -> tuple[float, float | None]:
    """(largest force survived, smallest that fell or None) by bisection on [0, FORCE_MAX] N."""
    sim, xfrc = sim if sim is not None else pushable_simulator(snap.physics, snap.timestep)

    def survives(force: float) -> bool | None:
        push = Push(body, force, direction, t_push, DURATION)
        sim.reset(snap.params, snap.coords, snap.velocities, t_end=t_push + AFTER_S, record_dt=None)
        xfrc[...] = 0.0
        while step_with_push(sim, xfrc, push, 500):
            if cancelled():
                return None
        return not bool(sim.result().fell[0])

    lo, hi = 0.0, None
    top = survives(FORCE_MAX)
    if top is None:
        return lo, hi
    if top:
        return FORCE_MAX, None
    hi = FORCE_MAX
    while hi - lo > TOLERANCE:
        mid = 0.5 * (lo + hi)
        ok = survives(mid)
        if ok is None:
            break
        lo, hi = (mid, hi) if ok else (lo, mid)
        if on_step is not None:
            on_step(lo, hi)
    return lo, hi


class RobustnessProbe:
    """Runs the bisections for the latest request on its own thread; on_update(Robustness) after
    every run (from that thread)."""

    def __init__(self, on_update: Callable[[int, Robustness], None]):
        self.on_update = on_update
        self._sims: dict = {}
        self._worker = LatestJob("reflexgait-robustness")

    def request(self, generation: int, snap: Snapshot, rollout, body: str) -> None:
        self._worker.request(
            lambda superseded: self._run(generation, snap, rollout, body, superseded),
            lambda e: self.on_update(generation, Robustness(body, message=f"robustness failed: {type(e).__name__}: {e}")))

    def cancel(self) -> None:
        """Abandon the running bisection (the settings it was for have changed)."""
        self._worker.cancel()

    def stop(self) -> None:
        self._worker.stop()

    def _run(self, gen: int, snap: Snapshot, rollout, body: str, superseded: Callable[[], bool]) -> None:
        res = Robustness(body)
        t = push_phase(rollout)
        if t is None or (rollout.fell and float(rollout.t_sim) < t + AFTER_S):
            res.message = "*robustness: the run has no heel strike after 2 s to push at (or falls by itself)*"
            res.done = True
            self.on_update(gen, res)
            return
        res.t_push = t
        key = (snap.physics, snap.timestep)
        if key not in self._sims:
            self._sims[key] = pushable_simulator(*key)
        sim = self._sims[key]
        for name, direction in DIRECTIONS:
            def step(lo, hi, name=name):
                res.survived[name], res.fell[name] = lo, hi
                res.runs += 1
                self.on_update(gen, res)
            lo, hi = largest_push(snap, body, direction, t, superseded, step, sim=sim)
            if superseded():
                return
            res.survived[name], res.fell[name] = lo, hi
        res.done = True
        self.on_update(gen, res)
