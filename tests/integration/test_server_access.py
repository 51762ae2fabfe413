"""The access token: checked on every HTTP request and websocket handshake; `serve` beyond loopback
warns and prints the token in its URL. Real servers, real websocket and HTTP clients, real Chromium."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import urllib.error
import urllib.request

import pytest
from websockets.exceptions import InvalidStatus

from ui_client import RawClient, wait_for

TOKEN = "t0k3n-for-tests-only"


@pytest.fixture(scope="module")
def tuner(tmp_path_factory):
    from app.ui.server import serve

    server, app = serve(host="127.0.0.1", port=0, token=TOKEN, workdir=tmp_path_factory.mktemp("work"))
    yield server, app
    app.close()
    server.stop()


def http_status(url: str, headers: dict | None = None) -> tuple[int, dict]:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=10) as r:
            return r.status, dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers)


def test_http_page_needs_the_token(tuner):
    server, _ = tuner
    base = f"http://127.0.0.1:{server.get_port()}/"
    assert http_status(base)[0] == 403
    assert http_status(base + "?token=wrong")[0] == 403
    assert http_status(base, {"Cookie": "reflexgait_token=wrong"})[0] == 403
    status, headers = http_status(base + f"?token={TOKEN}")
    assert status == 200 and f"reflexgait_token={TOKEN}" in headers.get("Set-Cookie", "")
    assert "HttpOnly" in headers["Set-Cookie"] and "SameSite=Strict" in headers["Set-Cookie"]
    assert http_status(base, {"Cookie": f"reflexgait_token={TOKEN}"})[0] == 200


def test_websocket_needs_the_token(tuner):
    server, app = tuner
    ws = f"ws://127.0.0.1:{server.get_port()}"
    for url, kw in ((ws, {}), (ws + "/?token=wrong", {}), (ws, {"additional_headers": {"Cookie": "reflexgait_token=x"}})):
        with pytest.raises(InvalidStatus) as e:
            RawClient(url, **kw)
        assert e.value.response.status_code == 403
    assert not server.get_clients()
    for url, kw in ((ws + f"/?token={TOKEN}", {}), (ws, {"additional_headers": {"Cookie": f"reflexgait_token={TOKEN}"}})):
        before = set(server.get_clients())
        with RawClient(url, **kw) as c:
            c.hello()
            wait_for(lambda: set(server.get_clients()) - before, 60, "the client with the token to register")
            wait_for(lambda: c.received > 0, 60, "the server state to arrive")


@pytest.mark.browser
def test_browser_with_token_url_connects(browser, tuner):
    """The printed URL works in a real browser: the cookie carries the token to the page's websocket."""
    server, _ = tuner
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    try:
        pg = ctx.new_page()
        resp = pg.goto(f"http://127.0.0.1:{server.get_port()}/")
        assert resp.status == 403 and "access token" in pg.content()
        before = set(server.get_clients())
        pg.goto(f"http://127.0.0.1:{server.get_port()}/?token={TOKEN}")
        pg.wait_for_selector('[role="slider"]', timeout=60000)
        wait_for(lambda: set(server.get_clients()) - before, what="the page to connect")
    finally:
        ctx.close()


def test_serve_beyond_loopback_warns_and_prints_a_token(tmp_path):
    """`reflexgait serve --host 0.0.0.0`: a warning on stderr, a token in the URL, refused without it."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "app", "serve", "--host", "0.0.0.0", "--port", "0"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    try:
        line = ""
        while "open http" not in line:
            line = p.stdout.readline()
            assert line or p.poll() is None, p.stderr.read()
        m = re.search(r"http://0\.0\.0\.0:(\d+)/\?token=([A-Za-z0-9_-]{16,})", line)
        assert m, line
        port, token = m.groups()
        assert http_status(f"http://127.0.0.1:{port}/")[0] == 403
        assert http_status(f"http://127.0.0.1:{port}/?token={token}")[0] == 200
    finally:
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=60)
    assert "WARNING: listening on 0.0.0.0" in err and "token" in err
    assert "Traceback" not in err and p.returncode == 0


def test_no_auth_and_loopback_need_no_token():
    from app.serve_cmd import access_token, page_url
    from app.ui import access

    assert access_token("127.0.0.1", False) is None and access_token("::1", False) is None
    assert access_token("localhost", False) is None and access_token("0.0.0.0", True) is None
    t = access_token("192.168.1.5", False)
    assert t and len(t) >= 16 and t != access_token("192.168.1.5", False)
    assert page_url("0.0.0.0", 8080, t) == f"http://0.0.0.0:8080/?token={t}"
    assert page_url("::", 80, None) == "http://[::]:80/"
    assert not access.is_loopback("0.0.0.0") and not access.is_loopback("example.org")
    import io
    buf = io.StringIO()
    access.warn_exposed("0.0.0.0", False, out=buf)
    assert "without a token (--no-auth)" in buf.getvalue() and buf.getvalue().count("\n") == 1
