"""Hunt-Crossley contact on whole MuJoCo models: standing, drops, sliding, momentum, bad constants.

Reduced models of H0918v3 (rigid body on its four spheres) step in Python with reflexcore.contact's
compiled forces (the same code the kernel runs); the checks are against Hunt-Crossley's closed-form
impact solution, the friction law integrated by scipy, and momentum conservation.
"""
from __future__ import annotations

import dataclasses
import re

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from reflexcore import contact, kernel
from reflexcore.model import contact_params, load_model, sphere_chains, sphere_geoms
from reflexcore.names import COORDS
from reflexcore.paths import model_path
from reflexcore.physics import PAPER
from reflexcore.preset import load_preset
from reflexcore.simulator import BatchSimulator

G = 9.80665
PARAMS = contact_params()
KH = (4 / 3) * PARAMS.stiffness * np.sqrt(PARAMS.radius)  # N / m^1.5: F_n = KH d^1.5 (1 + 1.5 c d_dot)


def rigid_model(timestep=0.001, gravity=True):
    """H0918v3 with every joint but pelvis_tx/ty removed: one rigid body on 4 spheres, MuJoCo collision off."""
    xml = model_path().read_text()
    xml = re.sub(r'<joint name="(pelvis_tilt|hip_flexion_.|knee_angle_.|ankle_angle_.)"[^>]*/>', "", xml)
    xml = re.sub(r"<keyframe>.*</keyframe>", "", xml, flags=re.S)
    m = mujoco.MjModel.from_xml_string(xml)
    m.opt.timestep = timestep
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    if not gravity:
        m.opt.gravity[:] = 0
    return m


class Rig:
    """A reduced model stepped with the Hunt-Crossley forces; records the total (x, z) force per step."""

    def __init__(self, m):
        self.m, self.d = m, mujoco.MjData(m)
        self.geoms = sphere_geoms(m)
        self.chain, self.hinge = sphere_chains(m)
        self.mass = float(m.body_subtreemass[0])

    def place(self, depth, vz=0.0, vx=0.0):
        """Put the lowest sphere `depth` m into the floor with the given velocities (m/s)."""
        self.d.qpos[1] = 0.95
        mujoco.mj_forward(self.m, self.d)
        self.d.qpos[1] -= self.bottom() + depth
        self.d.qvel[0], self.d.qvel[1] = vx, vz
        mujoco.mj_forward(self.m, self.d)

    def bottom(self):
        return min(self.d.geom_xpos[g, 2] - PARAMS.radius for g in self.geoms)

    def run(self, seconds):
        rows = []
        prev = np.zeros(self.m.nv)
        for k in range(int(round(seconds / self.m.opt.timestep))):
            self.d.qfrc_applied[:] = 0
            f = contact.add_forces(self.m, self.d, self.geoms, self.chain, self.hinge, PARAMS, prev, first=k == 0)
            rows.append((f[:, 0].sum(), f[:, 1].sum(), -self.bottom(), self.d.qvel[0], self.d.qvel[1]))
            mujoco.mj_step(self.m, self.d)
        return np.array(rows)  # fx, fz, depth, vx, vz


@pytest.mark.parametrize("dt", [0.0005, 0.001, 0.002])
def test_standing_force_is_body_weight_and_depth_is_hertz(dt):
    rig = Rig(rigid_model(dt))
    rig.place(0.004)
    rec = rig.run(2.0)
    weight = rig.mass * G
    last = rec[-int(0.5 / dt):]
    assert np.max(np.abs(last[:, 1] / weight - 1)) < 2e-3
    assert np.all(rec[:, 1] > 0)                     # never leaves the floor: no chatter
    assert np.all(np.abs(rec[:, 0]) < 1e-9)          # no slip, no friction
    d_hertz = (weight / 4 / KH) ** (2 / 3)           # 4 spheres share the weight equally
    assert last[-1, 2] == pytest.approx(d_hertz, rel=2e-3)


def hc_impact(v0, mass):
    """Closed-form Hunt-Crossley impact without gravity (one sphere carrying `mass`): max depth (m),
    peak force (N) and rebound speed (m/s), from m v dv/dx = -KH x^1.5 (1 + a v), a = 1.5 c."""
    a = 1.5 * PARAMS.dissipation
    g = lambda v: v / a - np.log1p(a * v) / a ** 2       # m (g(v) - g(v0)) = -KH (2/5) x^2.5
    x_max = (2.5 * mass / KH * g(v0)) ** 0.4
    xs = np.linspace(0, x_max, 2001)[1:-1]
    v_in = np.array([brentq(lambda v: mass * (g(v) - g(v0)) + 0.4 * KH * x ** 2.5, 0, v0) for x in xs])
    v_out = np.array([brentq(lambda v: mass * (g(v) - g(v0)) + 0.4 * KH * x ** 2.5, -1 / a + 1e-12, 0) for x in xs])
    peak = max(np.max(KH * xs ** 1.5 * (1 + a * v_in)), np.max(KH * xs ** 1.5 * (1 + a * v_out)))
    rebound = -brentq(lambda v: g(v) - g(v0), -1 / a + 1e-12, -1e-12)
    return x_max, peak, rebound


def drop_errors(v0, dt):
    """Relative errors of max depth, peak force and rebound speed of a gravity-free drop at v0 (m/s)."""
    rig = Rig(rigid_model(dt, gravity=False))
    rig.place(-1e-6, vz=-v0)
    rec = rig.run(0.08)
    x_max, peak, rebound = hc_impact(v0, rig.mass / 4)
    assert 0.4 < rebound / v0 < 0.8          # Hunt-Crossley's restitution at c = 1 s/m, not MuJoCo's ~0.07
    return np.array([rec[:, 2].max() / x_max, rec[:, 1].max() / 4 / peak, rec[-1, 4] / rebound]) - 1


@pytest.mark.parametrize("v0", [0.5, 1.0])
def test_drop_converges_to_closed_form_impact(v0):
    """The rigid body hits the floor at v0 without gravity: depth, peak force and restitution converge to
    Hunt-Crossley's closed form at first order in dt (measured at 1 ms: +4 %, +4 %, +7 %)."""
    fine, coarse = drop_errors(v0, 0.0001), drop_errors(v0, 0.0002)
    assert np.all(np.abs(fine) < 0.01), fine
    assert np.all((1.8 < coarse / fine) & (coarse / fine < 2.2)), coarse / fine


def friction_decel(v):
    """dv/dt (m/s^2) of a rigid body sliding at v > 0 on its own weight by the friction law."""
    x = v / PARAMS.transition_velocity
    mu = (min(x, 1.0) * (PARAMS.dynamic_friction + 2 * (PARAMS.static_friction - PARAMS.dynamic_friction) / (1 + x * x))
          + PARAMS.viscous_friction * v)
    return -mu * G


def test_sliding_body_decelerates_by_the_friction_law():
    """A body sliding at 1 m/s on its weight: v(t) as scipy integrates dv/dt = -mu(v) g, down to creep."""
    dt = 0.0005
    rig = Rig(rigid_model(dt))
    rig.place((rig.mass * G / 4 / KH) ** (2 / 3), vx=1.0)
    rec = rig.run(0.12)
    t = np.arange(len(rec)) * dt
    ref = solve_ivp(lambda _, y: [friction_decel(y[0]) if y[0] > 0 else 0.0], (0, t[-1]), [1.0],
                    t_eval=t, rtol=1e-10, atol=1e-12, max_step=1e-4).y[0]
    moving = ref > 0.2
    assert np.max(np.abs(rec[moving, 3] - ref[moving])) < 0.01
    assert np.all(rec[:, 0] < 0)                                 # friction always against the slip
    fz = rec[:, 1]
    mu = -rec[:, 0] / fz
    assert mu.max() == pytest.approx(max(-friction_decel(v) / G for v in np.linspace(0.01, 1, 400)), rel=0.01)


@pytest.mark.parametrize("dt", [0.0005, 0.001, 0.002])
def test_full_model_on_paper_physics_is_stable(dt):
    """The full model on the paper's physics, every step recorded: no divergence, GRF free of step chatter."""
    p = load_preset("walk_fwd_mujoco")
    sim = BatchSimulator(1, timestep=dt, nthread=1, physics=PAPER)
    sim.reset(p.params, p.qpos_si(), p.qvel_si(), t_end=1.0, record_dt=dt)
    sim.run()
    r = sim.rollout(0)
    assert r.status != "diverged"
    assert r.t_sim > 0.3
    n = len(r.time) - 2
    g = r.grf[int(0.02 / dt):n] / r.body_weight                    # after the first touch-down
    assert g[:, :, 1].max() > 0.5                                  # feet really loaded
    assert np.all(g[:, :, 1] >= 0)
    # explicit friction flips by ~2 mu F_n every step (measured: 16 BW, friction sign flips in 20-50 % of steps)
    second = np.abs(g[2:] - 2 * g[1:-1] + g[:-2]).max()
    assert second < 0.6, f"GRF second difference {second:.3f} BW per step"
    fx, fz = g[:, :, 0], g[:, :, 1]
    flips = (np.sign(fx[1:]) != np.sign(fx[:-1])) & (fz[1:] > 0.05)
    assert flips.sum(axis=0).max() < 0.02 * len(fx)


def test_momentum_without_gravity_is_conserved_on_paper_physics():
    """Muscles and limits are internal: with no gravity, above the floor, the COM moves uniformly."""
    p = load_preset("walk_fwd_mujoco")
    m = load_model()
    m.opt.gravity[:] = 0
    sim = BatchSimulator(1, nthread=1, model=m, physics=PAPER)
    coords = p.qpos_si().copy(); coords[COORDS.index("pelvis_ty")] = 1.3
    sim.reset(p.params, coords, p.qvel_si(), t_end=1.0, record_dt=0.01)
    sim.run()
    r = sim.rollout(0)
    assert r.status == "done" and np.abs(r.activation).max() > 0.05
    assert np.all(r.grf == 0)
    for j in range(2):
        fit = np.polyfit(r.time, r.com[:, j], 1)
        assert np.max(np.abs(np.polyval(fit, r.time) - r.com[:, j])) < 1e-3


def test_contact_constants_out_of_range_are_refused():
    xml = model_path().read_text()
    bad = re.sub(r'(<numeric name="contact:hunt_crossley" data=")[^ ]+', r"\g<1>-5", xml)
    m = mujoco.MjModel.from_xml_string(bad)
    with pytest.raises(contact.ContactError, match=r"contact:hunt_crossley stiffness = -5.0 out of range") as e:
        BatchSimulator(1, nthread=1, model=m, physics=PAPER)
    assert "\n" not in str(e.value)
    bad_vt = re.sub(r'(<numeric name="contact:hunt_crossley" data="[^"]*) 0.15"', r'\1 0"', xml)
    with pytest.raises(contact.ContactError, match="transition_velocity"):
        contact_params(mujoco.MjModel.from_xml_string(bad_vt))


def test_lt_solve_gives_the_inverse_mass_matrix_products_at_random_poses():
    """The kernel's B1' M^-1 B2 = (L^-T B1)' D^-1 (L^-T B2) from MuJoCo's sparse factor (qLD, qLDiagInv)
    against a dense solve of mj_fullM."""
    model = load_model()
    d = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    for _ in range(5):
        d.qpos[:] = rng.normal(0.0, 0.6, model.nq)
        mujoco.mj_forward(model, d)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, d, M)
        B = rng.normal(size=(model.nv, 4))
        Z = B.copy()
        contact._lt_solve(d.qLD, model.M_rowadr.astype(np.int64), model.M_rownnz.astype(np.int64),
                          model.M_colind.astype(np.int64), model.nv, Z, 4)
        ref = B.T @ np.linalg.solve(M, B)
        assert np.allclose(Z.T @ (d.qLDiagInv[:, None] * Z), ref, rtol=0, atol=1e-10 * np.abs(ref).max())


def test_the_kernel_reads_the_factor_of_the_current_pose():
    """After a batch step the bound qLD is the factor of M at the new pose (the contact solve uses it)."""
    p = load_preset("walk_fwd_paper")
    sim = BatchSimulator(1, nthread=1, physics=PAPER)
    sim.reset(p.params, p.qpos_si(), p.qvel_si(), t_end=0.2, record_dt=None)
    sim.step(50)
    d = mujoco.MjData(sim.model)
    d.qpos[:], d.qvel[:] = sim.qpos[0], sim.qvel[0]
    mujoco.mj_forward(sim.model, d)
    assert np.allclose(sim.qLD[0], d.qLD, rtol=1e-12, atol=1e-12)
    assert np.allclose(sim.qLDiagInv[0], d.qLDiagInv, rtol=1e-12, atol=0)


@pytest.mark.parametrize("assist", [0.0, 150.0])
def test_the_pitch_assist_is_the_only_external_torque_in_flight(assist):
    """In flight without gravity, muscles and limits are internal: the whole-body angular momentum about the COM
    changes only by the assist's torque, -B x pelvis tilt rate, so H(t) - H(0) = -B (tilt(t) - tilt(0))."""
    p = load_preset("hop_fwd")
    m = load_model()
    m.opt.gravity[:] = 0
    sim = BatchSimulator(1, nthread=1, model=m, physics=dataclasses.replace(PAPER, pitch_assist=assist))
    assert m.dof_damping.max() == 0  # the caller's model is left as it was
    coords, vel = p.qpos_si().copy(), p.qvel_si().copy()
    coords[COORDS.index("pelvis_ty")] = 1.3
    vel[COORDS.index("pelvis_tilt")] = 3.0  # rad/s
    sim.reset(p.params, coords, vel, t_end=0.6, record_dt=None)
    d = mujoco.MjData(sim.model)
    joint = sim.model.joint("pelvis_tilt")
    tilt, root = joint.qposadr[0], joint.bodyid[0]

    def momentum():
        d.qpos[:], d.qvel[:] = sim.qpos[0], sim.qvel[0]
        mujoco.mj_forward(sim.model, d)
        mujoco.mj_subtreeVel(sim.model, d)
        return d.subtree_angmom[root] @ d.xaxis[joint.id], d.qpos[tilt]  # about the tilt axis, N m s

    h0, q0 = momentum()
    swings = []
    for _ in range(5):
        sim.step(100)
        h, q = momentum()
        swings.append(abs(h - h0))
        expected = -assist * (q - q0)
        assert abs(h - h0 - expected) < 0.01 * max(abs(h0), 1.0), (h - h0, expected)
    assert sim.status[0] == kernel.RUNNING and np.all(sim.cforce == 0) and np.abs(sim.act).max() > 0.05
    if assist:
        assert max(swings) > 0.2 * abs(h0)  # the assist took a fifth of the momentum or more: the check has teeth
