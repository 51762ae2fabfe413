"""The simulation kernel warms up in the background at server start: `reflexgait serve` in a
subprocess with an empty numba cache (so the kernel really compiles), a real Chromium on its page.
The page says 'warming up', the server answers HTTP meanwhile, the line turns to 'ready', the
first preview follows, and a second start loads the compiled kernel from the cache it wrote."""
from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest

from ui_client import wait_for

pytestmark = pytest.mark.browser

REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get_s(url: str) -> float:
    """Seconds the server takes to answer a GET of its page."""
    t0 = time.perf_counter()
    with urllib.request.urlopen(url, timeout=10) as r:
        r.read()
    return time.perf_counter() - t0


def start(cache: Path) -> tuple[subprocess.Popen, str]:
    port = free_port()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    proc = subprocess.Popen([sys.executable, "-m", "app", "serve", "--port", str(port)], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}/"

    def up():
        try:
            get_s(url)
            return True
        except OSError:
            return False
    wait_for(up, 120, "the server to answer")
    return proc, url


class poll_gets:
    """GET the page every 0.25 s on a thread until stop(): answered holds (end time, seconds) of each."""

    def __init__(self, url: str):
        self.answered: list[tuple[float, float]] = []
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(url,), daemon=True)
        self._thread.start()

    def _run(self, url: str) -> None:
        while not self._done.wait(0.25):
            dt = get_s(url)
            self.answered.append((time.perf_counter(), dt))

    def stop(self) -> None:
        self._done.set()
        self._thread.join(timeout=15)


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()


def warm_up_seconds(text: str) -> float:
    return float(re.search(r"Simulation kernel ready \(warm-up ([0-9.]+) s\)", text).group(1))


def test_kernel_warms_up_in_the_background(browser, tmp_path):
    cache = tmp_path / "numba-cache"  # empty: the first start compiles the kernel
    proc, url = start(cache)
    try:
        gets = poll_gets(url)  # from the server's start, while the page loads and the kernel warms up
        page = browser.new_page()
        page.goto(url)
        body = lambda: page.locator("body").inner_text()  # noqa: E731
        wait_for(lambda: "Simulation kernel: warming up" in body(), 60, "the warming-up line")
        t0 = last_warming = time.perf_counter()  # just seen warming up
        while "Simulation kernel: warming up" in body():
            last_warming = time.perf_counter()  # the kernel was still warming up at this moment
            time.sleep(0.1)
            assert last_warming - t0 < 300, "still warming up after 5 minutes"
        gets.stop()
        # the GETs answered before the page last said 'warming up' were answered during the warm-up
        latencies = [dt for end, dt in gets.answered if end <= last_warming]
        wait_for(lambda: "Simulation kernel ready" in body(), 30, "the ready line")
        cold = warm_up_seconds(body())
        print(f"\n[warm-up] cold cache: {cold:.1f} s; {len(latencies)} page requests answered meanwhile, "
              f"slowest {max(latencies):.2f} s")
        assert len(latencies) >= 3 and max(latencies) < 2.0  # the server kept answering
        wait_for(lambda: "Preview (10 s):" in body(), 120, "the first preview")
        page.close()
    finally:
        stop(proc)
    assert list(cache.rglob("*.nbi")), "numba wrote no cache"
    proc, url = start(cache)  # the same cache: the compiled kernel is loaded, not compiled again
    try:
        page = browser.new_page()
        page.goto(url)
        wait_for(lambda: "Simulation kernel ready" in page.locator("body").inner_text(), 120, "the ready line")
        warm = warm_up_seconds(page.locator("body").inner_text())
        print(f"[warm-up] from the cache: {warm:.1f} s")
        assert warm < cold / 2
        page.close()
    finally:
        stop(proc)
