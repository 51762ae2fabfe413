"""A CMA-ES run in its own process, driven from a UI: start, poll, stop, start again."""
from __future__ import annotations

import os
import queue as _queue
import threading
import time
from pathlib import Path

import numpy as np

from ..preset import Preset
from .checkpoint import check_checkpoint, load_checkpoint
from .loop import optimize
from .settings import OptimizeSettings

_THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_ENV_LOCK = threading.Lock()


def _job_main(preset, settings, checkpoint, resume, log_csv, events, stop_event) -> None:
    """Entry point of the job's worker process: optimize(), every event onto the queue."""
    try:
        optimize(preset, settings, checkpoint=checkpoint, resume=resume, log_csv=log_csv,
                 progress=events.put, stop_event=stop_event)
    except BaseException as e:  # report, never hang the parent
        events.put({"done": True, "stop_reason": "error", "error": f"{type(e).__name__}: {e}"})


class OptimizationJob:
    """One CMA-ES run in its own process ('spawn'), driven from a UI: start, poll, stop, start again.

    Events (poll/history) are optimize()'s progress dicts (they carry 'best_params', 71 floats); on a
    resume the checkpoint's earlier generations are added first (with 'resumed': True). A worker that
    dies without a final event yields {'done': True, 'stop_reason': 'terminated'}."""

    def __init__(self, preset: Preset, settings: OptimizeSettings, checkpoint: str | Path,
                 log_csv: str | Path | None = None):
        self.preset, self.settings = preset, settings.validate()
        self.checkpoint = Path(checkpoint)
        self.log_csv = None if log_csv is None else Path(log_csv)
        self._ctx = __import__("multiprocessing").get_context("spawn")
        self._proc = None
        self._queue = None
        self._stop = None
        self._events: list[dict] = []
        self._polled = 0
        self._best: np.ndarray | None = None
        self._done = True

    def start(self, resume: bool = True) -> None:
        """Spawn the worker; with resume, continue the checkpoint if it exists (CheckpointError if it is
        corrupt or belongs to another preset/settings: pass resume=False to overwrite it)."""
        if self.running:
            raise RuntimeError("optimisation job already running")
        self._reap()
        do_resume = False
        if resume and self.checkpoint.exists():
            state = load_checkpoint(self.checkpoint)
            check_checkpoint(state, self.preset, self.settings, self.checkpoint)
            do_resume = True
            last = max((e.get("generation", 0) for e in self._events if not e.get("done")), default=0)
            for row in state["history"]:
                if row["generation"] > last:
                    self._events.append({**row, "seed": int(self.settings.seed), "done": False, "resumed": True})
            if state["best_params"] is not None:
                self._best = np.array(state["best_params"], dtype=float)
        elif not resume:  # a fresh run: earlier events belong to another run
            self._events, self._polled, self._best = [], 0, None
        self._queue = self._ctx.Queue()
        self._stop = self._ctx.Event()
        self._done = False
        p = self._ctx.Process(target=_job_main, name="reflexgait-optimize", daemon=True,
                              args=(self.preset, self.settings, str(self.checkpoint), do_resume,
                                    None if self.log_csv is None else str(self.log_csv), self._queue, self._stop))
        with _ENV_LOCK:  # the child must see these before it imports numpy
            saved = {k: os.environ.get(k) for k in _THREAD_ENV}
            os.environ.update({k: "1" for k in _THREAD_ENV})
            try:
                p.start()
            finally:
                for k, v in saved.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
        self._proc = p

    def _take(self, ev: dict) -> None:
        """Record one event from the worker process."""
        self._events.append(ev)
        if ev.get("best_params") is not None:
            self._best = np.array(ev["best_params"], dtype=float)
        self._done = self._done or bool(ev.get("done"))

    def _take_all(self) -> None:
        """Record every event waiting in the queue."""
        while True:
            try:
                ev = self._queue.get_nowait()
            except (_queue.Empty, OSError, EOFError, ValueError):
                break
            self._take(ev)

    def _drain(self) -> None:
        if self._queue is None:
            return
        self._take_all()
        if not self._done and self._proc is not None and not self._proc.is_alive():
            time.sleep(0.05)  # let the feeder's last items arrive
            self._take_all()
            if not self._done:
                self._events.append({"done": True, "stop_reason": "terminated",
                                     "exitcode": self._proc.exitcode})
                self._done = True

    def _reap(self) -> None:
        if self._proc is not None:
            self._proc.join(timeout=10)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout=5)
            self._drain()
            self._proc = None

    def poll(self) -> list[dict]:
        """Events that arrived since the last poll."""
        self._drain()
        new = self._events[self._polled:]
        self._polled = len(self._events)
        return new

    def best_params(self) -> np.ndarray | None:
        """Best parameters found so far (from the checkpoint on a resume), or None before generation 1."""
        self._drain()
        return None if self._best is None else self._best.copy()

    @property
    def running(self) -> bool:
        self._drain()
        return self._proc is not None and self._proc.is_alive() and not self._done

    def stop(self, timeout: float = 10.0) -> None:
        """Ask the worker to stop after the current generation (checkpoint kept); terminate it after
        `timeout` s (the checkpoint of the last finished generation is still intact)."""
        if self._proc is None:
            return
        self._stop.set()
        deadline = time.monotonic() + timeout
        while self._proc.is_alive() and time.monotonic() < deadline:
            self._drain()
            self._proc.join(0.05)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(5)
        self._drain()
        self._proc = None

    def history(self) -> list[dict]:
        """Every event so far, oldest first."""
        self._drain()
        return list(self._events)
