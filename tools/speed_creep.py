"""Move a gait's speed toward a target while it keeps walking at 1, 0.5 and 0.25 ms (reflexcore.speed_creep).

Usage: python tools/speed_creep.py PRESET OUT.toml --target V [--rounds N] [--step S] [--sigma S]
       [--candidates N] [--seed K] [--h H] [--duration T] [--speed-from T0] [--tolerance V] [--threads T] [--force]
The gradient is taken once, then after every round the state goes to OUT.toml.ckpt.json (atomic JSON) and
the current point to OUT.toml; the same command continues from the checkpoint, bit for bit. Progress: one
line per round. It stops at --rounds or once the speed is within --tolerance of the target.
"""
from __future__ import annotations

import dataclasses
import shlex
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from app.cli import Parser
from app.tool_checkpoint import CheckpointError, add_settings_options, read_checkpoint, settings_from, write_checkpoint
from reflexcore.preset import PresetError, keep_earlier, load_preset, save_preset
from reflexcore.speed_creep import CreepSettings, creep_round, speed_gradient

FORMAT = "reflexgait-speed-creep-1"


def _fail(msg: str) -> int:
    print(f"speed_creep: {msg}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("preset")
    ap.add_argument("out")
    ap.add_argument("--rounds", type=int, default=100, help="total rounds (a resume runs up to this many)")
    add_settings_options(ap, CreepSettings)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--force", action="store_true", help="replace OUT without a checkpoint of this run")
    a = ap.parse_args(argv)
    if not 1 <= a.rounds <= 100000:
        return _fail(f"rounds = {a.rounds} out of range [1, 100000]")
    if a.threads is not None and not 1 <= a.threads <= 256:
        return _fail(f"threads = {a.threads} out of range [1, 256]")
    try:
        s = settings_from(a, CreepSettings)
        start = load_preset(a.preset)
    except (ValueError, PresetError, OSError) as e:
        return _fail(str(e))
    out, ckpt = Path(a.out), Path(a.out + ".ckpt.json")
    try:
        doc = read_checkpoint(ckpt, FORMAT, s.to_dict(), start.params)
        if doc is not None:
            x, v, k, g = np.array(doc["x"], float), float(doc["v"]), int(doc["round"]), np.array(doc["g"], float)
            v0, moves = float(doc["v0"]), int(doc["moves"])
            rng = np.random.default_rng()
            rng.bit_generator.state = doc["rng"]
    except CheckpointError as e:
        return _fail(str(e))
    except (KeyError, TypeError, ValueError) as e:
        return _fail(f"{ckpt}: unreadable checkpoint ({e})")
    if doc is not None:
        print(f"resuming at round {k}, speed {v:.4f} m/s")
    elif out.exists() and not a.force:
        return _fail(f"{out} exists; pass --force to replace it")
    else:
        try:
            v0, g = speed_gradient(start, start.params, s, a.threads)
        except ValueError as e:
            return _fail(str(e))
        if not np.any(g):
            return _fail("the speed gradient is 0 (every perturbed run falls): nothing to follow")
        x, v, k, moves, rng = start.params.copy(), v0, 0, 0, np.random.default_rng(s.seed)
        print(f"speed {v0:.4f} m/s at {s.timestep * 1000:g} ms, |gradient| {np.linalg.norm(g):.3f} m/s per unit")
    command = "python tools/speed_creep.py " + " ".join(shlex.quote(w) for w in (argv or sys.argv[1:]))
    try:
        while k < a.rounds and abs(v - s.target) >= s.tolerance:
            t0 = time.perf_counter()
            x, v_new, alive = creep_round(start, x, v, g, rng, s, a.threads)
            moves += alive > 0
            v, k = v_new, k + 1
            write_checkpoint(ckpt, FORMAT, s.to_dict(), start.params, round=k, x=x.tolist(), v=v, v0=v0, moves=moves,
                             g=g.tolist(), rng=rng.bit_generator.state)
            meta = keep_earlier(start.meta, "search_creep")
            meta["search_creep"] = {"command": command, "rounds": k, "moves": moves, "speed_start": v0,
                                    "speed": v, "mujoco": mujoco.__version__, **s.to_dict()}
            save_preset(dataclasses.replace(start, params=x, meta=meta), out)
            print(f"round {k}/{a.rounds}: {alive}/{s.candidates} candidates survive every step, "
                  f"speed {v:.4f} m/s ({time.perf_counter() - t0:.0f} s)", flush=True)
    except KeyboardInterrupt:
        print(f"stopped after round {k}; the same command continues", file=sys.stderr)
        return 130
    if abs(v - s.target) < s.tolerance:
        print(f"speed {v:.4f} m/s is within {s.tolerance:g} of the target {s.target:g} after round {k}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
