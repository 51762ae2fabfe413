"""A raw websocket client that speaks viser's wire format (msgpack dicts with a "type"), as a
hostile or scripted browser would: used by the guard, access and soak tests."""
from __future__ import annotations

import threading
import time

import msgspec
import viser
from viser import _messages
from websockets.sync.client import connect


def encode(message) -> bytes:
    """A viser message as the browser sends it."""
    return msgspec.msgpack.encode(message.as_serializable_dict())


def raw_update(uuid: str, updates) -> bytes:
    """A GuiUpdateMessage with arbitrary `updates` (any field name, any value)."""
    return msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})


CAMERA = _messages.ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (0.0, -3.0, 1.0), 1.0, 0.01, 100.0, 600, 800,
                                       (0.0, 0.0, 0.8), (0.0, 0.0, 1.0))


def wait_for(pred, timeout: float = 20.0, what="condition", interval: float = 0.02):
    """pred()'s first true value within timeout s; else an AssertionError naming what (a string, or a
    function of no arguments that describes the state at the time out)."""
    t0 = time.time()
    while time.time() - t0 < timeout:
        v = pred()
        if v:
            return v
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what() if callable(what) else what}")


class RawClient:
    """One websocket connection to a viser server; a reader thread drains (and counts) what the
    server sends, as a tab does. `hello()` sends the camera message that makes viser register it."""

    def __init__(self, url: str, **kw):
        self.ws = connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None, **kw)
        self.received = 0
        self.bytes = 0
        self.notifications: list[str] = []
        self._stop = False
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            while not self._stop:
                raw = self.ws.recv()
                self.received += 1
                self.bytes += len(raw)
                if isinstance(raw, bytes) and b"NotificationShowMessage" in raw[:2000]:
                    try:
                        self.notifications.append(str(msgspec.msgpack.decode(raw).get("props", {}).get("body")))
                    except Exception:  # noqa: BLE001 - a batch or binary frame: counted only
                        pass
        except Exception:  # noqa: BLE001 - closed
            pass

    def hello(self) -> "RawClient":
        self.send(encode(CAMERA))
        return self

    def send(self, raw: bytes) -> None:
        self.ws.send(raw)

    def close(self) -> None:
        self._stop = True
        try:
            self.ws.close()
        except Exception:  # noqa: BLE001
            pass
        self._thread.join(timeout=5)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
