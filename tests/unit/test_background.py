"""app.ui.background.LatestJob: a job that raises is reported through its on_error and the thread runs the next
request; cancel() is what a running job sees as superseded."""
from __future__ import annotations

import threading

from app.ui.background import LatestJob


def test_a_failing_job_is_reported_and_the_worker_lives_on():
    errors, ran, done = [], [], threading.Event()
    w = LatestJob("test-latest-job")
    try:
        def bad(superseded):
            raise RuntimeError("boom")
        w.request(bad, errors.append)
        w.request(lambda superseded: (ran.append(1), done.set()), errors.append)
        assert done.wait(10)
        failed = threading.Event()
        w.request(bad, lambda e: (errors.append(e), failed.set()))
        assert failed.wait(10)
    finally:
        w.stop()
    assert ran == [1] and errors and all(isinstance(e, RuntimeError) and str(e) == "boom" for e in errors)


def test_cancel_supersedes_the_running_job():
    started, saw = threading.Event(), threading.Event()
    w = LatestJob("test-latest-job-cancel")

    def job(superseded):
        started.set()
        for _ in range(1000):
            if superseded():
                saw.set()
                return
            threading.Event().wait(0.01)
    try:
        w.request(job, lambda e: None)
        assert started.wait(10)
        w.cancel()
        assert saw.wait(10)
    finally:
        w.stop()
