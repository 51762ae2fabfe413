"""The MJCF against the reference data: geometry, masses, lengths, moment arms, contact."""
from __future__ import annotations

import re

import mujoco
import numpy as np
import pytest

from reflexcore.model import (CONTACT_SPHERES, coords_to_qpos, ground_corrected, layout, load_model,
                              lowest_sphere_height, muscle_params)
from reflexcore.names import COORDS, MUSCLES
from reflexcore.paths import model_path

# Reference data of SCONE's H0918v3, V3 variant (right leg): L_MT at q = 0 (m), moment arms r_hip, r_knee, r_ankle (m)
V3_TABLE = {
    "hamstrings": (0.4047, -0.0574, -0.0292, 0.0), "bifemsh": (0.2294, 0.0, -0.0245, 0.0),
    "glut_max": (0.2095, -0.0557, 0.0, 0.0), "iliopsoas": (0.2646, 0.0356, 0.0, 0.0),
    "rect_fem": (0.4062, 0.0409, 0.0379, 0.0), "vasti": (0.1812, 0.0, 0.0375, 0.0),
    "gastroc": (0.4504, 0.0, -0.0204, -0.0431), "soleus": (0.2906, 0.0, 0.0, -0.0418),
    "tib_ant": (0.3038, 0.0, 0.0, 0.0460),
}
# Reference data of SCONE's H0918v3 (its .osim): Fmax, l_opt, l_slack, pennation (rad)
V3_MUSCLE = {
    "hamstrings": (2594, 0.0976, 0.319, 0.2025), "bifemsh": (804, 0.1103, 0.095, 0.2147),
    "glut_max": (1944, 0.1569, 0.111, 0.3822), "iliopsoas": (2186, 0.1066, 0.152, 0.2496),
    "rect_fem": (1169, 0.0759, 0.3449, 0.2426), "vasti": (4530, 0.0993, 0.1231, 0.0785),
    "gastroc": (2241, 0.051, 0.384, 0.1728), "soleus": (3549, 0.044, 0.248, 0.4939),
    "tib_ant": (1579, 0.0683, 0.243, 0.1676),
}
MASSES = {"pelvis": 11.777, "femur_r": 9.3014, "tibia_r": 3.7075, "calcn_r": 1.25,
          "femur_l": 9.3014, "tibia_l": 3.7075, "calcn_l": 1.25, "torso": 34.2366}
HC_STAND_DEPTH = (74.5314 * 9.80665 / 4 / 408247.0) ** (2 / 3)  # m, Hunt-Crossley on 4 spheres (5.9 mm)


@pytest.fixture(scope="module")
def model():
    return load_model()


def forward(model, coords):
    d = mujoco.MjData(model)
    d.qpos[:] = coords_to_qpos(model, coords)
    mujoco.mj_forward(model, d)
    return d


def test_joint_names_and_counts(model):
    assert model.nq == 9 and model.nv == 9 and model.nu == 18 and model.ntendon == 18
    assert {model.joint(i).name for i in range(model.njnt)} == set(COORDS)
    assert [model.actuator(i).name for i in range(model.nu)] == list(MUSCLES)
    assert all(model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_TENDON for i in range(model.nu))


def test_masses_and_inertia(model):
    assert model.body_subtreemass[0] == pytest.approx(74.5314, abs=1e-9)
    for name, mass in MASSES.items():
        assert model.body(name).mass[0] == pytest.approx(mass, abs=1e-9)
    # OpenSim inertia (xx, yy, zz) maps to MuJoCo (xx, zz, yy); the sagittal one is MuJoCo's y
    assert model.body("torso").inertia == pytest.approx([1.4745, 1.4314, 0.7555])
    assert model.body("femur_r").inertia[1] == pytest.approx(0.1412)
    izz = sum(model.body(n).inertia[1] for n in MASSES)
    assert izz == pytest.approx(0.0579 + 2 * (0.1412 + 0.0511 + 0.0041) + 1.4314)


def test_muscle_params_from_model(model):
    mp = muscle_params(model)
    for side in "rl":
        for base, (fmax, lopt, lslack, pen) in V3_MUSCLE.items():
            i = mp.index(f"{base}_{side}")
            assert (mp.fmax[i], mp.lopt[i], mp.lslack[i], mp.alpha_opt[i]) == pytest.approx((fmax, lopt, lslack, pen))


@pytest.mark.parametrize("side", ["r", "l"])
def test_lengths_and_moment_arms_at_zero_pose(model, side):
    """L_MT and moment arms -dL/dq at q = 0 equal the V3 reference table to 1 mm (both legs)."""
    coords = np.zeros(9)
    coords[COORDS.index("pelvis_ty")] = 1.0
    d = forward(model, coords)
    lay = layout(model)
    for base, (lmt, rh, rk, ra) in V3_TABLE.items():
        t = model.tendon(f"{base}_{side}").id
        assert d.ten_length[t] == pytest.approx(lmt, abs=1e-3)
        for coord, r in ((f"hip_flexion_{side}", rh), (f"knee_angle_{side}", rk), (f"ankle_angle_{side}", ra)):
            j = lay.dof_adr[COORDS.index(coord)]
            h = 1e-6
            c2 = coords.copy(); c2[COORDS.index(coord)] += h
            c1 = coords.copy(); c1[COORDS.index(coord)] -= h
            dl = (forward(model, c2).ten_length[t] - forward(model, c1).ten_length[t]) / (2 * h)
            assert -dl == pytest.approx(r, abs=1e-3), (base, coord, j)


def test_body_positions_all_dof_free(model):
    """Planar forward kinematics by hand (OpenSim frames) equals MuJoCo's, all 9 DOF non-zero, both legs."""
    c = dict(pelvis_tilt=0.2, pelvis_tx=0.3, pelvis_ty=0.95, hip_flexion_r=0.5, knee_angle_r=-0.7,
             ankle_angle_r=0.2, hip_flexion_l=-0.3, knee_angle_l=-0.2, ankle_angle_l=-0.4)
    d = forward(model, np.array([c[k] for k in COORDS]))

    def rot(a):
        return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])

    pelvis = np.array([c["pelvis_tx"], c["pelvis_ty"]])
    R0 = rot(c["pelvis_tilt"])
    for s, zsign in (("r", 1), ("l", -1)):
        hip = pelvis + R0 @ [-0.0707, -0.0661]
        R1 = R0 @ rot(c[f"hip_flexion_{s}"])
        knee = hip + R1 @ [0, -0.396]
        R2 = R1 @ rot(c[f"knee_angle_{s}"])
        ankle = knee + R2 @ [0, -0.43]
        R3 = R2 @ rot(c[f"ankle_angle_{s}"])
        calcn = ankle - R3 @ [0.04877, 0.04195]
        for body, p in ((f"femur_{s}", hip), (f"tibia_{s}", knee), (f"calcn_{s}", calcn)):
            x = d.xpos[model.body(body).id]
            assert (x[0], x[2]) == pytest.approx(tuple(p), abs=1e-9), body
        # OpenSim z (right) maps to MuJoCo -y: the right leg is at negative MuJoCo y
        assert np.sign(d.xpos[model.body(f"femur_{s}").id][1]) == -zsign


def test_hip_flexion_moves_knee_forward(model):
    base = np.zeros(9); base[2] = 1.0
    flex = base.copy(); flex[COORDS.index("hip_flexion_r")] = 0.5
    kid = model.body("tibia_r").id
    assert forward(model, flex).xpos[kid][0] > forward(model, base).xpos[kid][0] + 0.1


def test_ground_correction_raises_only(model):
    q = coords_to_qpos(model, np.array([0, 0, 0.90, 0, 0, 0, 0, 0, 0.0]))
    assert lowest_sphere_height(model, q) < -0.01
    q2 = ground_corrected(model, q)
    assert lowest_sphere_height(model, q2) == pytest.approx(-0.003, abs=1e-9)
    high = coords_to_qpos(model, np.array([0, 0, 1.2, 0, 0, 0, 0, 0, 0.0]))
    assert np.array_equal(ground_corrected(model, high), high)


def rigid_model(timestep=0.001):
    """The model with every joint but pelvis_tx/ty removed: one rigid body standing on 4 spheres."""
    xml = model_path().read_text()
    xml = re.sub(r'<joint name="(pelvis_tilt|hip_flexion_.|knee_angle_.|ankle_angle_.)"[^>]*/>', "", xml)
    xml = re.sub(r"<keyframe>.*</keyframe>", "", xml, flags=re.S)
    m = mujoco.MjModel.from_xml_string(xml)
    m.opt.timestep = timestep
    return m


def sphere_bottom(m, d):
    return min(d.geom_xpos[m.geom(n).id, 2] - m.geom_size[m.geom(n).id, 0] for n in CONTACT_SPHERES)


@pytest.mark.parametrize("dt", [0.0005, 0.001, 0.002])
def test_standing_contact_force_equals_body_weight(dt):
    m = rigid_model(dt)
    d = mujoco.MjData(m)
    d.qpos[1] = 0.95
    mujoco.mj_forward(m, d)
    d.qpos[1] -= sphere_bottom(m, d)
    for _ in range(int(2.0 / dt)):
        mujoco.mj_step(m, d)
    weight = m.body_subtreemass[0] * 9.80665
    fz = -(d.sensordata[2] + d.sensordata[5])  # contact sensors report the force on the floor
    assert fz == pytest.approx(weight, rel=0.02)
    depth = -sphere_bottom(m, d)
    assert 0.5 * HC_STAND_DEPTH < depth < 1.5 * HC_STAND_DEPTH   # 4.6 mm vs Hunt-Crossley 5.9 mm
    assert abs(d.qvel[1]) < 1e-4


def test_drop_bounce():
    """0.5 m/s drop of the rigid body: peak force near Hunt-Crossley's 2368 N, heavily damped rebound."""
    m = rigid_model(0.001)
    d = mujoco.MjData(m)
    d.qpos[1] = 0.95
    mujoco.mj_forward(m, d)
    d.qpos[1] -= sphere_bottom(m, d) - 1e-4
    d.qvel[1] = -0.5
    peak, rebound, lowest = 0.0, 0.0, 0.0
    for _ in range(1000):
        mujoco.mj_step(m, d)
        peak = max(peak, -(d.sensordata[2] + d.sensordata[5]))
        rebound = max(rebound, d.qvel[1])
        lowest = min(lowest, sphere_bottom(m, d))
    assert 0.8 * 2368 < peak < 1.3 * 2368
    assert rebound < 0.5 * 0.5           # restitution below Hunt-Crossley's ~0.5 (dissipation 1 s/m at 0.5 m/s)
    assert -0.03 < lowest < 0             # no tunnelling through the floor


def test_joint_limits_come_from_the_mjcf(model):
    """Ranges and spring-dampers of the V3 .hfd (deg; Nm/rad; Nm s/rad), read from the MJCF alone."""
    from reflexcore.model import joint_limits
    v3 = {"hip_flexion": (-30, 120, 500.0, 5.0), "knee_angle": (-120, -5, 114.592, 2.86479),
          "ankle_angle": (-60, 25, 500.0, 5.0)}
    lims = joint_limits(model)
    assert len(lims) == 6
    for lim in lims:
        lo, hi, k, b = v3[lim.coord[:-2]]
        assert np.degrees([lim.lower, lim.upper]) == pytest.approx([lo, hi], abs=1e-12)
        assert (lim.stiffness, lim.damping) == (k, b)
    assert np.array_equal(layout(model).limit_table[:, 2], [lim.stiffness for lim in lims])
