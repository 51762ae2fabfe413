"""`reflexgait serve`: the browser tuner (viser) on a local port."""
from __future__ import annotations

import argparse
import time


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
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=_port, default=8080, help="HTTP/websocket port (default 8080)")
    p.add_argument("--preset", default="walk_fwd", help="preset loaded at start (name or .toml path)")
    p.add_argument("--rerun-port", type=_port, default=None,
                   help="port of the Rerun web viewer started from the page (default: a free port)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Start the server and keep it running until interrupted (Ctrl-C)."""
    from reflexcore.preset import load_preset

    from app.ui.server import serve

    load_preset(args.preset)  # fail early (PresetError -> CLI error message) before binding a port
    server, app = serve(host=args.host, port=args.port, preset=args.preset, rerun_port=args.rerun_port)
    url = f"http://{args.host if ':' not in args.host else '[' + args.host + ']'}:{server.get_port()}"
    print(f"reflexgait serve: open {url}  (Ctrl-C to stop)", flush=True)
    _stop_on_sigterm()
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
        server.stop()
    return 0


def _stop_on_sigterm() -> None:
    """Let SIGTERM end the server like Ctrl-C (clean shutdown: optimisation, Rerun viewer, temp files)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return

    def handler(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, handler)
