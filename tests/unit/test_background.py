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


def test_debounce_runs_only_the_last_of_a_burst_and_idle_says_when_it_is_done():
    """Requests 10 ms apart inside a 0.2 s debounce: only the last one runs; idle() is False while a request
    waits or runs and True after (what the tuner's tests wait on)."""
    ran, release = [], threading.Event()
    w = LatestJob("test-latest-job-debounce", debounce_s=0.2)
    try:
        for i in range(5):
            w.request(lambda superseded, i=i: (ran.append(i), release.wait(10)), lambda e: None)
            threading.Event().wait(0.01)
        assert not w.idle()
        threading.Event().wait(0.5)
        assert ran == [4] and not w.idle()  # the last one runs, held by release
        release.set()
        for _ in range(100):
            if w.idle():
                break
            threading.Event().wait(0.02)
        assert w.idle() and ran == [4]
    finally:
        w.stop()
