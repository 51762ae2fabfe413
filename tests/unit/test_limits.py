"""Joint limits solved with the Hunt-Crossley contact (Physics.limits = 'implicit'): the linearly implicit
spring-damper against its closed form, convergence to the explicit limits as the step shrinks (the same
physics), and the 1 ms chatter of the explicit ankle limit under a grounded foot that the implicit one removes."""
from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from reflexcore import contact
from reflexcore.model import contact_params, layout, load_model, sphere_chains, sphere_geoms
from reflexcore.names import COORDS
from reflexcore.preset import load_preset
from reflexcore.simulator import simulate

FINE_HOP = "docs/search-files/hop_bkw_fine.toml"


def test_two_joints_past_their_limits_get_the_implicit_spring_damper_in_closed_form():
    """Both knees past their upper limit, feet in the air: the solve's torques are the 2x2 linear system
    (I - dt E A) tau = tau_el + E (v + dt b), E = -(damping + dt stiffness), A = M^-1 on the two dofs, b the
    dofs' acceleration by every other force (qacc minus M^-1 of the last step's limit torques); no other dof
    gets a torque and qfrc_prev holds what was applied."""
    m = load_model()
    d = mujoco.MjData(m)
    lay = layout(m)
    rng = np.random.default_rng(7)
    d.qpos[:] = 0.0
    d.qpos[lay.qpos_adr[COORDS.index("pelvis_ty")]] = 1.6          # every sphere above the floor
    for c in ("knee_angle_r", "knee_angle_l"):
        d.qpos[lay.qpos_adr[COORDS.index(c)]] = 0.1                 # 5.7 deg past straight: past -5 deg
    d.qvel[:] = rng.normal(0.0, 1.0, m.nv)
    mujoco.mj_forward(m, d)
    d.qacc[:] = rng.normal(0.0, 5.0, m.nv)
    prev = rng.normal(0.0, 3.0, m.nv)
    prev0 = prev.copy()
    d.qfrc_applied[:] = 0.0
    limits = (lay.limit_qpos, lay.limit_dof, lay.limit_table)
    f = contact.add_forces(m, d, sphere_geoms(m), *sphere_chains(m), contact_params(), prev, limits=limits)
    assert np.all(f == 0)

    dt = m.opt.timestep
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    Minv = np.linalg.inv(M)
    rows = [i for i in range(len(lay.limit_dof)) if d.qpos[lay.limit_qpos[i]] > lay.limit_table[i, 1]]
    assert len(rows) == 2
    dofs = lay.limit_dof[rows]
    lo, hi, k, b = lay.limit_table[rows].T
    q = d.qpos[lay.limit_qpos[rows]]
    E = -(b + dt * k)
    acc = (d.qacc - Minv @ prev0)[dofs]
    rhs = -k * (q - hi) + E * (d.qvel[dofs] + dt * acc)
    tau = np.linalg.solve(np.eye(2) - dt * E[:, None] * Minv[np.ix_(dofs, dofs)], rhs)
    want = np.zeros(m.nv)
    want[dofs] = tau
    np.testing.assert_allclose(d.qfrc_applied, want, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(prev, want, rtol=1e-10, atol=1e-10)
    assert np.all(np.abs(tau) > 1.0)


def _max_gap(p, dt: float, t_end: float = 1.0) -> float:
    """Largest coordinate difference (rad, m) between the explicit and the implicit limits over t_end s at dt."""
    imp = dataclasses.replace(p.physics, limits="implicit")
    a = simulate(p.params, p.qpos_si(), p.qvel_si(), t_end, physics=p.physics, timestep=dt)
    b = simulate(p.params, p.qpos_si(), p.qvel_si(), t_end, physics=imp, timestep=dt)
    assert not a.fell and not b.fell
    return float(np.abs(a.coords - b.coords).max())


def test_explicit_and_implicit_limits_are_one_physics_their_gap_halves_with_the_step():
    """The fine-step hop (ankles and knees in their limits at every landing), 1 s: the two integrations of the
    limits differ by a first-order error, so their gap about halves with each halving of the step
    (measured 3.4e-3, 1.6e-3, 7.8e-4 rad at 0.25, 0.125, 0.0625 ms)."""
    p = load_preset(FINE_HOP)
    g = [_max_gap(p, dt) for dt in (0.00025, 0.000125, 0.0000625)]
    assert g[2] < 1.5e-3, g
    for a, b in zip(g, g[1:]):
        assert 1.6 < a / b < 2.6, g


def test_the_explicit_ankle_limit_chatters_at_1_ms_under_a_grounded_foot_and_the_implicit_one_does_not():
    """The fine-step hop's second landing (0.355-0.385 s): the left ankle goes past its +25 deg limit with the foot
    on the ground. At 1 ms the explicit limit damper (5 Nm s/rad on the foot's small inertia) alternates every
    step, the foot's ground force dropping to zero on every other step, and the run departs from the 0.125 ms
    one by degrees by 0.40 s; with the limit solved with the contact the force is smooth and the 1 ms run
    stays within a degree of the 0.125 ms one."""
    p = load_preset(FINE_HOP)
    ankle = COORDS.index("ankle_angle_l")

    def run(physics, dt):
        return simulate(p.params, p.qpos_si(), p.qvel_si(), 0.45, physics=physics, timestep=dt, record_dt=0.001)

    for physics, chatters in ((p.physics, True), (dataclasses.replace(p.physics, limits="implicit"), False)):
        coarse, fine = run(physics, 0.001), run(physics, 0.000125)
        w = (coarse.time >= 0.355) & (coarse.time <= 0.385)
        fz = coarse.grf[w, 1, 1]
        dropped = np.mean((fz[1:-1] == 0) & (fz[:-2] > 0) & (fz[2:] > 0))
        n = min(len(coarse.time), len(fine.time))
        late = (coarse.time[:n] >= 0.35) & (coarse.time[:n] <= 0.40)
        err = np.degrees(np.abs(coarse.coords[:n, ankle] - fine.coords[:n, ankle])[late].max())
        if chatters:
            assert dropped > 0.3 and err > 3.0, (dropped, err)
        else:
            assert dropped == 0 and err < 1.0, (dropped, err)


def test_implicit_limits_need_the_hunt_crossley_contact():
    from reflexcore.physics import Physics, PhysicsError
    with pytest.raises(PhysicsError, match="physics.limits = 'implicit' needs contact = 'hunt_crossley'"):
        Physics(contact="mujoco", limits="implicit")
