"""Does the current gait last at other time steps? The run repeated at the step sweep's steps (1 ms down to
0.5 ms, reflexcore.step_size) in a background thread: a gait of the physics lasts at every one; a
trajectory fitted to the 1 ms step falls at some (docs/results.md, "Time steps")."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from reflexcore import gait
from reflexcore.simulator import BatchSimulator
from reflexcore.step_size import sweep_steps

from .background import LatestJob
from .tuner_state import Snapshot

N_STEPS = 11    # 1, 0.95, ..., 0.5 ms
CHUNK = 2000    # steps between checks for a newer request


@dataclass
class StepCheck:
    """Result so far of a check at n time steps: per step run (s) its time lasted (s), whether it fell and its
    velocity over whole strides (m/s, nan without one); done once all n have run (or it failed: message)."""
    t_end: float
    n: int = N_STEPS
    steps: list = field(default_factory=list)
    t_sim: list = field(default_factory=list)
    fell: list = field(default_factory=list)
    velocity: list = field(default_factory=list)
    message: str = ""

    @property
    def done(self) -> bool:
        return bool(self.message) or len(self.steps) == self.n

    def text(self) -> str:
        if self.message:
            return self.message
        k, falls = len(self.steps), [(dt, t) for dt, t, f in zip(self.steps, self.t_sim, self.fell) if f]
        head = (f"**Time steps** (the run's {self.t_end:g} s at each of {self.n} from 1 ms down to 0.5 ms): "
                f"lasts at {k - len(falls)} of {k}")
        tail = "; falls at " + ", ".join(f"{dt * 1e3:.3g} ms ({t:.1f} s)" for dt, t in falls) if falls else ""
        verdict = ""
        if self.done:
            verdict = (" — a gait at every step" if not falls else
                       " — a trajectory of some steps, not a gait of the physics")
        return head + tail + verdict + ("" if self.done else f" <small>({k} of {self.n} run)</small>")


def run_at(snap: Snapshot, t_end: float, dt: float, superseded: Callable[[], bool]):
    """(t_sim s, fell, velocity m/s) of the snapshot's run at time step dt, or None once superseded."""
    sim = BatchSimulator(1, timestep=dt, nthread=1, physics=snap.physics)
    sim.reset(snap.params, snap.coords, snap.velocities, t_end=t_end)
    while sim.step(CHUNK):
        if superseded():
            return None
    r = sim.rollout(0)
    g = gait.analyze(r.time, r.coords, r.grf, r.com, r.body_weight, r.fell)
    return float(r.t_sim), bool(r.fell), float(g.mean_velocity)


def check_steps(snap: Snapshot, t_end: float, superseded: Callable[[], bool],
                on_update: Callable[[StepCheck], None], n: int = N_STEPS) -> StepCheck | None:
    """Run the snapshot at n steps from 1 ms down to 0.5 ms, on_update after each; None once superseded."""
    res = StepCheck(t_end, n)
    for dt in sweep_steps(n):
        out = run_at(snap, t_end, float(dt), superseded)
        if out is None:
            return None
        res.steps.append(float(dt))
        res.t_sim.append(out[0])
        res.fell.append(out[1])
        res.velocity.append(out[2])
        on_update(res)
    return res


class StepCheckProbe:
    """check_steps for the latest request on its own thread; on_update(generation, StepCheck) from it."""

    def __init__(self, on_update: Callable[[int, StepCheck], None]):
        self.on_update = on_update
        self._worker = LatestJob("reflexgait-step-check")

    def request(self, generation: int, snap: Snapshot, t_end: float) -> None:
        self._worker.request(
            lambda superseded: check_steps(snap, t_end, superseded, lambda res: self.on_update(generation, res)),
            lambda e: self.on_update(generation, StepCheck(t_end, message=f"time-step check failed: {type(e).__name__}: {e}")))

    def cancel(self) -> None:
        self._worker.cancel()

    def stop(self) -> None:
        self._worker.stop()
