"""--contact, --activation and --start: the physics a command runs on (reflexcore.physics)."""
from __future__ import annotations

import dataclasses

from reflexcore.physics import FIELDS, Physics


def add_physics_options(p, default_text: str) -> None:
    """Add --contact, --activation, --start to the argparse parser p; default_text goes into their help."""
    for name, choices in FIELDS.items():
        p.add_argument(f"--{name}", choices=choices, default=None, help=f"{name} ({default_text})")


def physics_of(args, base: Physics) -> Physics:
    """`base` with the --contact/--activation/--start given on the command line."""
    return dataclasses.replace(base, **{k: getattr(args, k) for k in FIELDS if getattr(args, k, None) is not None})
