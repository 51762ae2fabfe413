"""The H0918v3 MuJoCo model: loading, coordinate mapping, muscle parameters and joint limits."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import mujoco
import numpy as np

from .names import COORDS, MUSCLES
from .paths import model_path

BODY_WEIGHT_G = 9.80665  # m/s^2, OpenSim's gravity
CONTACT_SPHERES = ("heel_r", "toe_r", "heel_l", "toe_l")
SEGMENTS = ("pelvis", "femur_r", "tibia_r", "calcn_r", "femur_l", "tibia_l", "calcn_l", "torso")
STANDING_DEPTH = 0.003  # m: deepest initial penetration of a contact sphere (deeper starts are raised to it)


@dataclass(frozen=True)
class JointLimit:
    """A one-sided spring-damper outside [lower, upper] (rad), as Hyfydy's joint_limit_stiffness."""

    coord: str
    lower: float      # rad
    upper: float      # rad
    stiffness: float  # Nm/rad
    damping: float    # Nm s/rad, applied only while beyond the limit


LIMITED_COORDS = tuple(f"{j}_{s}" for s in ("r", "l") for j in ("hip_flexion", "knee_angle", "ankle_angle"))


def joint_limits(model: mujoco.MjModel) -> tuple[JointLimit, ...]:
    """The joint limits of LIMITED_COORDS from the MJCF: each joint's range (deg, kept unlimited for
    MuJoCo) and its `limit:<coord>` numeric (stiffness Nm/rad, damping Nm s/rad); one source."""
    out = []
    for c in LIMITED_COORDS:
        lo, hi = model.jnt_range[model.joint(c).id]
        nid = model.numeric(f"limit:{c}").id
        k, b = model.numeric_data[model.numeric_adr[nid]:model.numeric_adr[nid] + 2]
        out.append(JointLimit(c, float(np.deg2rad(lo)), float(np.deg2rad(hi)), float(k), float(b)))
    return tuple(out)


@lru_cache(maxsize=None)
def _spec_xml() -> str:
    return model_path().read_text()


def load_model(timestep: float | None = None) -> mujoco.MjModel:
    """Compile models/h0918v3.xml; optionally override the time step (s)."""
    model = mujoco.MjModel.from_xml_string(_spec_xml())
    if timestep is not None:
        if not (1e-5 <= timestep <= 0.01):
            raise ValueError(f"timestep = {timestep} out of range [1e-05, 0.01] s")
        model.opt.timestep = timestep
    return model


@dataclass(frozen=True)
class Layout:
    """Index maps between the MJCF and reflexcore's arrays (COORDS, MUSCLES order)."""

    qpos_adr: np.ndarray      # (9,) qpos address of each COORD
    dof_adr: np.ndarray       # (9,) qvel address of each COORD
    tendon_id: np.ndarray     # (18,) tendon of each muscle
    actuator_id: np.ndarray   # (18,) actuator of each muscle
    sphere_geom: np.ndarray   # (4,) contact sphere geoms
    segment_body: np.ndarray  # (8,) body ids of SEGMENTS
    root_body: int            # pelvis: its subtree COM is the whole-body COM
    grf_adr: np.ndarray       # (2,) sensordata address of the right/left contact sensor (3 values each)
    limit_dof: np.ndarray     # (6,) qvel address of each LIMITED_COORDS coord
    limit_qpos: np.ndarray    # (6,) qpos address
    limit_table: np.ndarray   # (6, 4) lower, upper, stiffness, damping
    total_mass: float         # kg

    @property
    def body_weight(self) -> float:
        return self.total_mass * BODY_WEIGHT_G


def layout(model: mujoco.MjModel) -> Layout:
    jid = [model.joint(c).id for c in COORDS]
    limits = joint_limits(model)
    lim_j = [model.joint(lim.coord).id for lim in limits]
    grf = []
    for s in ("r", "l"):
        sid = model.sensor(f"grf_{s}").id
        grf.append(model.sensor_adr[sid])
    return Layout(
        qpos_adr=np.array([model.jnt_qposadr[j] for j in jid]),
        dof_adr=np.array([model.jnt_dofadr[j] for j in jid]),
        tendon_id=np.array([model.tendon(n).id for n in MUSCLES]),
        actuator_id=np.array([model.actuator(n).id for n in MUSCLES]),
        sphere_geom=sphere_geoms(model),
        segment_body=np.array([model.body(n).id for n in SEGMENTS]),
        root_body=model.body("pelvis").id,
        grf_adr=np.array(grf),
        limit_dof=np.array([model.jnt_dofadr[j] for j in lim_j]),
        limit_qpos=np.array([model.jnt_qposadr[j] for j in lim_j]),
        limit_table=np.array([[lim.lower, lim.upper, lim.stiffness, lim.damping] for lim in limits]),
        total_mass=float(model.body_subtreemass[0]),
    )


def muscle_params(model: mujoco.MjModel | None = None):
    """MuscleParams of the 18 muscles, read from the MJCF's <custom> numerics (single source: the .osim)."""
    from .muscle import MuscleParams

    model = model if model is not None else load_model()
    rows = []
    for n in MUSCLES:
        nid = model.numeric(f"muscle:{n}").id
        adr, size = model.numeric_adr[nid], model.numeric_size[nid]
        rows.append(model.numeric_data[adr:adr + size])
    a = np.array(rows, dtype=float)
    return MuscleParams(names=MUSCLES, fmax=a[:, 0].copy(), lopt=a[:, 1].copy(),
                        lslack=a[:, 2].copy(), alpha_opt=a[:, 3].copy())


def contact_params(model: mujoco.MjModel | None = None):
    """Hunt-Crossley constants of the feet from the MJCF's `contact:hunt_crossley` numeric and the
    contact spheres' radius (one source: the .osim's HuntCrossleyForce); raises ContactError if out of range."""
    from .contact import NUMERIC, ContactError, params_from_values

    model = model if model is not None else load_model()
    try:
        nid = model.numeric(NUMERIC).id
    except KeyError:
        raise ContactError(f"model has no numeric {NUMERIC!r} (regenerate it with models/build_model.py)") from None
    adr, size = model.numeric_adr[nid], model.numeric_size[nid]
    radii = {float(model.geom_size[model.geom(n).id, 0]) for n in CONTACT_SPHERES}
    if len(radii) != 1:
        raise ContactError(f"contact spheres must share one radius, have {sorted(radii)} m")
    return params_from_values(model.numeric_data[adr:adr + size], radii.pop())


def sphere_geoms(model: mujoco.MjModel) -> np.ndarray:
    """(4,) geom ids of CONTACT_SPHERES (heel_r, toe_r, heel_l, toe_l)."""
    return np.array([model.geom(n).id for n in CONTACT_SPHERES], np.int64)


def sphere_chains(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(4, nv) int: 1 where a dof moves each contact sphere's body; (nv,) int: 1 hinge, 0 slide.

    Requires one dof per joint in dof order (true of H0918v3 and its reduced test variants)."""
    if not (model.njnt == model.nv and np.array_equal(model.jnt_dofadr, np.arange(model.nv))):
        raise RuntimeError("contact Jacobians need one dof per joint in dof order")
    chain = np.zeros((len(CONTACT_SPHERES), model.nv), np.int64)
    for s, g in enumerate(sphere_geoms(model)):
        b = model.geom_bodyid[g]
        while b > 0 and model.body_dofnum[b] == 0:
            b = model.body_parentid[b]
        dof = model.body_dofadr[b] + model.body_dofnum[b] - 1 if b > 0 else -1
        while dof >= 0:
            chain[s, dof] = 1
            dof = model.dof_parentid[dof]
    hinge = (model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE).astype(np.int64)
    if not np.all((model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE) | (model.jnt_type == mujoco.mjtJoint.mjJNT_SLIDE)):
        raise RuntimeError("contact Jacobians support hinge and slide joints only")
    return chain, hinge


def coords_to_qpos(model: mujoco.MjModel, coords: np.ndarray, lay: Layout | None = None) -> np.ndarray:
    """(…, 9) OpenSim coordinates (rad, m) -> (…, nq) MuJoCo qpos. Same signs by construction."""
    lay = lay or layout(model)
    coords = np.asarray(coords, float)
    q = np.zeros(coords.shape[:-1] + (model.nq,))
    q[..., lay.qpos_adr] = coords
    return q


def qpos_to_coords(qpos: np.ndarray, lay: Layout) -> np.ndarray:
    return np.asarray(qpos)[..., lay.qpos_adr]


def lowest_sphere_height(model: mujoco.MjModel, qpos: np.ndarray, data: mujoco.MjData | None = None) -> float:
    """Height (m) of the lowest point of the contact spheres above the floor at pose qpos."""
    data = mujoco.MjData(model) if data is None else data
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    ids = [model.geom(n).id for n in CONTACT_SPHERES]
    return float(min(data.geom_xpos[i, 2] - model.geom_size[i, 0] for i in ids))


def ground_corrected(model: mujoco.MjModel, qpos: np.ndarray, depth: float = STANDING_DEPTH,
                     data: mujoco.MjData | None = None) -> np.ndarray:
    """Raise the pose so that no contact sphere sits deeper than `depth` (m) in the floor; never lower it.
    data: a scratch MjData of model to reuse (making one costs more than the kinematics)."""
    q = np.array(qpos, float)
    h = lowest_sphere_height(model, q, data)
    if h < -depth:
        q[model.jnt_qposadr[model.joint("pelvis_ty").id]] += (-depth - h)
    return q
