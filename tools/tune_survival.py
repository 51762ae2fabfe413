"""Raise a gait's survival under small parameter noise (reflexcore.tunability: antithetic ES on the mean).

Usage: python tools/tune_survival.py PRESET OUT.toml [--steps N] [--sigma S] [--pairs P] [--lr L]
       [--fine-pairs F | --both-steps] [--spread-steps N] [--seed K] [--winter-weight W --winter-curve hip] [--threads T] [--force]
After every step the state goes to OUT.toml.ckpt.json (atomic JSON) and the current mean to OUT.toml;
the same command continues from the checkpoint, bit for bit. Progress: one line per step. A start that
was itself climbed keeps its climb's provenance as meta.search_tunable_1 (then _2, ...).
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
from reflexcore.tunability import AscentSettings, ascent_step

FORMAT = "reflexgait-tune-survival-1"


def _fail(msg: str) -> int:
    print(f"tune_survival: {msg}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("preset")
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=60, help="total steps (a resume runs up to this many)")
    add_settings_options(ap, AscentSettings)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--force", action="store_true", help="replace OUT without a checkpoint of this run")
    a = ap.parse_args(argv)
    if not 1 <= a.steps <= 100000:
        return _fail(f"steps = {a.steps} out of range [1, 100000]")
    try:
        s = settings_from(a, AscentSettings)
        start = load_preset(a.preset)
    except (ValueError, PresetError, OSError) as e:
        return _fail(str(e))
    out, ckpt = Path(a.out), Path(a.out + ".ckpt.json")
    x, k = start.params.copy(), 0
    try:
        doc = read_checkpoint(ckpt, FORMAT, s.to_dict(), start.params)
        if doc is not None:
            x, k = np.array(doc["x"], float), int(doc["step"])
    except CheckpointError as e:
        return _fail(str(e))
    except (KeyError, TypeError, ValueError) as e:
        return _fail(f"{ckpt}: unreadable checkpoint ({e})")
    if doc is not None:
        print(f"resuming at step {k}")
    elif out.exists() and not a.force:
        return _fail(f"{out} exists; pass --force to replace it")
    command = "python tools/tune_survival.py " + " ".join(shlex.quote(v) for v in (argv or sys.argv[1:]))
    try:
        while k < a.steps:
            t0 = time.perf_counter()
            x, f, alive = ascent_step(start, x, k, s, a.threads)
            k += 1
            write_checkpoint(ckpt, FORMAT, s.to_dict(), start.params, step=k, x=x.tolist())
            meta = keep_earlier(start.meta, "search_tunable")  # a climbed start keeps its climb's provenance
            meta["search_tunable"] = {"command": command, "steps": k, "mujoco": mujoco.__version__, **s.to_dict()}
            save_preset(dataclasses.replace(start, params=x, meta=meta), out)
            print(f"step {k}/{a.steps}: draws walking {s.t_end:g} s {int(alive.sum())}/{alive.size}, "
                  f"mean score {f.mean():.3f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    except KeyboardInterrupt:
        print(f"stopped after step {k}; the same command continues", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
