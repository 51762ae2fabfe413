"""Command line of the staged CMA-ES gait search (reflexcore.search: the recipe, its scores and stages).

Usage: python tools/staged_search.py PRESET OUT.toml [--seed S] [--workers N] [--hours H] [--workdir D] ...
Each option is a field of reflexcore.search.SearchPlan (--field-name); see that module for what they do.
"""
from __future__ import annotations

import argparse
import dataclasses
import re
import shlex
import sys

from app.cli import Parser
from app.physics_args import SEARCH_DEFAULT, add_physics_options, physics_of, search_physics_note
from reflexcore.gait import CLASSES
from reflexcore.physics import KEYS as PHYSICS_KEYS
from reflexcore.physics import PAPER
from reflexcore.preset import PresetError, load_preset
from reflexcore.search import SearchPlan, run_search
from reflexcore.simulator import DEFAULT_TIMESTEP
from reflexcore.summary import CURVES


def main(argv=None) -> int:
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("preset")
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--hours", type=float, default=1.0, help="wall-time budget of this call")
    ap.add_argument("--sigma", type=float, default=0.2)
    ap.add_argument("--popsize", type=int, default=None)
    ap.add_argument("--stages", default="3,6,12,20,30")
    ap.add_argument("--stage-generations", type=int, default=3000)
    ap.add_argument("--final-generations", type=int, default=500)
    ap.add_argument("--workdir", default=None, help="checkpoints (default: OUT's folder /search-<preset>-s<seed>)")
    ap.add_argument("--window", type=int, default=200, help="generations of the convergence rule per stage")
    ap.add_argument("--restart-sigma", type=float, default=0.1, help="initial sigma of every stage after the first, and of restarts")
    ap.add_argument("--min-sigma", type=float, default=0.01, help="restart a stage attempt whose sigma fell below this")
    ap.add_argument("--speed-fraction", type=float, default=0.5,
                    help="stage criterion, see good_enough(): a fraction of v_tgt for sv = 0 stages "
                         "(--early-v-tgt makes the lengthening stages sv = 0), m/s for sv = +-1")
    ap.add_argument("--speed-weight", type=float, default=1.0,
                    help="lengthening stages with sv = 0 rank candidates by w_vel (K |1 - v_mean/v_tgt| + 1 - t_sim/t_max) "
                         "instead of the paper's K = 1: a larger K keeps the search at the target speed rather "
                         "than trading speed for survival (see speed_shaped())")
    ap.add_argument("--refine", action="store_true",
                    help="stages do not stop at their criterion (run to --stage-generations, the sigma floor or --hours): "
                         "for refining a preset that already passes, e.g. with --robust-variants")
    ap.add_argument("--keep-at-limit", action="store_true",
                    help="a lengthening stage that reaches --stage-generations short of its criterion ends there and "
                         "the search goes on from its best, instead of restarting: a bounded search, and the way to "
                         "finish a stopped one reproducibly (the same command with --stage-generations set to the "
                         "generation its checkpoint holds)")
    ap.add_argument("--robust-variants", type=int, default=0,
                    help="also simulate this many perturbed copies of every candidate and rank by the mean score")
    ap.add_argument("--robust-aggregate", choices=("mean", "max"), default="mean",
                    help="combine the candidate's and its variants' scores by their mean or their worst")
    ap.add_argument("--robust-noise", type=float, default=0.002, help="parameter noise of the variants")
    ap.add_argument("--robust-per-candidate", action="store_true",
                    help="draw each candidate's own variants (from its parameter values) instead of one fixed set for "
                         "the whole search, which the search can learn to fit")
    ap.add_argument("--robust-state-noise", type=float, default=0.0,
                    help="also perturb each variant's initial velocities by this (m/s, rad/s; standard normal)")
    ap.add_argument("--stability-weight", type=float, default=0.0,
                    help="add this x the stride-to-stride growth of a tiny perturbation (log|Floquet multiplier|, "
                         "reflexcore.stability) to every lengthening stage's score: ranks stable cycles above lucky trajectories")
    ap.add_argument("--periodicity-weight", type=float, default=0.0,
                    help="with --stability-weight: also add this x the stride-to-stride change of the touchdown "
                         "state (reflexcore.stability.cycle_residual; 0 on a limit cycle)")
    ap.add_argument("--stability-horizon", type=float, default=0.0,
                    help="simulated time of the stability twins (s; at least the stage's t_max)")
    ap.add_argument("--early-v-tgt", type=float, default=None,
                    help="for sv = +-1 presets: run the lengthening stages with the target-speed objective "
                         "(sv = 0, this v_tgt), which rewards survival; the final stage uses the preset's objective")
    ap.add_argument("--stability-probes", type=int, default=1,
                    help="with --stability-weight: probe directions per candidate; the worst counts")
    ap.add_argument("--late-speed", type=float, default=None, metavar="T0",
                    help="sv = 0 lengthening stages rank by the COM's speed from T0 s on (the limit cycle's, what "
                         "`reflexgait simulate` reports) instead of d / max(t_sim, 2) (see speed_shaped())")
    ap.add_argument("--steady-speed", type=float, default=None, metavar="T0",
                    help="sv = 0 lengthening stages rank by the mean speed error over 1 s windows from T0 s on, so a "
                         "walker that speeds up before it falls cannot look on target by its average (see speed_shaped())")
    ap.add_argument("--stride-criterion", action="store_true",
                    help="stage criteria test the velocity over whole strides (gait analysis, as `reflexgait simulate`) "
                         "instead of d / t_max")
    ap.add_argument("--scuff-weight", type=float, default=0.0,
                    help="lengthening stages add this x the scuffs per second (foot contacts shorter than 50 ms from "
                         "1 s on) to the score: toe clearance, which the paper's contact needs")
    ap.add_argument("--knee-limit", type=float, default=None, metavar="DEG",
                    help="lengthening stages add --knee-weight x the mean excess of the peak knee angle over DEG "
                         "(OpenSim's knee_angle, > 0 hyperextended; per 0.5 s window from 1 s on) to the score, and "
                         "their criterion asks for a peak knee angle <= DEG after the first third: stance knee flexion")
    ap.add_argument("--knee-weight", type=float, default=1.0, help="score per degree of knee excess (with --knee-limit)")
    ap.add_argument("--timestep", type=float, default=DEFAULT_TIMESTEP, help="simulation time step (s)")
    ap.add_argument("--both-steps", action="store_true",
                    help="also simulate every candidate at half the time step and score the worse run; a stage "
                         "passes only at both: a gait rather than a trajectory of one step size")
    ap.add_argument("--fine-survival-only", action="store_true",
                    help="with --both-steps: the half step's run counts in the score only where it falls, so "
                         "survivors are ranked at the search's own step (its criterion still asks for both)")
    ap.add_argument("--winter-weight", type=float, default=0.0,
                    help="lengthening stages add this x (1 - R) to the score, R the recorded run's correlation with "
                         "Winter's --winter-curve (one more simulation per candidate)")
    ap.add_argument("--winter-curve", choices=CURVES, default="grf", help="the human curve of --winter-weight and --winter-min")
    ap.add_argument("--winter-min", type=float, default=None, metavar="R",
                    help="with --stride-criterion: the stage criterion also asks for R >= this")
    ap.add_argument("--stride-weight", type=float, default=0.0,
                    help="lengthening stages add this x min(|T - T*| / T*, 1) to the score, T the recorded run's mean "
                         "stride duration and T* --stride-target (one more simulation per candidate)")
    ap.add_argument("--stride-target", type=float, default=None, metavar="S",
                    help="the mean stride duration (s) --stride-weight pulls toward (the paper's Walk Bkw: 0.69)")
    ap.add_argument("--stride-max", type=float, default=None, metavar="S",
                    help="with --stride-criterion: the stage criterion also asks for a mean stride duration <= S")
    ap.add_argument("--class-weight", type=float, default=0.0,
                    help="lengthening stages add this x the recorded run's distance from the centre of --class-target "
                         "(gait.class_error: phase, flight, double support; one more simulation per candidate)")
    ap.add_argument("--class-target", choices=CLASSES, default=None,
                    help="the gait class of --class-weight and --class-criterion")
    ap.add_argument("--class-criterion", action="store_true",
                    help="with --stride-criterion: the stage criterion also asks for the gait class --class-target")
    add_physics_options(ap, SEARCH_DEFAULT)
    a = ap.parse_args(argv)
    try:
        found = load_preset(a.preset)
        start = dataclasses.replace(found, physics=physics_of(a, PAPER))  # a new search
        stages = [float(x) for x in a.stages.split(",")]
    except (PresetError, ValueError) as e:
        ap.error(str(e))
    fields = {k: v for k, v in vars(a).items() if k not in ("preset", "out", "workdir", "stages", *PHYSICS_KEYS)}
    plan = SearchPlan(stages=stages, **fields)
    try:
        plan.validate(start)
    except ValueError as e:  # field names -> the options that set them
        names = {f.name for f in dataclasses.fields(SearchPlan)}
        ap.error(re.sub(r"\b[a-z]+(?:_[a-z0-9]+)+\b|\b[a-z]+\b(?= = )",
                        lambda m: "--" + m.group(0).replace("_", "-") if m.group(0) in names else m.group(0), str(e)))
    note = search_physics_note(found.physics, start.physics)
    if note:
        print(note, file=sys.stderr)
    command = "python tools/staged_search.py " + " ".join(shlex.quote(x) for x in (argv or sys.argv[1:]))
    return run_search(start, a.out, plan, work=a.workdir, command=command)


if __name__ == "__main__":
    sys.exit(main())
