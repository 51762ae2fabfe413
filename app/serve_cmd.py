"""`reflexgait serve`: the browser tuner (viser) on a local port."""
from __future__ import annotations

import argparse
import time

from app.ui import DEFAULT_PRESET


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"port {v} out of range [0, 65535]")
    return v


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("serve", help="browser visualiser and tuner",
                              description="Serve the browser tuner: 3D playback, reflex sliders, presets, "
                                          "live plots, optimisation and Rerun export.")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only; any other address warns and "
                        "requires the access token printed in the URL)")
    p.add_argument("--port", type=_port, default=8080, help="HTTP/websocket port (default 8080)")
    p.add_argument("--preset", default=DEFAULT_PRESET,
                   help=f"preset loaded at start (name or .toml path; default {DEFAULT_PRESET})")
    p.add_argument("--no-auth", action="store_true",
                   help="beyond loopback, do not require the access token (anyone who reaches the port "
                        "controls the tuner)")
    p.add_argument("--rerun-port", type=_port, default=None,
                   help="port of the Rerun web viewer started from the page (default: a free port)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Start the server and keep it running until interrupted (Ctrl-C)."""
    from reflexcore.preset import load_preset

    from app.ui import access
    from app.ui.server import serve

    load_preset(args.preset)  # fail early (PresetError -> CLI error message) before binding a port
    token = access_token(args.host, args.no_auth)
    if not access.is_loopback(args.host):
        access.warn_exposed(args.host, token is not None)
    server, app = serve(host=args.host, port=args.port, preset=args.preset, rerun_port=args.rerun_port,
                        token=token)
    print(f"reflexgait serve: open {page_url(args.host, server.get_port(), token)}  (Ctrl-C to stop)", flush=True)
    _stop_on_sigterm()
    try:
        if not app.warmup.wait(600):
            print("reflexgait serve: the simulation kernel is still warming up", flush=True)
        print(f"reflexgait serve: {app.warmup.text(markdown=False)}", flush=True)
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
        server.stop()
    return 0


def access_token(host: str, no_auth: bool) -> str | None:
    """The token every connection must carry: a fresh one beyond loopback unless --no-auth."""
    from app.ui import access

    return None if access.is_loopback(host) or no_auth else access.new_token()


def page_url(host: str, port: int, token: str | None) -> str:
    """The URL to open (with the token when one is needed)."""
    h = host if ":" not in host else f"[{host}]"
    return f"http://{h}:{port}/" + (f"?token={token}" if token else "")


def _stop_on_sigterm() -> None:
    """Let SIGTERM end the server like Ctrl-C (clean shutdown: optimisation, Rerun viewer, temp files)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return

    def handler(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, handler)
