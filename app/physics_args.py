"""--contact, --activation, --start, --limits, --start-mix and --pitch-assist: the physics a command runs on
(reflexcore.physics)."""
from __future__ import annotations

import argparse
import dataclasses

from reflexcore.physics import ASSIST, ASSIST_MAX, FIELDS, KEYS, MIX, NUMERIC, Physics, PhysicsError
from reflexcore.preset import PresetError


def _in_range(hi: float, unit: str = ""):
    """An argparse type: a number in [0, hi]; anything else is refused naming the range (and unit)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = float("nan")
        if not 0.0 <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text!r} out of range [0, {hi:g}]" + (f" {unit}" if unit else ""))
        return v
    return parse


# the help of a new search's physics options: it runs on the paper's physics unless told (search_physics_note)
SEARCH_DEFAULT = "default: the paper's: hunt_crossley, hyfydy, controller, explicit, whatever the preset was found on"


def add_physics_options(p, default_text: str) -> None:
    """Add --contact, --activation, --start, --limits, --start-mix, --pitch-assist to the argparse parser p;
    default_text goes into their help."""
    for name, choices in FIELDS.items():
        p.add_argument(f"--{name}", choices=choices, default=None, help=f"{name} ({default_text})")
    p.add_argument("--start-mix", type=_in_range(1.0), default=None, dest=MIX,
                   help="0-1: activations at 0.01 + MIX x (the controller start's - 0.01); implies --start controller")
    p.add_argument("--pitch-assist", type=_in_range(ASSIST_MAX, "N m s/rad"), default=None, dest=ASSIST,
                   help=f"0-{ASSIST_MAX:g} N m s/rad: a damper steadying the trunk's pitch (not the paper's; for "
                        "continuation searches that lower it to 0)")


def physics_of(args, base: Physics) -> Physics:
    """`base` with the --contact/--activation/--start/--start-mix/--pitch-assist given on the command line; a
    start named without --start-mix is that start unblended. PresetError for --start relaxed with --start-mix."""
    given = {k: getattr(args, k) for k in (*FIELDS, ASSIST) if getattr(args, k, None) is not None}
    mix = getattr(args, MIX, None)
    if mix is not None:
        if given.get("start", "controller") != "controller":
            raise PresetError(f"--start-mix applies to the controller start, not --start {given['start']}")
        given.update(start="controller", start_mix=mix)
    elif "start" in given:
        given["start_mix"] = 1.0
    try:
        return dataclasses.replace(base, **given)
    except PhysicsError as e:  # a combination the fields refuse, e.g. --limits implicit --contact mujoco
        raise PresetError(str(e)) from None


def physics_options(physics: Physics, keys) -> list[str]:
    """The command-line options that give `physics`'s fields `keys` (the inverse of physics_of)."""
    out = []
    for k in keys:
        v = getattr(physics, k)
        out += [f"--{k.replace('_', '-')}", f"{v:g}" if k in NUMERIC else str(v)]
    return out


def search_physics_note(found: Physics, used: Physics) -> str | None:
    """One line for stderr where a new search runs on other physics than its start preset was found on (a new
    search defaults to the paper's): which fields differ and the options that keep the preset's. None if same."""
    keys = [k for k in KEYS if getattr(found, k) != getattr(used, k)]
    if not keys:
        return None
    diff = ", ".join(f"{k} {getattr(used, k)!s} (the preset's: {getattr(found, k)!s})" for k in keys)
    keep = " ".join(physics_options(found, keys))
    return (f"note: the search runs on {used.label}, not on the physics the preset was found on: {diff}; "
            f"give {keep} to search on the preset's")
