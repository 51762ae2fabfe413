"""One background thread per readout that runs only the latest request: a newer request, cancel() or
stop() supersedes the running job, which polls `superseded()` between its simulations and returns. A job
that raises is reported through its on_error and the thread lives on. With debounce_s a request starts only
once no newer one has come for that long (a slider drag sends many)."""
from __future__ import annotations

import threading
from typing import Callable

Job = Callable[[Callable[[], bool]], None]  # job(superseded)
OnError = Callable[[Exception], None]


class LatestJob:
    """Runs the most recently requested job on its own daemon thread, one at a time."""

    def __init__(self, name: str, debounce_s: float = 0.0):
        self.debounce_s = debounce_s
        self._cond = threading.Condition()
        self._pending: tuple[Job, OnError] | None = None
        self._stopping = False
        self._cancelled = False
        self._busy = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def request(self, job: Job, on_error: OnError) -> None:
        with self._cond:
            self._pending = (job, on_error)
            self._cancelled = False
            self._cond.notify_all()

    def cancel(self) -> None:
        """Abandon the running job (the settings it was for have changed)."""
        with self._cond:
            self._cancelled = True

    def stop(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        self._thread.join(timeout=5)

    def superseded(self) -> bool:
        return self._pending is not None or self._stopping or self._cancelled

    def idle(self) -> bool:
        """Nothing pending and nothing running."""
        with self._cond:
            return self._pending is None and not self._busy

    def _loop(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._stopping:
                    self._cond.wait()
                if self._stopping:
                    return
                while self.debounce_s > 0:  # until no newer request for debounce_s
                    latest = self._pending
                    self._cond.wait(self.debounce_s)
                    if self._stopping:
                        return
                    if self._pending is latest:
                        break
                (job, on_error), self._pending = self._pending, None
                self._busy = True
            try:
                job(self.superseded)
            except Exception as e:  # noqa: BLE001 - report, never die
                on_error(e)
            finally:
                with self._cond:
                    self._busy = False
