"""Generate models/h0918v3.xml (MJCF) from SCONE's H0918v3.osim.

Axis mapping: OpenSim (x forward, y up, z right) -> MuJoCo (x, -z, y), so MuJoCo z is up and every
hinge turns about MuJoCo (0, -1, 0) = OpenSim +z; joint angles keep OpenSim's signs and zero pose.
Run:  python models/build_model.py  (writes models/h0918v3.xml next to this file).
"""
from __future__ import annotations

import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

HERE = Path(__file__).resolve().parent
OSIM = HERE / "source" / "H0918v3.osim"
OUT = HERE / "h0918v3.xml"

# MuJoCo's soft-contact stand-in for Hunt-Crossley (k = 5e6, dissipation 1, mu 0.9), the 'mujoco'
# contact of reflexcore.physics; the 'hunt_crossley' contact reads the .osim constants instead.
CONTACT_SOLREF = "0.03 1"
CONTACT_SOLIMP = "0.3 0.95 0.02 0.5 2"
FRICTION = 0.9

# Joint limits of the V3 .hfd: range (deg), stiffness (Nm/rad), damping (Nm s/rad; the knee's from the
# .hfd, hip and ankle ours). MuJoCo's limit constraint is acceleration-based, so reflexcore applies
# these as torques itself (reflexcore.model.joint_limits): the MJCF keeps each range on its joint
# (limited="false") and the stiffness and damping in a `limit:<coordinate>` numeric.
LIMITS = {"hip": (-30.0, 120.0, 500.0, 5.0), "knee": (-120.0, -5.0, 114.592, 2.86479),
          "ankle": (-60.0, 25.0, 500.0, 5.0)}

VISUAL_RADIUS = {"pelvis": 0.06, "torso": 0.10, "femur": 0.045, "tibia": 0.035, "calcn": 0.025}


def m(v):
    """OpenSim (x, y, z) -> MuJoCo (x, -z, y)."""
    x, y, z = v
    return (x, -z, y)


def fmt(v) -> str:
    return " ".join(f"{float(c):.10g}" for c in v)


def vec(text: str):
    return tuple(float(t) for t in text.split())


def load_osim(path: Path) -> ET.Element:
    txt = path.read_text()
    txt = re.sub(r"<(/?)(\w+)::(\w+)", r"<\1\2__\3", txt)  # '::' is not valid in XML tag names
    return ET.fromstring(txt)


def parse(root: ET.Element):
    model = root.find("Model")
    bodies = {}
    for b in model.find("BodySet/objects").findall("Body"):
        name = b.get("name")
        if name == "ground":
            continue
        joint = b.find("Joint")[0] if len(b.find("Joint")) else None
        bodies[name] = {
            "mass": float(b.findtext("mass")),
            "com": vec(b.findtext("mass_center")),
            "inertia": tuple(float(b.findtext(f"inertia_{a}")) for a in ("xx", "yy", "zz")),
            "parent": joint.findtext("parent_body"),
            "joint_type": joint.tag,
            "joint_name": joint.get("name"),
            "loc_parent": vec(joint.findtext("location_in_parent")),
            "loc_child": vec(joint.findtext("location")),
            "coords": [c.get("name") for c in joint.findall("CoordinateSet/objects/Coordinate")],
        }
    muscles = []
    for mu in model.find("ForceSet/objects").findall("Millard2012EquilibriumMuscle"):
        pts = [
            (p.get("name"), p.findtext("body"), vec(p.findtext("location")))
            for p in mu.find("GeometryPath/PathPointSet/objects").findall("PathPoint")
        ]
        muscles.append({
            "name": mu.get("name"),
            "fmax": float(mu.findtext("max_isometric_force")),
            "lopt": float(mu.findtext("optimal_fiber_length")),
            "lslack": float(mu.findtext("tendon_slack_length")),
            "alpha": float(mu.findtext("pennation_angle_at_optimal")),
            "points": pts,
        })
    spheres = []
    for s in model.find("ContactGeometrySet/objects").findall("ContactSphere"):
        spheres.append((s.get("name"), s.findtext("body_name"), vec(s.findtext("location")), float(s.findtext("radius"))))
    hc = model.find("ForceSet/objects").findall("HuntCrossleyForce")
    fields = ("stiffness", "dissipation", "static_friction", "dynamic_friction", "viscous_friction")
    sets = []
    for f in hc:
        cp = f.find("HuntCrossleyForce__ContactParametersSet/objects/HuntCrossleyForce__ContactParameters")
        sets.append({t: float(cp.findtext(t)) for t in fields} | {"transition_velocity": float(f.findtext("transition_velocity"))})
    if len(sets) != 2 or sets[0] != sets[1]:
        raise ValueError("expected two HuntCrossleyForce elements (foot_r, foot_l) with equal parameters")
    contact = sets[0]
    return bodies, muscles, spheres, contact


def hunt_crossley_numeric(contact: dict) -> str:
    """The `contact:hunt_crossley` numeric: combined stiffness k = s / 2^1.5 (OpenSim: each material's
    s^(2/3) weighted by 1/2 for two equal materials), dissipation, mu_s, mu_d, mu_v, v_t (reflexcore.contact)."""
    k = contact["stiffness"] / 2 ** 1.5
    vals = (k, contact["dissipation"], contact["static_friction"], contact["dynamic_friction"],
            contact["viscous_friction"], contact["transition_velocity"])
    return " ".join(f"{v:.10g}" for v in vals)


def build(bodies, muscles, spheres, contact) -> str:
    children: dict[str, list[str]] = {}
    for n, b in bodies.items():
        children.setdefault(b["parent"], []).append(n)
    sites_by_body: dict[str, list[str]] = {}
    for mu in muscles:
        for i, (_, body, loc) in enumerate(mu["points"]):
            sites_by_body.setdefault(body, []).append(
                f'<site name="{mu["name"]}-P{i + 1}" pos="{fmt(m(loc))}" class="pathpoint"/>')
    spheres_by_body: dict[str, list[str]] = {}
    for name, body, loc, r in spheres:
        spheres_by_body.setdefault(body, []).append(
            f'<geom name="{name}" class="contact" pos="{fmt(m(loc))}" size="{r:g}"/>')

    def visual(name: str, b) -> list[str]:
        """A capsule from the joint (origin) to the distal joint or along the segment, for the viewer."""
        kind = name.split("_")[0]
        r = VISUAL_RADIUS.get(kind, 0.03)
        kids = [k for k in children.get(name, []) if k != "torso"]
        if kind == "calcn":
            a, c = (0.0, 0.0, 0.0), (0.185, 0.0, 0.0)
            lines = [f'<geom name="{name}_vis" class="visual" type="capsule" fromto="{fmt(m((0.0, 0.0, 0.0)))} {fmt(m((0.18, -0.0, 0.0)))}" size="{r:g}"/>']
            del a, c
            return lines
        if kind == "pelvis":
            return [f'<geom name="{name}_vis" class="visual" type="capsule" fromto="{fmt(m((-0.0707, -0.0661, -0.0835)))} {fmt(m((-0.0707, -0.0661, 0.0835)))}" size="{r:g}"/>']
        if kind == "torso":
            return [f'<geom name="{name}_vis" class="visual" type="capsule" fromto="{fmt(m((0.0, 0.05, 0.0)))} {fmt(m((0.0, 0.55, 0.0)))}" size="{r:g}"/>',
                    f'<geom name="head_vis" class="visual" type="sphere" pos="{fmt(m((0.0, 0.72, 0.0)))}" size="0.1"/>']
        end = bodies[kids[0]]["loc_parent"] if kids else (0.0, -0.4, 0.0)
        return [f'<geom name="{name}_vis" class="visual" type="capsule" fromto="0 0 0 {fmt(m(end))}" size="{r:g}"/>']

    def body_xml(name: str, indent: int) -> list[str]:
        b = bodies[name]
        pad = "  " * indent
        # Body frame = OpenSim body frame; the joint sits at loc_child in the child frame.
        pos = tuple(p - c for p, c in zip(b["loc_parent"], b["loc_child"]))
        ixx, iyy, izz = b["inertia"]
        lines = [f'{pad}<body name="{name}" pos="{fmt(m(pos))}">',
                 f'{pad}  <inertial pos="{fmt(m(b["com"]))}" mass="{b["mass"]:.10g}" diaginertia="{ixx:.10g} {izz:.10g} {iyy:.10g}"/>']
        jt = b["joint_type"]
        if jt == "CustomJoint":  # ground_pelvis: translations in the ground frame, then the tilt
            lines += [f'{pad}  <joint name="pelvis_tx" type="slide" axis="1 0 0"/>',
                      f'{pad}  <joint name="pelvis_ty" type="slide" axis="0 0 1"/>',
                      f'{pad}  <joint name="pelvis_tilt" type="hinge" axis="0 -1 0"/>']
        elif jt == "PinJoint":
            (coord,) = b["coords"]
            kind = coord.split("_")[0]
            lo, hi, _, _ = LIMITS[kind]
            lines.append(f'{pad}  <joint name="{coord}" type="hinge" pos="{fmt(m(b["loc_child"]))}" axis="0 -1 0" '
                         f'range="{lo:g} {hi:g}" limited="false"/>')
        elif jt == "WeldJoint":
            pass  # torso welded to the pelvis: no joint
        else:
            raise ValueError(f"unsupported joint {jt}")
        lines += [f"{pad}  {g}" for g in visual(name, b)]
        lines += [f"{pad}  {s}" for s in spheres_by_body.get(name, [])]
        lines += [f"{pad}  {s}" for s in sites_by_body.get(name, [])]
        for k in children.get(name, []):
            lines += body_xml(k, indent + 1)
        lines.append(f"{pad}</body>")
        return lines

    (root_body,) = children["ground"]
    out = [
        "<!-- Generated by models/build_model.py from models/source/H0918v3.osim (SCONE H0918v3). Do not edit by hand. -->",
        "<!-- Axes: OpenSim (x, y, z) -> MuJoCo (x, -z, y); hinges about (0 -1 0) keep OpenSim's angle signs. -->",
        "<!-- Muscles: motor actuators on spatial tendons; reflexcore.muscle computes their force (ctrl = -tendon force, N). -->",
        '<mujoco model="H0918v3">',
        '  <compiler angle="degree" autolimits="true"/>',
        '  <option timestep="0.001" gravity="0 0 -9.80665" integrator="Euler" cone="pyramidal"/>',
        "  <size memory=\"2M\"/>",
        "  <default>",
        '    <geom contype="0" conaffinity="0"/>',
        '    <default class="visual"><geom rgba="0.85 0.78 0.68 1" group="1" mass="0" density="0"/></default>',
        f'    <default class="contact"><geom type="sphere" contype="1" conaffinity="0" condim="3" friction="{FRICTION} 0.005 0.0001" '
        f'solref="{CONTACT_SOLREF}" solimp="{CONTACT_SOLIMP}" rgba="0.2 0.4 0.9 1" group="2" mass="0" density="0"/></default>',
        '    <default class="pathpoint"><site size="0.006" rgba="0.8 0.1 0.1 1" group="3"/></default>',
        '    <default class="muscle"><tendon width="0.006" rgba="0.8 0.15 0.15 1"/></default>',
        "  </default>",
        "  <asset>",
        '    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.28 0.32" rgb2="0.35 0.38 0.42" width="300" height="300" mark="edge" markrgb="0.6 0.6 0.6"/>',
        '    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.05"/>',
        "  </asset>",
        "  <worldbody>",
        '    <light pos="0 -3 4" dir="0 0.6 -0.8" directional="true"/>',
        f'    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="0" conaffinity="1" condim="3" '
        f'friction="{FRICTION} 0.005 0.0001" solref="{CONTACT_SOLREF}" solimp="{CONTACT_SOLIMP}"/>',
    ]
    out += body_xml(root_body, 2)
    out.append("  </worldbody>")
    out.append("  <tendon>")
    for mu in muscles:
        out.append(f'    <spatial name="{mu["name"]}" class="muscle">')
        out += [f'      <site site="{mu["name"]}-P{i + 1}"/>' for i in range(len(mu["points"]))]
        out.append("    </spatial>")
    out.append("  </tendon>")
    out.append("  <actuator>")
    for mu in muscles:
        out.append(f'    <motor name="{mu["name"]}" tendon="{mu["name"]}" gear="1" ctrllimited="false"/>')
    out.append("  </actuator>")
    out.append("  <sensor>")
    for side in ("r", "l"):
        out.append(f'    <contact name="grf_{side}" body1="calcn_{side}" geom2="floor" data="force" reduce="netforce" num="1"/>')
    out.append("  </sensor>")
    out.append("  <custom>")
    out.append('    <text name="source" data="SCONE H0918v3.osim (tgeijten/scone-core 6a315db7, Apache-2.0)"/>')
    for mu in muscles:
        out.append(f'    <numeric name="muscle:{mu["name"]}" data="{mu["fmax"]:.10g} {mu["lopt"]:.10g} {mu["lslack"]:.10g} {mu["alpha"]:.10g}"/>')
    out.append(f'    <numeric name="contact:hunt_crossley" data="{hunt_crossley_numeric(contact)}"/>')
    for name in sorted(bodies):
        for coord in bodies[name]["coords"] if bodies[name]["joint_type"] == "PinJoint" else ():
            _, _, k, b = LIMITS[coord.split("_")[0]]
            out.append(f'    <numeric name="limit:{coord}" data="{k:.10g} {b:.10g}"/>')
    out.append("  </custom>")
    out.append("  <keyframe>")
    out.append('    <key name="stand" qpos="0 0.94 0  0 0 0  0 0 0"/>')
    out.append("  </keyframe>")
    out.append("</mujoco>")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    OUT.write_text(build(*parse(load_osim(OSIM))))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
