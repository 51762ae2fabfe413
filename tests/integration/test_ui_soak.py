"""Soak test of the tuner server (loopback only, bounded): three websocket clients change sliders
many times a second while an optimisation runs and playback plays; the server's resident memory
after warm-up and at the end is reported (and written to artifacts/soak.json).

Duration: REFLEXGAIT_SOAK_S seconds (default 60; the documented run used 600). Run with `-s` to see
the report line."""
from __future__ import annotations

import json
import os
import random
import threading
import time
from pathlib import Path

import pytest

from reflexcore import pathway
from ui_client import RawClient, raw_update, wait_for

pytestmark = pytest.mark.slow

DURATION_S = float(os.environ.get("REFLEXGAIT_SOAK_S", "60"))
RATE_HZ = 20.0  # slider messages per second and client, during a drag
BURST_S, PAUSE_S = 1.5, 1.0  # drags of 1.5 s, then 1 s without edits
GROWTH_LIMIT = 0.05  # end RSS at most 5 % above the RSS after warm-up


def rss_mib(pid: int | str = "self") -> float:
    """Resident set size of a process in MiB (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("VmRSS not found")


def test_soak(tmp_path):
    from app.ui.server import serve

    server, app = serve(host="127.0.0.1", port=0, preset="walk_fwd_mujoco", workdir=tmp_path / "work", opt_workers=1)
    stop = threading.Event()
    sent = [0, 0, 0]
    errors: list[str] = []
    try:
        app.opt_form.set("popsize", 4)
        app.opt_form.set("duration", 2.0)
        app.opt_form.set("generations", 100_000)
        app.opt_start()
        wait_for(lambda: app.optimizer.running, what="the optimisation to start", timeout=60)
        app.transport("Play")
        url = f"ws://127.0.0.1:{server.get_port()}"
        clients = [RawClient(url).hello() for _ in range(3)]
        wait_for(lambda: len(server.get_clients()) >= 3, what="three clients")
        sliders = [(p, app.panels.sliders[p.name]._impl.uuid) for p in pathway.PARAMS]
        speed = app.panels.speed._impl.uuid

        def drive(k: int, c: RawClient) -> None:
            rng = random.Random(k)
            period = 1.0 / RATE_HZ
            nxt = time.monotonic()
            try:
                while not stop.is_set():
                    if (time.monotonic() - t0) % (BURST_S + PAUSE_S) > BURST_S:
                        time.sleep(0.05)  # between drags: the preview completes, playback draws
                        nxt = time.monotonic()
                        continue
                    p, uuid = rng.choice(sliders)
                    if rng.random() < 0.05:  # now and then a refused value
                        c.send(raw_update(uuid, {"value": p.upper + 1.0}))
                    else:
                        c.send(raw_update(uuid, {"value": round(rng.uniform(p.lower, p.upper), 3)}))
                    if rng.random() < 0.02:
                        c.send(raw_update(speed, {"value": rng.choice([0.5, 1.0, 2.0])}))
                    sent[k] += 1
                    nxt += period
                    time.sleep(max(0.0, nxt - time.monotonic()))
            except Exception as e:  # noqa: BLE001 - reported by the test
                errors.append(f"client {k}: {type(e).__name__}: {e}")

        threads = [threading.Thread(target=drive, args=(k, c), daemon=True) for k, c in enumerate(clients)]
        t0 = time.monotonic()
        for t in threads:
            t.start()
        warm_s = min(max(10.0, 0.2 * DURATION_S), 120.0)
        samples = []
        warm = None
        while time.monotonic() - t0 < DURATION_S:
            time.sleep(min(5.0, DURATION_S / 10))
            samples.append((round(time.monotonic() - t0, 1), round(rss_mib(), 1)))
            if warm is None and time.monotonic() - t0 >= warm_s:
                warm = samples[-1][1]
        stop.set()
        for t in threads:
            t.join(timeout=5)
        end = rss_mib()
        alive = [c._thread.is_alive() for c in clients]
        for c in clients:
            c.close()
        gens = app.optimizer.progress.generation
        report = dict(duration_s=DURATION_S, warmup_s=warm_s, rss_warm_mib=warm, rss_end_mib=round(end, 1),
                      growth=round(end / warm - 1.0, 4), messages_sent=sum(sent), generations=gens,
                      refused=app.guard.refused, frames=app.frames, samples=samples)
        out = Path(__file__).resolve().parents[2] / "artifacts"
        out.mkdir(exist_ok=True)
        (out / "soak.json").write_text(json.dumps(report, indent=1))
        print(f"\nsoak: {DURATION_S:g} s, {sum(sent)} slider messages, {gens} generations, RSS after warm-up "
              f"{warm:.1f} MiB, at the end {end:.1f} MiB ({100 * (end / warm - 1):+.1f} %)")
    finally:
        stop.set()
        app.close()
        server.stop()
    assert not errors, errors
    assert all(alive), "a client was disconnected"
    assert gens >= 1 and app.guard.refused > 0 and sum(sent) > 3 * RATE_HZ * DURATION_S * 0.3 and app.frames > 0
    assert end <= warm * (1.0 + GROWTH_LIMIT), report
