"""`reflexgait` command line: serve, simulate, optimize, bench, report."""
from __future__ import annotations

import argparse
import json
import math
import sys

from reflexcore.pathway import ParameterError
from reflexcore.preset import PresetError

EXIT_USAGE = 2


class CliError(Exception):
    """A user-facing error: one line, exit status 2."""


def _positive(name: str, lo: float = 0.0, hi: float = math.inf):
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {text!r} is not a number") from None
        if not (lo < v <= hi) or not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} = {text} out of range ({lo:g}, {hi:g}]")
        return v
    return conv


# --- simulate -----------------------------------------------------------------------------------
def add_simulate(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a preset and print a summary")
    p.add_argument("preset", help="preset name (see presets/) or a preset .toml file")
    p.add_argument("--duration", type=_positive("--duration", 0, 3600), help="simulated time (s); default: the preset's t_max")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--csv", metavar="FILE", help="write the signals every 10 ms as CSV")
    p.add_argument("--rrd", metavar="FILE", help="write a Rerun recording (.rrd)")
    p.add_argument("--timestep", type=_positive("--timestep", 0, 0.01), help="physics time step (s)")
    add_physics_options(p, "default: the preset's")
    p.set_defaults(func=run_simulate)


def add_physics_options(p, default_text: str) -> None:
    """--contact, --activation, --start: the physics to run on (reflexcore.physics)."""
    from reflexcore.physics import FIELDS
    for name, choices in FIELDS.items():
        p.add_argument(f"--{name}", choices=choices, default=None, help=f"{name} ({default_text})")


def physics_of(args, base):
    """The Physics `base` with the --contact/--activation/--start given on the command line."""
    import dataclasses

    from reflexcore.physics import FIELDS
    return dataclasses.replace(base, **{k: getattr(args, k) for k in FIELDS if getattr(args, k, None) is not None})


def run_simulate(args) -> int:
    import dataclasses

    from reflexcore.preset import load_preset
    from reflexcore.simulator import DEFAULT_TIMESTEP, simulate
    from reflexcore.summary import headline, summarize

    preset = load_preset(args.preset)
    obj = preset.objective if args.duration is None else dataclasses.replace(preset.objective, t_max=args.duration)
    r = simulate(preset.params, preset.qpos_si(), preset.qvel_si(), obj.t_max, timestep=args.timestep or DEFAULT_TIMESTEP,
                 physics=physics_of(args, preset.physics))
    s = {"preset": preset.name, **summarize(r, obj)}
    if args.csv:
        from .export import write_csv
        write_csv(r, args.csv)
    if args.rrd:
        from .rerun_log import write_rrd
        write_rrd(r, args.rrd, name=preset.name)
    if args.json:
        print(json.dumps(s))
    else:
        print(f"{preset.name}: {headline(s)}")
        for k, v in s.items():
            if k != "preset":
                print(f"  {k:18s} {v if not isinstance(v, float) else f'{v:.4g}'}")
    return 0


# --- bench --------------------------------------------------------------------------------------
def add_bench(sub) -> None:
    p = sub.add_parser("bench", help="measure simulation speed")
    p.add_argument("--preset", default="walk_fwd")
    p.add_argument("--json", metavar="FILE", nargs="?", const="-", help="write one JSON object (to FILE, or stdout)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--threads", type=int, default=None, help="batch threads (default: all cores)")
    p.add_argument("--timestep", type=_positive("--timestep", 0, 0.01), default=None)
    p.add_argument("--steps", type=int, default=400, help="steps per timing window")
    p.add_argument("--repeats", type=int, default=5, help="timings per measurement (the fastest is kept)")
    p.add_argument("--no-generation", action="store_true", help="skip the CMA-ES generation timing")
    p.add_argument("--contact", choices=("both", "mujoco", "hunt_crossley"), default="both",
                   help="which contact to time (both: side by side in one run, with their ratios)")
    p.set_defaults(func=run_bench)


def run_bench(args) -> int:
    from reflexcore.bench import run_bench as bench
    from reflexcore.simulator import DEFAULT_TIMESTEP

    for name, v, lo in (("--batch-size", args.batch_size, 1), ("--steps", args.steps, 10), ("--repeats", args.repeats, 1)):
        if v < lo:
            raise CliError(f"{name} = {v} must be >= {lo}")
    if args.threads is not None and args.threads < 1:
        raise CliError(f"--threads = {args.threads} must be >= 1")
    res = bench(args.preset, timestep=args.timestep or DEFAULT_TIMESTEP, batch_size=args.batch_size,
                threads=args.threads, steps=args.steps, repeats=args.repeats, generation=not args.no_generation,
                contacts=("mujoco", "hunt_crossley") if args.contact == "both" else (args.contact,),
                progress=lambda m: print(f"bench: {m} ...", file=sys.stderr))
    if args.json:
        text = json.dumps(res)
        if args.json == "-":
            print(text)
        else:
            with open(args.json, "w") as fh:
                fh.write(text + "\n")
    if args.json != "-":
        print(f"{'preset':44s} {res['preset']}\n{'timestep':44s} {res['timestep']}")
        for contact, block in res["contacts"].items():
            for k, v in block.items():
                print(f"{contact + '.' + k:44s} {v}")
        for k, v in res.get("ratios", {}).items():
            print(f"{k:44s} {v}")
    return 0


# --- main ---------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="reflexgait", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    add_simulate(sub)
    add_bench(sub)
    for mod in ("optimize_cmd", "serve_cmd", "report_cmd"):
        try:
            m = __import__(f"app.{mod}", fromlist=["add_parser"])
        except ModuleNotFoundError as e:
            if e.name != f"app.{mod}":
                raise
            continue
        m.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (PresetError, ParameterError, CliError, FileNotFoundError) as e:
        print(f"reflexgait {args.command}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"reflexgait {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. piped into `head`
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
