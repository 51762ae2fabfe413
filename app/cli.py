"""`reflexgait` command line: serve, simulate, optimize, bench, report."""
from __future__ import annotations

import argparse
import json
import math
import sys

from reflexcore.pathway import ParameterError
from reflexcore.physics import TIMESTEP_RANGE
from reflexcore.preset import T_MAX_MAX, PresetError, objective_for

from .outputs import OutputError, atomic_output, check_output, write_text
from .physics_args import add_physics_options, physics_of

EXIT_USAGE = 2


class CliError(Exception):
    """A user-facing error: one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (`prog: error: message (see --help)`), exit status 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _positive(name: str, lo: float = 0.0, hi: float = math.inf, unit: str = "", lo_closed: bool = False):
    """argparse type of a finite number in (lo, hi], or [lo, hi] with lo_closed."""
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (lo <= v <= hi if lo_closed else lo < v <= hi) or not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text} out of range {'[' if lo_closed else '('}{lo:g}, {hi:g}]{unit}")
        return v
    return conv


def duration_type(flag: str = "--duration"):
    """argparse type of a simulated duration: the objective's range (0, T_MAX_MAX] s, stated once."""
    return _positive(flag, 0, T_MAX_MAX, " s")


def timestep_type(flag: str = "--timestep"):
    """argparse type of a physics time step: reflexcore.physics.TIMESTEP_RANGE (s), closed at both ends."""
    return _positive(flag, *TIMESTEP_RANGE, " s", lo_closed=True)


def add_force(p) -> None:
    p.add_argument("--force", action="store_true", help="replace output files that exist")


# --- simulate -----------------------------------------------------------------------------------
def add_simulate(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a preset and print a summary")
    p.add_argument("preset", help="preset name (see presets/) or a preset .toml file")
    p.add_argument("--duration", type=duration_type(),
                   help=f"simulated time in s, (0, {T_MAX_MAX:g}]; default: the preset's t_max")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--csv", metavar="FILE", help="write the signals every 10 ms as CSV")
    p.add_argument("--rrd", metavar="FILE", help="write a Rerun recording (.rrd)")
    p.add_argument("--timestep", type=timestep_type(), help="physics time step (s)")
    add_force(p)
    add_physics_options(p, "default: the preset's")
    p.set_defaults(func=run_simulate)


def run_simulate(args) -> int:

    from reflexcore.preset import load_preset
    from reflexcore.simulator import DEFAULT_TIMESTEP, simulate
    from reflexcore.summary import headline, summarize

    preset = load_preset(args.preset)
    csv_path = args.csv and check_output("--csv", args.csv, force=args.force)  # before the simulation
    rrd_path = args.rrd and check_output("--rrd", args.rrd, force=args.force)
    if csv_path and rrd_path and csv_path.absolute() == rrd_path.absolute():
        raise CliError(f"--csv and --rrd name the same file {csv_path}")
    obj = objective_for(preset, args.duration)
    r = simulate(preset.params, preset.qpos_si(), preset.qvel_si(), obj.t_max, timestep=args.timestep or DEFAULT_TIMESTEP,
                 physics=physics_of(args, preset.physics))
    s = {"preset": preset.name, **summarize(r, obj)}
    if args.json:  # the summary first: a failed file write below does not lose it
        print(json.dumps(s), flush=True)
    else:
        print(f"{preset.name}: {headline(s)}")
        for k, v in s.items():
            if k != "preset":
                print(f"  {k:18s} {v if not isinstance(v, float) else f'{v:.4g}'}")
        sys.stdout.flush()
    if csv_path:
        from .export import write_csv
        with atomic_output("--csv", csv_path) as tmp:
            write_csv(r, tmp)
    if rrd_path:
        with atomic_output("--rrd", rrd_path) as tmp:
            from .rerun_log import rrd_bytes
            tmp.write_bytes(rrd_bytes(r, preset.name))
    return 0


# --- bench --------------------------------------------------------------------------------------
def add_bench(sub) -> None:
    p = sub.add_parser("bench", help="measure simulation speed")
    p.add_argument("--preset", default=None, help="preset whose parameters and start every contact runs "
                   "(default: reflexcore.bench.BENCH_PRESET, the one docs/benchmarks.md was measured with)")
    p.add_argument("--json", metavar="FILE", nargs="?", const="-", help="write one JSON object (to FILE, or stdout)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--threads", type=int, default=None, help="batch threads (default: all cores)")
    p.add_argument("--timestep", type=timestep_type(), default=None)
    p.add_argument("--steps", type=int, default=400, help="steps per timing window")
    p.add_argument("--repeats", type=int, default=5, help="timings per measurement (the fastest is kept)")
    p.add_argument("--no-generation", action="store_true", help="skip the CMA-ES generation timing")
    p.add_argument("--contact", choices=("both", "mujoco", "hunt_crossley"), default="both",
                   help="which contact to time (both: side by side in one run, with their ratios)")
    add_force(p)
    p.set_defaults(func=run_bench)


def run_bench(args) -> int:
    from reflexcore.bench import BENCH_PRESET, run_bench as bench
    from reflexcore.simulator import DEFAULT_TIMESTEP

    for name, v, lo in (("--batch-size", args.batch_size, 1), ("--steps", args.steps, 10), ("--repeats", args.repeats, 1)):
        if v < lo:
            raise CliError(f"{name} = {v} must be >= {lo}")
    if args.threads is not None and args.threads < 1:
        raise CliError(f"--threads = {args.threads} must be >= 1")
    if args.json and args.json != "-":
        check_output("--json", args.json, force=args.force)
    preset = BENCH_PRESET if args.preset is None else args.preset
    res = bench(preset, timestep=args.timestep or DEFAULT_TIMESTEP, batch_size=args.batch_size,
                threads=args.threads, steps=args.steps, repeats=args.repeats, generation=not args.no_generation,
                contacts=("mujoco", "hunt_crossley") if args.contact == "both" else (args.contact,),
                progress=lambda m: print(f"bench: {m} ...", file=sys.stderr))
    if args.json:
        text = json.dumps(res)
        if args.json == "-":
            print(text)
        else:
            write_text("--json", args.json, text + "\n")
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
    parser = Parser(prog="reflexgait", description=__doc__)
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
    except (PresetError, ParameterError, CliError, OutputError, FileNotFoundError) as e:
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
