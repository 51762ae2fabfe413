"""Pick, among draws of small parameter noise around a preset, the one nearest Winter's curve that walks
at 1, 0.5 and 0.25 ms.

Usage: python tools/pick_neighbour.py PRESET OUT.toml [--seed S] [--draws N] [--sigma X] [--curve hip]
       [--min-r R] [--t-end T] [--threads K] [--force]
Draw i is PRESET's parameters + sigma * RandomState(seed).randn(N, 71)[i], clipped to the bounds (the
draws of reflexcore.stability.neighbours). Those that last t_end seconds at all three step sizes are
ranked by their R against Winter's `curve` at the default step. With --min-r, those at or above it are
ranked instead by how many of 24 nudges of sigma (reflexcore.tunability.noise_survival, seeds 0-2) walk
t_end seconds, then by R. The best goes to OUT, its choice in meta.search_pick. One line per step size and per survivor shows progress. The draws are tiny next to a
slider's step, so the pick is the gait itself, nearer the human curve: a selection, not a search.
"""
from __future__ import annotations

import dataclasses
import shlex
import sys
from pathlib import Path

import mujoco
import numpy as np

from app.cli import Parser
from reflexcore.evaluate import evaluate_batch
from reflexcore.preset import PresetError, keep_earlier, load_preset, save_preset
from reflexcore.simulator import DEFAULT_TIMESTEP
from reflexcore.stability import neighbours
from reflexcore.summary import CURVES
from reflexcore.tunability import noise_survival, winter_r

STEPS = (DEFAULT_TIMESTEP, DEFAULT_TIMESTEP / 2, DEFAULT_TIMESTEP / 4)  # s
NUDGE_SEEDS = (0, 1, 2)  # 24 nudges; seed 0's 8 are the gait test's
RANGES = {"seed": (0, 2**31 - 1), "draws": (1, 100000), "sigma": (1e-6, 0.1), "t_end": (1.0, 3600.0)}


def _fail(msg: str) -> int:
    print(f"pick_neighbour: {msg}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("preset")
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--draws", type=int, default=192)
    ap.add_argument("--sigma", type=float, default=0.001)
    ap.add_argument("--curve", default="hip", help=f"one of {', '.join(CURVES)}")
    ap.add_argument("--min-r", type=float, default=None, help="rank the draws with R at or above this by nudges survived")
    ap.add_argument("--t-end", type=float, default=30.0)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--force", action="store_true", help="replace OUT if it exists")
    a = ap.parse_args(argv)
    for name, (lo, hi) in RANGES.items():
        v = getattr(a, name)
        if not lo <= v <= hi:
            return _fail(f"{name.replace('_', '-')} = {v} out of range [{lo:g}, {hi:g}]")
    if a.min_r is not None and not -1.0 <= a.min_r <= 1.0:
        return _fail(f"min-r = {a.min_r} out of range [-1, 1]")
    if a.curve not in CURVES:
        return _fail(f"curve = {a.curve!r} not one of {', '.join(CURVES)}")
    out = Path(a.out)
    if out.exists() and not a.force:
        return _fail(f"{out} exists; pass --force to replace it")
    try:
        start = load_preset(a.preset)
    except (ValueError, PresetError, OSError) as e:
        return _fail(str(e))
    X = neighbours(start.params, a.sigma, a.draws, a.seed)
    ok = np.arange(a.draws)
    nudged = {}
    try:
        for dt in STEPS:
            ok = ok[evaluate_batch(X[ok], start, duration=a.t_end, timestep=dt, nthread=a.threads).lasted]
            print(f"{dt * 1000:g} ms: {ok.size} of {a.draws} draws last {a.t_end:g} s", flush=True)
            if ok.size == 0:
                return _fail(f"no draw lasts {a.t_end:g} s at every step size; try other --seed or --sigma")
        R = np.nan_to_num(winter_r(start, X[ok], a.curve, a.t_end, nthread=a.threads), nan=-np.inf)
        for i, r in zip(ok, R):
            print(f"draw {i}: R {a.curve} {r:.4f}", flush=True)
        if not np.isfinite(R).any():
            return _fail(f"no surviving draw has a whole gait cycle to compare with Winter's {a.curve} curve")
        key = dict(zip(ok.tolist(), R))
        if a.min_r is not None:
            good = [i for i in key if key[i] >= a.min_r]
            if not good:
                return _fail(f"no surviving draw has R {a.curve} >= min-r = {a.min_r:g} (best {R.max():.4f})")
            for i in good:
                nudged[i] = int(noise_survival(start, X[i], a.sigma, NUDGE_SEEDS, t_end=a.t_end,
                                               nthread=a.threads).sum())
                print(f"draw {i}: {nudged[i]} of {8 * len(NUDGE_SEEDS)} nudges walk {a.t_end:g} s", flush=True)
            best = max(good, key=lambda i: (nudged[i], key[i]))
        else:
            best = max(key, key=key.get)
    except KeyboardInterrupt:
        print("stopped; nothing written", file=sys.stderr)
        return 130
    meta = keep_earlier(start.meta, "search_pick")
    meta["search_pick"] = {"command": "python tools/pick_neighbour.py " + " ".join(shlex.quote(v) for v in (argv or sys.argv[1:])),
                           "draw": best, "survivors": int(ok.size), "draws": a.draws, "sigma": a.sigma, "seed": a.seed,
                           "curve": a.curve, "R": float(key[best]), "mujoco": mujoco.__version__}
    if a.min_r is not None:
        meta["search_pick"].update(min_r=a.min_r, nudges_survived=nudged[best], nudges=8 * len(NUDGE_SEEDS))
    save_preset(dataclasses.replace(start, params=X[best], meta=meta), out)
    print(f"draw {best} (R {a.curve} {key[best]:.4f}) -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
