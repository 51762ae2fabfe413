"""What a browser may send: a whitelist in front of viser's websocket message handlers.

viser applies a client's `GuiUpdateMessage` to any field the client names (`value`, but also
`removed`, `update_cb`, `sync_cb`, `min`, ...) before any callback of ours runs. `MessageGuard`
wraps viser's handlers: an update reaches viser only if it targets a widget we registered, sets
only `value`, and that value passes the widget's validator; uploads are refused by their declared
size before any part is buffered; a click on the 3D scene only if it names a node we made
clickable and carries a finite ray. Everything refused is dropped with a one-line reason.
"""
from __future__ import annotations

import asyncio
import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import viser
from viser import _messages

from reflexcore.pathway import short_repr

from .validation import InputError, check_choice, check_click, check_int, check_number

MAX_TEXT = 200               # characters of a text field
MAX_UPLOAD_BYTES = 1_000_000  # an uploaded file (preset) larger than this is refused unread
MAX_UPLOADS_PER_CLIENT = 2   # transfers in flight per browser tab
MAX_FILENAME = 255


@dataclass
class Rule:
    """One widget a browser may edit: its handle and the check of a value (returns the value to
    store, raises InputError naming the field and the allowed range)."""
    handle: Any
    check: Callable[[Any], Any]


def widget_check(handle) -> Callable[[Any], Any]:
    """The structural check of a widget's value from its kind and limits (number in [min, max], a
    dropdown option, true for a button, short text)."""
    label = getattr(handle, "label", "value")
    if isinstance(handle, (viser.GuiSliderHandle, viser.GuiNumberHandle)):
        integral = isinstance(handle.value, int) and not isinstance(handle.value, bool)

        def number(v):
            lo = -math.inf if handle.min is None else handle.min
            hi = math.inf if handle.max is None else handle.max
            return check_int(v, lo, hi, label) if integral else check_number(v, lo, hi, label)
        return number
    if isinstance(handle, viser.GuiCheckboxHandle):
        def boolean(v):
            if not isinstance(v, bool):
                raise InputError(f"{label} = {short_repr(v)} is not true/false")
            return v
        return boolean
    if isinstance(handle, (viser.GuiDropdownHandle, viser.GuiButtonGroupHandle)):
        return lambda v: check_choice(v, handle.options, label)
    if isinstance(handle, viser.GuiButtonHandle):
        def click(v):
            if v is not True:
                raise InputError(f"{label}: a button click carries true, not {short_repr(v)}")
            return v
        return click
    if isinstance(handle, viser.GuiTextHandle):
        def text(v):
            if not isinstance(v, str):
                raise InputError(f"{label} = {short_repr(v)} is not text")
            if len(v) > MAX_TEXT or any(ord(ch) < 32 for ch in v):
                raise InputError(f"{label}: at most {MAX_TEXT} printable characters")
            return v
        return text

    def nothing(v):
        raise InputError(f"{label} cannot be set from the page")
    return nothing


def one_line(text: str, limit: int = 300) -> str:
    t = " ".join(str(text).split())
    return t if len(t) <= limit else t[:limit - 3] + "..."


class MessageGuard:
    """Installs the whitelist on one viser server (see module docstring).

    `allow(handle, check)` registers a widget; `on_refuse(client_id, text)` is called for every
    refused message (the server shows it to that tab). Refusals are counted in `refused`.
    """

    def __init__(self, server: viser.ViserServer, on_refuse: Callable[[int, str], None] | None = None,
                 max_upload_bytes: int = MAX_UPLOAD_BYTES):
        self.server = server
        self.rules: dict[str, Rule] = {}
        self.uploads: dict[str, Rule] = {}
        self.clicks: set[str] = set()  # scene node names a browser may click
        self.on_refuse = on_refuse
        self.max_upload_bytes = max_upload_bytes
        self.refused = 0
        self._lock = threading.Lock()
        self._transfers: dict[str, dict] = {}  # transfer uuid -> client_id, uuid, size, received
        self._sent: dict[str, Any] = {}  # widget uuid -> the last value a browser sent that passed its check
        self._installed = False

    # -- registration --
    def allow(self, handle, check: Callable[[Any], Any] | None = None) -> None:
        """Let browsers set `handle`'s value; `check` (default: widget_check) validates it."""
        base = widget_check(handle)
        if check is None:
            fn = base
        else:
            def fn(v, base=base, check=check):  # the named check first: its message names the field
                return base(check(v))
        self.rules[handle._impl.uuid] = Rule(handle, fn)

    def browser_value(self, handle) -> Any:
        """The last checked value a browser sent for `handle` (its current value if none): what an
        edit's callback applies, since the server may rewrite the widget (the clock moves the time
        slider ten times a second) before viser's thread pool runs the callback."""
        with self._lock:
            return self._sent.get(handle._impl.uuid, handle.value)

    def allow_upload(self, handle) -> None:
        """Let browsers upload a file (at most max_upload_bytes) through this upload button."""
        self.uploads[handle._impl.uuid] = Rule(handle, lambda v: v)

    def allow_click(self, handle) -> None:
        """Let browsers click scene node `handle` (its click callback gets a validated ray)."""
        self.clicks.add(handle.name)

    def install(self) -> None:
        """Put the guard in front of viser's handlers of client messages (once)."""
        if self._installed:
            return
        handlers = self.server._websock_server._incoming_handlers
        wrap = {_messages.GuiUpdateMessage: self._gui_update,
                _messages.FileTransferStartUpload: self._upload_start,
                _messages.FileTransferPart: self._upload_part,
                _messages.SceneNodeClickMessage: self._scene_click}
        for cls, guard in wrap.items():
            originals = handlers.get(cls, [])
            handlers[cls] = [self._wrapped(guard, orig) for orig in originals]
        # messages for features we do not use go nowhere
        for cls in (_messages.GuiButtonHoldMessage, _messages.GuiFormSubmitMessage,
                    _messages.GuiFormDirtyMessage, _messages.CommandTriggerMessage):
            handlers.pop(cls, None)
        self.server.on_client_disconnect(lambda c: self._drop_client(c.client_id))
        self._installed = True

    @staticmethod
    def _wrapped(guard, original):
        async def handler(client_id, message):
            try:
                message = guard(client_id, message)
            except Exception as e:  # noqa: BLE001 - a bad message is refused, never a traceback
                print(f"reflexgait: refused a message ({type(e).__name__}: {one_line(e)})", file=sys.stderr)
                return
            if message is None:
                return
            out = original(client_id, message)
            if asyncio.iscoroutine(out):
                await out
        return handler

    # -- refusal --
    def refuse(self, client_id: int, text: str, rule: Rule | None = None) -> None:
        """Count a refusal, put the sender's widget back and tell the sender (one line)."""
        text = one_line(text)
        with self._lock:
            self.refused += 1
        client = self.server.get_clients().get(client_id)
        if client is not None and rule is not None and not rule.handle._impl.is_button:
            try:  # the sender's widget shows its refused value: send it the server's
                client._websock_connection.queue_message(
                    _messages.GuiUpdateMessage(rule.handle._impl.uuid, {"value": rule.handle.value}))
            except Exception:  # noqa: BLE001 - a closed tab
                pass
        if self.on_refuse is not None:
            try:
                self.on_refuse(client_id, text)
            except Exception:  # noqa: BLE001
                pass

    # -- the checks --
    def _gui_update(self, client_id: int, message):
        rule = self.rules.get(message.uuid) if isinstance(message.uuid, str) else None
        if rule is None:
            self.refuse(client_id, "update of an unknown widget ignored")
            return None
        if client_id not in self.server.get_clients():
            # viser would store the value but run no callback for a tab that has not finished its
            # handshake (sent its camera); nothing from it is applied
            return None
        ups = message.updates
        label = getattr(rule.handle, "label", "widget")
        if not isinstance(ups, dict) or list(ups) != ["value"]:
            keys = ", ".join(map(str, ups)) if isinstance(ups, dict) else type(ups).__name__
            self.refuse(client_id, f"{label}: only its value may be set, not {one_line(keys, 80)}", rule)
            return None
        try:
            value = rule.check(ups["value"])
        except InputError as e:
            self.refuse(client_id, str(e), rule)
            return None
        with self._lock:
            self._sent[message.uuid] = value
        return _messages.GuiUpdateMessage(message.uuid, {"value": value})

    def _scene_click(self, client_id: int, m):
        if not isinstance(m.name, str) or m.name not in self.clicks:
            return None  # a node nobody made clickable: viser would ignore it too
        try:
            check_click(m.ray_origin, m.ray_direction, m.instance_index)
        except InputError as e:
            self.refuse(client_id, str(e))
            return None
        return m

    def _upload_start(self, client_id: int, m):
        rule = self.uploads.get(m.source_component_uuid) if isinstance(m.source_component_uuid, str) else None
        if rule is None:
            self.refuse(client_id, "upload to an unknown widget ignored")
            return None
        if not isinstance(m.filename, str) or not isinstance(m.mime_type, str):
            self.refuse(client_id, "malformed upload (its file name and type must be text)")
            return None
        name = m.filename
        size, parts = m.size_bytes, m.part_count
        if not isinstance(size, int) or isinstance(size, bool) or not isinstance(parts, int) or isinstance(parts, bool):
            self.refuse(client_id, f"{one_line(name, 80)}: malformed upload (size and part count must be whole numbers)")
            return None
        if size > self.max_upload_bytes:
            self.refuse(client_id, f"{one_line(name, 80)}: file too large ({size} bytes > {self.max_upload_bytes})")
            return None
        if size < 0 or parts < 0 or parts > max(1, size) or (size > 0 and parts == 0) or len(name) > MAX_FILENAME:
            self.refuse(client_id, f"{one_line(name, 80)}: malformed upload ({size} bytes in {parts} parts)")
            return None
        if not isinstance(m.transfer_uuid, str) or len(m.transfer_uuid) > 64:
            self.refuse(client_id, f"{one_line(name, 80)}: malformed upload (transfer id)")
            return None
        with self._lock:
            mine = sum(1 for t in self._transfers.values() if t["client"] == client_id)
            if mine >= MAX_UPLOADS_PER_CLIENT or m.transfer_uuid in self._transfers:
                busy = True
            else:
                busy = False
                self._transfers[m.transfer_uuid] = dict(client=client_id, uuid=m.source_component_uuid,
                                                        size=size, received=0, t0=time.monotonic())
        if busy:
            self.refuse(client_id, f"{one_line(name, 80)}: another upload from this tab is still in progress")
            return None
        if parts == 0:
            self._forget(m.transfer_uuid)
        return m

    def _upload_part(self, client_id: int, m):
        with self._lock:
            t = self._transfers.get(m.transfer_uuid) if isinstance(m.transfer_uuid, str) else None
            if t is None or t["client"] != client_id or m.source_component_uuid != t["uuid"]:
                return None  # not a transfer this tab started (or one already refused)
            n = len(m.content) if isinstance(m.content, (bytes, bytearray)) else -1
            ok = n >= 0 and isinstance(m.part_index, int) and t["received"] + n <= t["size"]
            if ok:
                t["received"] += n
                done = t["received"] == t["size"]
            else:
                self._transfers.pop(m.transfer_uuid, None)
        if not ok:
            self._drop_viser_transfer(m.transfer_uuid)
            self.refuse(client_id, "upload refused: its parts exceed the size it declared")
            return None
        if done:
            self._forget(m.transfer_uuid)
        return m

    def _forget(self, transfer_uuid: str) -> None:
        with self._lock:
            self._transfers.pop(transfer_uuid, None)

    def _drop_viser_transfer(self, transfer_uuid: str) -> None:
        self.server.gui._current_file_upload_states.pop(transfer_uuid, None)

    def _drop_client(self, client_id: int) -> None:
        with self._lock:
            for k in [k for k, t in self._transfers.items() if t["client"] == client_id]:
                self._transfers.pop(k, None)

    def transfers_in_flight(self) -> int:
        with self._lock:
            return len(self._transfers)


__all__ = ["MessageGuard", "Rule", "widget_check", "MAX_UPLOAD_BYTES", "one_line"]
