"""Carry a gait found with a pitch assist onto the unassisted model, lowering the assist rung by rung.

Usage: python tools/assist_chain.py PRESET WORKDIR [--factor F] [--try-seconds T] [--tries K] [--seed S]
       [--sigma S] [--popsize N] [--duration T] [--floor B] [--adapt]
       python tools/assist_chain.py --replay FILE WORKDIR [--start PRESET]
PRESET lasts --duration s at its physics' pitch_assist B (reflexcore.physics; found e.g. by `reflexgait
optimize ... --pitch-assist B`). Each rung lowers B to B x F (to 0 below --floor): the gait is kept if it
already lasts there, else `reflexgait optimize` (the preset's objective, one worker) runs from it at the new B
for T s, up to K tries, each from the last try's best; the rung passes when the best lasts the whole run. A
rung that fails all its tries is cut by half as much next time ((1 + F) / 2); with --adapt a rung passed
without a try or in its first one makes the next cut twice as deep (F x F, at most down to x 0.5). State: WORKDIR/chain.json
(atomic; every try of the lineage with its seed, B and generations); the same command continues after a
stop, redoing at most the try it was in. At B = 0 WORKDIR/final.toml is the gait on the unassisted physics,
its meta.assist_chain the lineage. --replay reruns FILE's lineage from its start with each try's recorded
generations (bit for bit, as a search with a seed and a generation count is) and says whether the result is
FILE's parameters.
"""
from __future__ import annotations

import dataclasses
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from app.cli import Parser
from app.physics_args import physics_options
from reflexcore.atomic import atomic_write
from reflexcore.physics import ASSIST_MAX, FIELDS, MIX
from reflexcore.preset import Preset, PresetError, keep_earlier, load_preset, save_preset
from reflexcore.simulator import simulate

FORMAT = "reflexgait-assist-chain-1"
STEP_KEYS = ("pitch_assist", "seed", "sigma", "popsize", "duration", "generations")


def _fail(msg: str) -> int:
    print(f"assist_chain: {msg}", file=sys.stderr)
    return 2


def lasts(p: Preset, assist: float, duration: float) -> tuple[bool, float]:
    """(whether p lasts `duration` s at pitch assist `assist`, its simulated time in s)."""
    r = simulate(p.params, p.qpos_si(), p.qvel_si(), duration, record_dt=None,
                 physics=dataclasses.replace(p.physics, pitch_assist=assist))
    return r.status == "done", r.t_sim


def keep_physics(p: Preset) -> list[str]:
    """The optimize options that keep p's physics but its assist, which each try sets (a new search defaults to the
    paper's); start_mix only where it is not 1, as --start-mix implies the controller start."""
    return physics_options(p.physics, [*FIELDS, *([MIX] if p.physics.start_mix != 1.0 else [])])


def optimize(src: Path, out: Path, step: dict, wall: float | None, physics: list[str]) -> Preset:
    """One try: `reflexgait optimize` from src at step's pitch assist, by wall time (a new try) or by its
    recorded generations (a replay); returns the written preset."""
    gens = str(step["generations"]) if wall is None else "100000"
    cmd = [sys.executable, "-m", "app", "optimize", str(src), "--generations", gens, "--seed", str(step["seed"]),
           "--sigma", f"{step['sigma']:g}", "--popsize", str(step["popsize"]), "--duration", f"{step['duration']:g}",
           "--workers", "1", *physics, "--pitch-assist", f"{step['pitch_assist']:g}", "--out", str(out),
           "--checkpoint", str(out.with_suffix(".ckpt")), "--log", str(out.with_suffix(".csv")), "--force"]
    if wall is not None:
        cmd += ["--wall-time", f"{wall:g}"]
    r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"optimize from {src} failed: {(r.stderr.strip().splitlines() or ['?'])[-1]}")
    return load_preset(out)


def replay(a) -> int:
    try:
        target = load_preset(a.preset)
        chain = target.meta.get("assist_chain")
        if not isinstance(chain, dict) or not isinstance(chain.get("steps"), list) or not chain["steps"]:
            return _fail(f"{a.preset} has no meta.assist_chain.steps to replay")
        kinds = {"pitch_assist": float, "seed": int, "sigma": float, "popsize": int, "duration": float, "generations": int}
        steps = [{k: kinds[k](s[k]) for k in STEP_KEYS} for s in chain["steps"]]
        start = load_preset(a.start or chain.get("start", ""))
    except (PresetError, OSError, KeyError, TypeError, ValueError) as e:
        return _fail(f"{a.preset}: meta.assist_chain unreadable ({e})" if not isinstance(e, PresetError) else str(e))
    work = Path(a.workdir)
    if work.exists() and any(work.iterdir()):
        return _fail(f"{work} is not empty: a replay writes into a new or empty folder")
    work.mkdir(parents=True, exist_ok=True)
    src, physics = Path(a.start or chain["start"]), keep_physics(start)
    for i, step in enumerate(steps):
        out = work / f"replay{i:02d}.toml"
        try:
            p = optimize(src, out, step, None, physics)
        except (RuntimeError, PresetError, OSError) as e:
            return _fail(str(e))
        print(f"step {i + 1}/{len(steps)}: assist {step['pitch_assist']:g}, seed {step['seed']}, "
              f"{step['generations']} generations", flush=True)
        src = out
    same = np.array_equal(p.params, target.params)
    print("the replay gives the file's parameters" if same else
          f"the replay differs from the file: max |dx| = {np.abs(p.params - target.params).max():.3g}")
    return 0 if same else 1


def main(argv=None) -> int:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("preset")
    ap.add_argument("workdir")
    ap.add_argument("--replay", action="store_true", help="rerun PRESET's meta.assist_chain into WORKDIR")
    ap.add_argument("--start", default=None, help="with --replay: the lineage's start (default: as recorded)")
    ap.add_argument("--factor", type=float, default=0.85, help="each rung's assist as a fraction of the last's")
    ap.add_argument("--try-seconds", type=float, default=300.0, help="wall time of one optimize try (s)")
    ap.add_argument("--tries", type=int, default=3, help="tries per rung before the cut is halved")
    ap.add_argument("--seed", type=int, default=40000, help="the first try's seed; each try takes the next")
    ap.add_argument("--sigma", type=float, default=0.05)
    ap.add_argument("--popsize", type=int, default=16)
    ap.add_argument("--duration", type=float, default=30.0, help="s: a rung passes when the gait lasts this long")
    ap.add_argument("--floor", type=float, default=1.0, help="N m s/rad: below this the next rung is 0")
    ap.add_argument("--adapt", action="store_true", help="deepen the cut after a rung passed at the first try")
    a = ap.parse_args(argv)
    if a.replay:
        return replay(a)
    for name, v, lo, hi in (("factor", a.factor, 0.05, 0.99), ("try-seconds", a.try_seconds, 1.0, 86400.0),
                            ("tries", a.tries, 1, 100), ("sigma", a.sigma, 1e-4, 1.0), ("popsize", a.popsize, 4, 1000),
                            ("duration", a.duration, 1.0, 120.0), ("floor", a.floor, 0.0, ASSIST_MAX)):
        if not (lo <= v <= hi):
            return _fail(f"{name} = {v} out of range [{lo:g}, {hi:g}]")
    try:
        start = load_preset(a.preset)
    except (PresetError, OSError) as e:
        return _fail(str(e))
    if start.physics.pitch_assist == 0:
        return _fail(f"{a.preset} has no pitch assist (physics.pitch_assist = 0): nothing to lower")
    work = Path(a.workdir)
    state_file = work / "chain.json"
    if work.exists() and any(work.iterdir()) and not state_file.exists():
        return _fail(f"{work} holds files but no chain.json: use a new or empty folder")
    work.mkdir(parents=True, exist_ok=True)
    settings = {k: getattr(a, k) for k in ("factor", "try_seconds", "tries", "seed", "sigma", "popsize", "duration",
                                           "floor", "adapt")}
    if state_file.exists():
        try:
            st = json.loads(state_file.read_text())
        except (OSError, ValueError) as e:
            return _fail(f"{state_file}: unreadable ({e})")
        if not isinstance(st, dict) or st.get("format") != FORMAT or st.get("settings") != settings or st.get("start") != start.params.tolist():
            return _fail(f"{state_file}: another chain (other settings or start); use another WORKDIR")
        print(f"resuming at assist {st['assist']:g} ({len(st['steps'])} tries so far)")
    else:
        st = {"format": FORMAT, "settings": settings, "start": start.params.tolist(), "mujoco": mujoco.__version__,
              "assist": start.physics.pitch_assist, "current": str(Path(a.preset).resolve()), "steps": [],
              "cut": a.factor, "next_seed": a.seed}
    physics = keep_physics(start)

    def save():
        atomic_write(state_file, json.dumps(st, indent=1))

    command = "python tools/assist_chain.py " + " ".join(shlex.quote(w) for w in (argv or sys.argv[1:]))
    lineage = len(st["steps"])
    try:
        while st["assist"] > 0:
            b = st["assist"] * st["cut"]
            b = 0.0 if b < a.floor else round(b, 6)
            cur = load_preset(st["current"])
            ok, t = lasts(cur, b, a.duration)
            print(f"assist {st['assist']:g} -> {b:g}: the gait lasts {t:.2f} s there", flush=True)
            lineage = len(st["steps"])
            for k in range(a.tries):
                if ok:
                    break
                step = {"pitch_assist": b, "seed": st["next_seed"], "sigma": a.sigma, "popsize": a.popsize,
                        "duration": a.duration}
                out = work / f"a{b:g}_s{step['seed']}.toml"
                t0 = time.perf_counter()
                p = optimize(Path(st["current"]) if k == 0 else out_prev, out, {**step, "generations": 0},
                             a.try_seconds, physics)
                step["generations"] = int(p.meta["optimize"]["generations"])
                st["next_seed"] += 1
                st["steps"].append(step)
                out_prev = out
                ok, t = lasts(p, b, a.duration)
                print(f"  try {k + 1}: seed {step['seed']}, {step['generations']} generations "
                      f"({time.perf_counter() - t0:.0f} s): lasts {t:.2f} s", flush=True)
            if ok:
                tries = len(st["steps"]) - lineage
                if tries:
                    st["current"] = str(out_prev.resolve())
                deeper = a.adapt and tries <= 1
                st["assist"], st["cut"] = b, max(0.5, st["cut"] ** 2) if deeper else a.factor
            else:
                del st["steps"][lineage:]  # the failed tries are not the lineage
                st["cut"] = (1 + st["cut"]) / 2
                print(f"  rung failed; the next cut is x {st['cut']:.3f}", flush=True)
                if st["cut"] > 0.995:
                    save()
                    return _fail(f"no rung below assist {st['assist']:g} passes; stopped (state in {state_file})")
            save()
    except KeyboardInterrupt:
        del st["steps"][lineage:]  # the rung in progress is redone
        save()
        print("stopped; the same command continues", file=sys.stderr)
        return 130
    except (RuntimeError, PresetError, OSError) as e:
        del st["steps"][lineage:]
        save()
        return _fail(str(e))
    final = load_preset(st["current"])
    meta = keep_earlier(final.meta, "assist_chain")
    meta["assist_chain"] = {"command": command, "start": str(Path(a.preset)), "steps": st["steps"],
                            "mujoco": mujoco.__version__}
    out = save_preset(dataclasses.replace(final, physics=dataclasses.replace(final.physics, pitch_assist=0.0),
                                          meta=meta), work / "final.toml")
    print(f"assist 0 reached: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
