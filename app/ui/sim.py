"""Headless simulation for the tuner: one background thread recomputes the run after every change.

Per request (latest wins, older ones are abandoned mid-run): a preview of the first
PREVIEW_HORIZON s scored with t_max = horizon (published as soon as it is done: the instant feedback),
then the full run to the objective's t_max (published in pieces while it runs, then final). Playback
reads these records, so play/pause/step/speed never simulate.
"""
from __future__ import annotations

import dataclasses
import time
import traceback
from dataclasses import dataclass
from typing import Callable

from .background import LatestJob
from .push import recovery
from .run_summary import RunSummary, summarise
from .tuner_state import Snapshot

RECORD_DT = 0.01  # s between recorded samples (playback interpolates between them)
PREVIEW_HORIZON = 10.0  # s: simulated seconds summarised right after a change


@dataclass
class SimUpdate:
    """One publication of the runner. phase: 'preview' (first horizon s, summary), 'partial'
    (full run so far), 'final' (full run, summary) or 'error' (message)."""
    generation: int
    phase: str
    rollout: object | None = None     # reflexcore.simulator.Rollout
    summary: RunSummary | None = None
    wall_s: float = 0.0               # s from the request to this publication
    message: str = ""


def with_push_result(summary: RunSummary, rollout, push) -> RunSummary:
    """The summary with what the gait did after `push` (None: unchanged)."""
    if push is None:
        return summary
    from reflexcore import gait

    g = gait.analyze(rollout.time, rollout.coords, rollout.grf, rollout.com, rollout.body_weight, rollout.fell)
    return dataclasses.replace(summary, push_result=recovery(push, g.heel_strikes_r, rollout.status,
                                                            float(rollout.t_sim)))


class SimRunner:
    """Background simulation of the latest Snapshot; results go to on_update(SimUpdate) (runner thread)."""

    def __init__(self, on_update: Callable[[SimUpdate], None], *, preview_horizon: float = PREVIEW_HORIZON,
                 record_dt: float = RECORD_DT, debounce_s: float = 0.06, chunk: int = 200,
                 partial_every_s: float = 2.0):
        self.on_update = on_update
        self.preview_horizon = preview_horizon
        self.record_dt = record_dt
        self.chunk = chunk
        self.partial_every_s = partial_every_s
        self._sim = None
        self._xfrc = None
        self.warm = False  # a run has finished in this process (the kernel is compiled)
        self._worker = LatestJob("reflexgait-sim", debounce_s=debounce_s)

    # -- API --
    def request(self, snap: Snapshot) -> None:
        """Simulate `snap` (replaces any pending or running request)."""
        t_req = time.perf_counter()
        self._worker.request(lambda superseded: self._run(snap, t_req, superseded),
                             lambda e: self._failed(snap, t_req, e))

    def idle(self) -> bool:
        return self._worker.idle()

    def stop(self) -> None:
        self._worker.stop()

    # -- worker --
    def _failed(self, snap: Snapshot, t_req: float, e: Exception) -> None:
        traceback.print_exception(e)
        self._publish(SimUpdate(snap.generation, "error", message=f"simulation failed: {e}",
                                wall_s=time.perf_counter() - t_req))

    def _publish(self, upd: SimUpdate) -> None:
        try:
            self.on_update(upd)
        except Exception:  # noqa: BLE001
            traceback.print_exc()

    def _simulator(self, physics, timestep: float):
        if self._sim is None or self._sim.physics != physics or self._sim.dt != timestep:
            self._sim, self._xfrc = pushable_simulator(physics, timestep)
        return self._sim

    def _reset(self, sim, snap: Snapshot, t_end: float) -> None:
        sim.reset(snap.params, snap.coords, snap.velocities, t_end=t_end, record_dt=self.record_dt)
        self._xfrc[...] = 0.0

    def _advance(self, sim, push) -> int:
        return step_with_push(sim, self._xfrc, push, self.chunk)


    def _run(self, snap: Snapshot, t_req: float, superseded: Callable[[], bool]) -> None:
        sim = self._simulator(snap.physics, snap.timestep)
        obj = snap.objective
        horizon = min(self.preview_horizon, obj.t_max)
        # Preview: the first `horizon` s, scored as if t_max were the horizon.
        self._reset(sim, snap, horizon)
        while self._advance(sim, snap.push):
            if superseded():
                return
        ro = sim.rollout(0)
        self.warm = True
        pre_obj = dataclasses.replace(obj, t_max=horizon)
        summary = summarise(ro, pre_obj, horizon)
        if horizon >= obj.t_max:
            summary = with_push_result(summary, ro, snap.push)
            self._publish(SimUpdate(snap.generation, "preview", ro, summary, time.perf_counter() - t_req))
            self._publish(SimUpdate(snap.generation, "final", ro, summary, time.perf_counter() - t_req))
            return
        self._publish(SimUpdate(snap.generation, "preview", ro, summary, time.perf_counter() - t_req))
        # Full run (deterministic: its first `horizon` s repeat the preview exactly).
        self._reset(sim, snap, obj.t_max)
        dt = sim.dt
        next_partial = horizon
        while self._advance(sim, snap.push):
            if superseded():
                return
            t = float(sim.kstep[0]) * dt
            if t >= next_partial + self.partial_every_s:
                next_partial = t
                self._publish(SimUpdate(snap.generation, "partial", sim.rollout(0), None,
                                        time.perf_counter() - t_req))
        ro = sim.rollout(0)
        summary = with_push_result(summarise(ro, obj, obj.t_max), ro, snap.push)
        self._publish(SimUpdate(snap.generation, "final", ro, summary, time.perf_counter() - t_req))


def pushable_simulator(physics, timestep: float | None = None):
    """(BatchSimulator of one run on `physics` at `timestep` (s; default the presets' 1 ms), its xfrc_applied
    array (1, nbody, 6): external force and torque per body, N and N m, world frame). The simulator's kernel
    writes only qfrc_applied, so a push set here stays until it is cleared."""
    from reflexcore.simulator import DEFAULT_TIMESTEP, BatchSimulator

    sim = BatchSimulator(1, nthread=1, physics=physics, timestep=DEFAULT_TIMESTEP if timestep is None else timestep)
    return sim, sim.batch.bind("xfrc_applied")


def step_with_push(sim, xfrc, push, chunk: int) -> int:
    """Step one chunk, split at the push's first and last step so that the force acts on exactly
    the steps in [start, start + duration); returns how many runs still run (0 or 1)."""
    n = chunk
    if push is not None:
        k = int(sim.kstep[0])
        k0 = int(round(push.start / sim.dt))
        k1 = k0 + max(1, int(round(push.duration / sim.dt)))
        nxt = next((b for b in (k0, k1) if b > k), None)
        if nxt is not None:
            n = min(n, nxt - k)
        body = sim.model.body(push.body).id
        xfrc[0, body, :3] = push.vector() if k0 <= k < k1 else (0.0, 0.0, 0.0)
    return sim.step(n)
