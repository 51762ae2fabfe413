"""The Rerun web viewer for a recording: the `rerun` CLI bound to 127.0.0.1, in a process group of
its own (the `rerun` entry point is a wrapper that runs the viewer as a child), stopped as a group.

rerun-sdk 0.41's `rr.serve_grpc`/`rr.serve_web_viewer` take no bind address and listen on every
interface, so the viewer is this subprocess instead.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import threading
import time
import urllib.parse
from pathlib import Path

from .validation import InputError


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class RerunViewer:
    """At most one viewer at a time; start() replaces a running one."""

    def __init__(self, web_port: int | None = None):
        self.web_port = web_port
        self._proc: subprocess.Popen | None = None
        self._pgid: int | None = None
        self._lock = threading.Lock()

    def start(self, rrd: Path) -> str:
        """Serve `rrd` in the web viewer on 127.0.0.1; returns the link to open."""
        exe = shutil.which("rerun")
        if exe is None:
            raise InputError("the `rerun` command is not installed")
        with self._lock:
            self._stop()
            web = self.web_port or free_port()
            grpc = free_port()
            # --bind 127.0.0.1: the viewer and its gRPC proxy listen on this machine only
            self._proc = subprocess.Popen(
                [exe, str(rrd), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web),
                 "--port", str(grpc)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                start_new_session=True)
            self._pgid = self._proc.pid  # a new session: its group id is the wrapper's pid
        proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        return f"http://127.0.0.1:{web}/?url={proxy}"

    def group_alive(self, pgid: int | None = None) -> bool:
        """Whether any process of the viewer's group (default: the current one) is left."""
        pgid = self._pgid if pgid is None else pgid
        if pgid is None:
            return False
        if self._proc is not None and self._proc.pid == pgid:
            self._proc.poll()  # reap the wrapper if it has exited (a zombie still counts as a member)
        try:
            os.killpg(pgid, 0)
            return True
        except ProcessLookupError:
            return False
        except PermissionError:
            return True

    @property
    def pgid(self) -> int | None:
        return self._pgid

    def stop(self) -> None:
        """Stop the viewer's whole process group: SIGTERM, then SIGKILL after 5 s."""
        with self._lock:
            self._stop()

    def _stop(self) -> None:
        p, pgid = self._proc, self._pgid
        if p is None or pgid is None:
            return
        try:
            os.killpg(pgid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        deadline = time.monotonic() + 5.0
        while self.group_alive(pgid) and time.monotonic() < deadline:
            time.sleep(0.05)
        if self.group_alive(pgid):
            try:
                os.killpg(pgid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            while self.group_alive(pgid) and time.monotonic() < deadline + 5.0:
                time.sleep(0.05)
        p.poll()
        self._proc = self._pgid = None
