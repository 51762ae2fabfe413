"""Which physics a simulation runs on: foot contact, activation dynamics and the start of the muscles.

The paper's engine (Hyfydy) uses Hunt-Crossley spheres with OpenSim's friction, Hyfydy's activation
dynamics and SCONE's start (activations from the controller's first output). How the joint-limit
springs are integrated (`limits`) changes no equation, only the 1 ms step's error (docs/physics.md,
"Numerics"). `pitch_assist`, a damper between the world and the trunk, is not the paper's: a search can
lower it rung by rung to carry a gait found with it onto the unassisted model (docs/physics.md). The
presets found before that physics existed ran on MuJoCo's soft contact, OpenSim's activation dynamics
and a relaxed start; a preset names the physics it was found on, so each keeps
playing on its own.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

CONTACTS = ("hunt_crossley", "mujoco")
ACTIVATIONS = ("hyfydy", "opensim")
STARTS = ("controller", "relaxed")
LIMITS = ("explicit", "implicit")
FIELDS = {"contact": CONTACTS, "activation": ACTIVATIONS, "start": STARTS, "limits": LIMITS}
MIX = "start_mix"
ASSIST = "pitch_assist"
NUMERIC = (MIX, ASSIST)  # the numeric fields
KEYS = (*FIELDS, *NUMERIC)  # every key of a [physics] table
ASSIST_MAX = 1000.0  # N m s/rad: ten times what keeps a forward hop of H0918v3 upright (docs/search-log.md)
# s: the time steps every entry point accepts (simulate, bench, optimize, the staged search). Above
# 10 ms the 10-35 ms reflex delays round to one to four steps; below 10 us a 30 s run is 3 million steps.
TIMESTEP_RANGE = (1e-5, 0.01)


class PhysicsError(ValueError):
    """An unknown contact, activation or start name; the message names the field and the choices."""


@dataclass(frozen=True)
class Physics:
    """contact: 'hunt_crossley' (reflexcore.contact) or 'mujoco' (MuJoCo's soft contact);
    activation: 'hyfydy' (da/dt = (u - a)(c1 u + c2)) or 'opensim' (tau scaled by 0.5 + 1.5 a);
    start: 'controller' (SCONE: activations from the controller's first output) or 'relaxed' (all 0.01);
    start_mix (controller start only, 0-1): the activations start at 0.01 + start_mix x (the controller's
    - 0.01), so a search can move a gait from the relaxed start (0) to SCONE's (1) in steps;
    limits: the joint-limit spring-dampers applied from the step's start state ('explicit', what every preset
    before 'implicit' was found on) or solved with the Hunt-Crossley contact, linearly implicit like its
    dampers ('implicit'; hunt_crossley contact only): with a grounded foot past its ankle limit the explicit
    damper chatters at 1 ms, every other step (docs/physics.md, "Numerics");
    pitch_assist (N m s/rad, 0 in the paper): a rotational damper on pelvis_tilt, the trunk's angle to the
    world, a torque of -pitch_assist x its rate (a hand steadying the trunk), for continuation searches."""

    contact: str = "hunt_crossley"
    activation: str = "hyfydy"
    start: str = "controller"
    start_mix: float = 1.0
    limits: str = "explicit"
    pitch_assist: float = 0.0

    def __post_init__(self) -> None:
        for name, allowed in FIELDS.items():
            v = getattr(self, name)
            if not isinstance(v, str) or v not in allowed:
                raise PhysicsError(f"physics.{name} = {v!r} unknown: one of {', '.join(allowed)}")
        m = self.start_mix
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not 0.0 <= m <= 1.0:
            raise PhysicsError(f"physics.{MIX} = {m!r} out of range [0, 1]")
        if self.start != "controller" and m != 1.0:
            raise PhysicsError(f"physics.{MIX} applies to the controller start only (start = {self.start!r})")
        if self.limits == "implicit" and self.contact != "hunt_crossley":
            raise PhysicsError("physics.limits = 'implicit' needs contact = 'hunt_crossley' (the limits are solved "
                               "with its contact)")
        object.__setattr__(self, MIX, float(m))
        b = self.pitch_assist
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not 0.0 <= b <= ASSIST_MAX:
            raise PhysicsError(f"physics.{ASSIST} = {b!r} out of range [0, {ASSIST_MAX:g}] N m s/rad")
        object.__setattr__(self, ASSIST, float(b))

    def to_dict(self) -> dict:
        """The fields; start_mix only where it is not 1 (SCONE's start), limits only where implicit and
        pitch_assist only where it is not 0, as presets before them record."""
        d = asdict(self)
        if self.start_mix == 1.0:
            del d[MIX]
        if self.pitch_assist == 0.0:
            del d[ASSIST]
        if self.limits == "explicit":
            del d["limits"]
        return d

    @property
    def label(self) -> str:
        """Short human-readable name, e.g. 'paper (hunt_crossley, hyfydy, controller start)'; ', implicit
        limits' where they are (the same physics, integrated with less error), ', pitch assist B N m s/rad'
        where there is one (then 'custom': not the paper's)."""
        same = replace(self, limits="explicit")
        kind = "paper" if same == PAPER else ("legacy" if same == LEGACY else "custom")
        mix = f" x {self.start_mix:g}" if self.start_mix != 1.0 else ""
        lim = ", implicit limits" if self.limits == "implicit" else ""
        assist = f", pitch assist {self.pitch_assist:g} N m s/rad" if self.pitch_assist else ""
        return f"{kind} ({self.contact}, {self.activation}, {self.start} start{mix}{lim}{assist})"


PAPER = Physics()                                  # what the paper ran; the default of a new search
LEGACY = Physics("mujoco", "opensim", "relaxed")   # what presets without a [physics] table were found on


def physics_from_table(table) -> Physics:
    """A Physics from a preset's [physics] table (a mapping of the three names); missing keys are PAPER's."""
    if not isinstance(table, dict):
        raise PhysicsError(f"physics must be a table with keys {', '.join(FIELDS)}")
    unknown = sorted(set(table) - set(KEYS))
    if unknown:
        raise PhysicsError(f"physics.{unknown[0]} is not a field: allowed {', '.join(KEYS)}")
    return Physics(**{k: table[k] for k in KEYS if k in table})
