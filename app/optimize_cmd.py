"""`reflexgait optimize`: CMA-ES over a preset's 71 reflex parameters, with checkpoints, resume,
a Dask backend and several seeds (reflexcore.optimize does the work)."""
from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
from pathlib import Path

from reflexcore.optimize import (OptimizeError, OptimizeSettings, best_of, check_checkpoint, load_checkpoint,
                                 optimize_seeds, seed_path)
from reflexcore.physics import PAPER
from reflexcore.preset import PresetError, load_preset, resolve_preset, save_preset
from reflexcore.simulator import DEFAULT_TIMESTEP

from .outputs import OutputError, check_output
from .physics_args import SEARCH_DEFAULT, add_physics_options, physics_of, search_physics_note
from .provenance import command_line, result_preset

PROG = "reflexgait optimize"

EPILOG = """examples:
  reflexgait optimize walk_fwd --generations 200 --duration 5 --out walk_opt.toml
  reflexgait optimize walk_fwd --generations 400 --duration 5 --out walk_opt.toml --resume --force
  reflexgait optimize walk_fwd --seeds 4 --scheduler tcp://10.0.0.5:8786 --checkpoint runs/w.ckpt --out w.toml
"""


def add_parser(subparsers) -> None:
    """Add the `optimize` subcommand to an argparse subparsers object (sets func=run)."""
    d = OptimizeSettings()
    p = subparsers.add_parser(
        "optimize", help="optimise a preset's reflex parameters with CMA-ES",
        description="CMA-ES (Bunz et al. 2025, section 5) from a preset's parameters, on its objective. A "
                    "checkpoint is written after every generation (with --out and no --checkpoint: FILE's name "
                    "with .ckpt); --resume continues it with identical results. Output paths are checked "
                    "before the first generation; existing files are replaced only with --force.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("preset", metavar="PRESET", help="bundled preset name (e.g. walk_fwd) or a preset .toml file")
    p.add_argument("--generations", type=int, default=d.generations, metavar="N",
                   help=f"generation limit (default {d.generations})")
    p.add_argument("--seed", type=int, default=d.seed, metavar="S", help=f"random seed (default {d.seed})")
    p.add_argument("--sigma", type=float, default=d.sigma, help=f"initial step size (default {d.sigma})")
    p.add_argument("--popsize", type=int, default=None, metavar="N",
                   help="candidates per generation (default 4 + floor(3 ln 71) = 16)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated seconds per candidate, replaces the objective's t_max (quick searches)")
    p.add_argument("--timestep", type=float, default=DEFAULT_TIMESTEP, metavar="S",
                   help=f"simulation time step in s (default {DEFAULT_TIMESTEP})")
    p.add_argument("--out", metavar="FILE", help="write the best parameters as a preset file (with provenance)")
    p.add_argument("--checkpoint", metavar="FILE",
                   help="checkpoint file, rewritten after every generation (default with --out: OUT.ckpt)")
    p.add_argument("--resume", action="store_true", help="continue the run in the checkpoint")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --out (even the input preset) and --log, and start afresh over an "
                        "existing checkpoint")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local simulation threads (default: all cores; not used with --scheduler)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler address (tcp://host:port); generations are split over its workers")
    p.add_argument("--seeds", type=int, default=1, metavar="K",
                   help="K independent runs with seeds S, S+1, ... (checkpoints FILE.seed<N>); the best is kept")
    p.add_argument("--wall-time", type=float, default=None, metavar="S", help="stop after S seconds (per run)")
    p.add_argument("--min-progress", type=float, default=d.min_progress, metavar="R",
                   help=f"stop when the mean relative improvement per generation over --window generations "
                        f"is below R (default {d.min_progress:g}; 0 disables)")
    p.add_argument("--window", type=int, default=d.window, metavar="N",
                   help=f"window of the stop rule in generations (default {d.window})")
    add_physics_options(p, SEARCH_DEFAULT)
    p.add_argument("--log", metavar="FILE",
                   help="CSV log, one row per generation (default: next to --checkpoint, else --out, as .csv)")
    p.set_defaults(func=run)


def _err(msg) -> int:
    print(f"{PROG}: error: {msg}", file=sys.stderr)
    return 2


def _flag_message(e: ValueError) -> str:
    """'generations = 0 out of ...' -> '--generations = 0 out of ...' (settings field -> CLI flag)."""
    m = re.match(r"^([a-z_]+) = ", str(e))
    return "--" + m.group(1).replace("_", "-") + str(e)[len(m.group(1)):] if m else str(e)


def _fmt_s(s) -> str:
    if s is None or not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


def _default_log(args) -> Path | None:
    if args.log:
        return Path(args.log)
    for base in (args.checkpoint, args.out):
        if base:
            b = Path(base)
            return b.with_suffix(".csv") if b.suffix.lower() != ".csv" else b.with_name(b.name + ".log.csv")
    return None


def default_checkpoint(out: str | Path) -> Path:
    """The checkpoint kept beside --out when no --checkpoint is given: OUT with the suffix .ckpt."""
    p = Path(out)
    return p.with_suffix(".ckpt") if p.suffix.lower() != ".ckpt" else p.with_name(p.name + ".ckpt")


def run(args) -> int:
    """Run `reflexgait optimize`; 0 on success, 2 on bad input, 130 on Ctrl-C."""
    try:
        preset = load_preset(args.preset)
        found = preset.physics
        preset = dataclasses.replace(preset, physics=physics_of(args, PAPER))  # a new search: the paper's physics
        source_file = resolve_preset(args.preset)[0]
    except PresetError as e:
        return _err(e)
    settings = OptimizeSettings(generations=args.generations, seed=args.seed, sigma=args.sigma,
                                popsize=args.popsize, duration=args.duration, workers=args.workers,
                                scheduler=args.scheduler, wall_time=args.wall_time,
                                min_progress=args.min_progress, window=args.window, timestep=args.timestep)
    try:
        settings.validate()
    except ValueError as e:
        return _err(_flag_message(e))
    if args.seeds < 1:
        return _err(f"--seeds = {args.seeds} out of range [1, inf)")
    if args.resume and not (args.checkpoint or args.out):
        return _err("--resume needs --checkpoint FILE (the checkpoint to continue), or the --out FILE whose "
                    "checkpoint it continues")
    seeds = args.seeds
    log = _default_log(args)
    checkpoint = args.checkpoint or (default_checkpoint(args.out) if args.out else None)
    ckpts = [seed_path(checkpoint, settings.seed + k, seeds) for k in range(seeds)] if checkpoint else []
    try:
        if args.resume:
            present = [c for c in ckpts if c.is_file()]
            if not present:
                return _err(f"--resume: no checkpoint {ckpts[0]}" + (" (or of the other seeds)" if seeds > 1 else ""))
            for c in present:  # report a bad checkpoint before any simulation
                seed = settings.seed + ckpts.index(c)
                check_checkpoint(load_checkpoint(c), preset, _with_seed(settings, seed), c)
        else:
            existing = [c for c in ckpts if c.exists()]
            if existing and not args.force:
                return _err(f"checkpoint {existing[0]} exists: add --resume to continue it, or --force to "
                            f"start afresh over it")
    except OptimizeError as e:
        return _err(e)
    try:  # every output path, before the first generation
        if args.out:
            check_output("--out", args.out, force=args.force, protect=[source_file])
        for c in ckpts:
            check_output("--checkpoint", c, replace_ok=True)
        for k in range(seeds) if log is not None else ():
            check_output("--log", seed_path(log, settings.seed + k, seeds), force=args.force, replace_ok=args.resume)
    except OutputError as e:
        return _err(e)

    note = search_physics_note(found, preset.physics)
    if note:
        print(note, file=sys.stderr)
    command = command_line(args.preset, settings, seeds=seeds, out=args.out, checkpoint=args.checkpoint,
                           log=args.log, physics=preset.physics)
    from tqdm import tqdm
    bar = None
    last = {"generation": 0, "seed": settings.seed}

    def on_start(seed):
        nonlocal bar
        if bar is not None:
            bar.close()
            bar = None
        last.update(generation=0, seed=seed)

    def progress(ev):
        nonlocal bar
        last.update(generation=ev["generation"], seed=ev["seed"])
        if bar is None:  # created at the first event, so errors before it print cleanly
            bar = tqdm(total=settings.generations, desc=f"seed {ev['seed']}" if seeds > 1 else "optimize",
                       unit="gen", file=sys.stderr, dynamic_ncols=True,
                       bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} gen [{elapsed}{postfix}]")
        if ev["generation"] > bar.n:
            bar.update(ev["generation"] - bar.n)
        bar.set_postfix_str(f"J={ev['best']:.6g} sigma={ev['sigma']:.3g} {ev['evals_per_s']:.1f} evals/s "
                            f"ETA {_fmt_s(ev['eta_s'])}" + (f" ({ev['stop_reason']})" if ev.get("done") else ""))

    try:
        results = optimize_seeds(preset, settings, seeds, checkpoint=checkpoint, resume=args.resume,
                                 log_csv=log, progress=progress, on_start=on_start)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        if checkpoint:
            ck = seed_path(checkpoint, last["seed"], seeds)
            print(f"{PROG}: interrupted; checkpoint {ck} keeps the last finished generation "
                  f"({last['generation']}). Resume with:\n  "
                  + command_line(args.preset, settings, seeds=seeds, out=args.out, checkpoint=args.checkpoint,
                                 log=args.log, resume=True, physics=preset.physics), file=sys.stderr)
        else:
            print(f"{PROG}: interrupted; no --checkpoint was given, so there is nothing to resume", file=sys.stderr)
        return 130
    except OptimizeError as e:
        return _err(e)
    except ValueError as e:
        return _err(_flag_message(e))
    finally:
        if bar is not None:
            bar.close()

    best = best_of(results)
    print(f"best J = {best.best_cost:.10g} (seed {best.seed}, {best.generations} generations, "
          f"{best.evaluations} evaluations, {best.wall_s:.1f} s, stop: {best.stop_reason})")
    if seeds > 1:
        print("per seed: " + ", ".join(f"{r.seed}: {r.best_cost:.6g}" for r in results))
    if args.out:
        try:
            path = save_preset(result_preset(preset, results, settings, source=args.preset, command=command), args.out)
        except (PresetError, OSError) as e:
            why = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
            return _err(f"cannot write --out {args.out}: {why}; the run is kept in checkpoint "
                        f"{seed_path(checkpoint, best.seed, seeds)}: run the same command with --resume "
                        f"(and a writable --out) to write it without simulating again")
        print(f"wrote {path}")
    if checkpoint is not None:
        print(f"checkpoint {seed_path(checkpoint, best.seed, seeds)}")
    if log is not None:
        print(f"log {seed_path(log, best.seed, seeds)}")
    return 0


def _with_seed(settings: OptimizeSettings, seed: int) -> OptimizeSettings:
    import dataclasses
    return dataclasses.replace(settings, seed=seed)


__all__ = ["add_parser", "run", "PROG"]
