"""Who may connect to the tuner's port: an access token checked on every HTTP request and websocket
handshake, a per-message size limit, and one-line logs for connections that misbehave; the page
served is app.ui.page's.

The token travels in the URL printed at start (`?token=...`); the page answer sets it as a cookie
(HttpOnly, SameSite=Strict), which the page's websocket and later requests carry. The check runs
in viser's websocket server's `process_request` (wrapped, not replaced: viser's own handler still
serves the page).
"""
from __future__ import annotations

import gc
import hmac
import http
import ipaddress
import logging
import secrets
import sys
import urllib.parse
from typing import Any

COOKIE = "reflexgait_token"
MAX_MESSAGE_BYTES = 2 * 1024 * 1024  # a browser's largest message is one 512 KiB upload part
REFUSED = "reflexgait: access token missing or wrong; open the URL the server printed at its start\n"


def new_token() -> str:
    """A random access token (URL-safe, 128 bits)."""
    return secrets.token_urlsafe(16)


def is_loopback(host: str) -> bool:
    """Whether binding `host` keeps the server on this machine (127.0.0.0/8, ::1, localhost)."""
    if host in ("localhost", "ip6-localhost"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def request_token(path: str, headers: Any) -> str | None:
    """The token a request carries: `?token=` in its path, else the cookie."""
    query = urllib.parse.urlsplit(path).query
    tokens = urllib.parse.parse_qs(query).get("token")
    if tokens:
        return tokens[0]
    for header in headers.get_all("Cookie") if hasattr(headers, "get_all") else []:
        for part in header.split(";"):
            k, _, v = part.strip().partition("=")
            if k == COOKIE:
                return v
    return None


def token_ok(given: str | None, token: str) -> bool:
    return given is not None and hmac.compare_digest(given.encode("utf-8", "replace"), token.encode())


def _websockets_server(viser_server):
    """The websockets Server object behind a running viser server (matched by its event loop)."""
    from websockets.asyncio.server import Server

    loop = viser_server._websock_server._background_event_loop
    for obj in gc.get_objects():
        if isinstance(obj, Server) and obj.loop is loop:
            return obj
    raise RuntimeError("viser's websocket server was not found; access control cannot be installed")


def install(viser_server, token: str | None, max_message_bytes: int = MAX_MESSAGE_BYTES) -> None:
    """Check `token` (None: no token needed) on every request to `viser_server` and limit the size of
    a message a browser may send."""
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    ws = _websockets_server(viser_server)
    inner = ws.process_request

    def process_request(connection, request):
        connection.protocol.max_message_size = max_message_bytes
        if token is not None:
            if not token_ok(request_token(request.path, request.headers), token):
                body = REFUSED.encode()
                return Response(http.HTTPStatus.FORBIDDEN.value, "Forbidden",
                                Headers({"Content-Type": "text/plain; charset=utf-8",
                                         "Content-Length": str(len(body))}), body)
        response = _page(request) or (inner(connection, request) if inner is not None else None)
        if token is not None and response is not None and "token=" in request.path:
            response.headers["Set-Cookie"] = f"{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/"
        return response

    ws.process_request = process_request
    _quiet_connection_errors()
    if token is not None:  # a connection made before the check was in place must come back with the token
        viser_server._websock_server.disconnect_all_clients()


def _page(request):
    """Our page (viser's client plus app.ui.page's script) for the two paths that load it."""
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    from .page import page_html, page_html_gzip

    path = urllib.parse.urlsplit(request.path).path
    if path not in ("/", "/index.html") or request.headers.get("Upgrade", "").lower() == "websocket":
        return None
    gz = "gzip" in request.headers.get("Accept-Encoding", "")
    body = page_html_gzip() if gz else page_html()
    return Response(http.HTTPStatus.OK.value, "OK", Headers({
        "Content-Type": "text/html; charset=utf-8", "Content-Length": str(len(body)),
        "Content-Encoding": "gzip" if gz else "identity"}), body)


class _OneLine(logging.Filter):
    """Connection failures caused by a client (a malformed message, a refused handshake) are
    reported in one line instead of a traceback."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info:
            e = record.exc_info[1]
            record.msg = f"reflexgait: closed a connection: {record.getMessage()} ({type(e).__name__}: " \
                         f"{' '.join(str(e).split())[:200]})"
            record.args = ()
            record.exc_info = None
            record.exc_text = None
        return True


def _quiet_connection_errors() -> None:
    log = logging.getLogger("websockets.server")
    if not any(isinstance(f, _OneLine) for f in log.filters):
        log.addFilter(_OneLine())


def warn_exposed(host: str, auth: bool, out=sys.stderr) -> None:
    """The warning printed when the server binds beyond this machine."""
    if auth:
        print(f"reflexgait serve: WARNING: listening on {host}, reachable from other machines; "
              "only a browser with the token in the printed URL can connect", file=out, flush=True)
    else:
        print(f"reflexgait serve: WARNING: listening on {host} without a token (--no-auth): anyone who can "
              "reach this port can control the tuner and run optimisations", file=out, flush=True)


__all__ = ["install", "new_token", "is_loopback", "request_token", "token_ok", "warn_exposed", "COOKIE"]
