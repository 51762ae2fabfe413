"""Compile the simulation kernel in the background when the server starts.

The kernel (reflexcore.kernel, numba, cache=True) compiles on its first call after an install:
about 20 s of CPU, served from numba's on-disk cache on later starts (about a second). At server
start a thread runs a tiny simulation (WARMUP_S simulated seconds, the same BatchSimulator path
the previews take) so that this happens while the page loads, and reports its state, which the
page shows as a status line. The web server keeps answering meanwhile (its own threads).
"""
from __future__ import annotations

import threading
import time
from typing import Callable

WARMUP_S = 0.02  # simulated seconds of the warm-up run (20 steps at 1 ms): enough to call every kernel

WARMING, READY, FAILED = "warming", "ready", "failed"


class KernelWarmup:
    """A background thread that warms the kernel up with one tiny run of `preset`.

    `state` is WARMING, then READY or FAILED; `seconds` the wall time it took (s). on_change(self)
    is called on the warm-up thread when the state changes."""

    def __init__(self, preset, on_change: Callable[["KernelWarmup"], None] | None = None):
        self.preset = preset
        self.on_change = on_change
        self.state = WARMING
        self.seconds: float | None = None
        self.error = ""
        self._t0 = time.perf_counter()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="reflexgait-warmup", daemon=True)
        self._thread.start()

    @property
    def ready(self) -> bool:
        return self.state == READY

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the warm-up has finished (True) or `timeout` s passed (False)."""
        return self._done.wait(timeout)

    def elapsed(self) -> float:
        """Seconds since the warm-up started (its duration once finished)."""
        return self.seconds if self.seconds is not None else time.perf_counter() - self._t0

    def _run(self) -> None:
        try:
            from .sim import pushable_simulator

            p = self.preset
            sim, _ = pushable_simulator(p.physics)
            sim.reset(p.params, p.qpos_si(), p.qvel_si(), t_end=WARMUP_S, record_dt=0.01)
            while sim.step(100):
                pass
            sim.rollout(0)
            self.state = READY
        except Exception as e:  # noqa: BLE001 - a failed warm-up is reported, the first run compiles instead
            self.error = f"{type(e).__name__}: {' '.join(str(e).split())[:200]}"
            self.state = FAILED
        self.seconds = time.perf_counter() - self._t0
        self._done.set()
        if self.on_change is not None:
            try:
                self.on_change(self)
            except Exception:  # noqa: BLE001
                pass

    def text(self, markdown: bool = True) -> str:
        """The status line: markdown for the page, or plain words (markdown=False) for a terminal."""
        if self.state == WARMING:
            head = "⏳ **Simulation kernel: warming up**" if markdown else "Simulation kernel: warming up"
            return (f"{head} ({self.elapsed():.0f} s; it compiles on the first start after an install, later "
                    "starts load it from numba's cache)")
        if self.state == READY:
            return (f"✓ Simulation kernel ready <small>(warm-up {self.seconds:.1f} s)</small>" if markdown else
                    f"Simulation kernel ready (warm-up {self.seconds:.1f} s)")
        return f"{'⚠ ' if markdown else ''}Simulation kernel warm-up failed ({self.error}); the first run compiles it instead"


__all__ = ["KernelWarmup", "WARMUP_S", "WARMING", "READY", "FAILED"]
