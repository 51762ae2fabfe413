"""The batch simulator: determinism, independence from batching, delays, effort, conservation, divergence."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from reflexcore import kernel, pathway
from reflexcore.evaluate import evaluate_batch
from reflexcore.model import load_model
from reflexcore.muscle import curves_tendon
from reflexcore.names import COORDS, N_PER_LEG
from reflexcore.objective import effort_integral, effort_window
from reflexcore.preset import load_preset
from reflexcore.simulator import BatchSimulator, simulate


@pytest.fixture(scope="module")
def preset():
    return load_preset("initial_mean")


def population(preset, n, scale=0.05, seed=0):
    rng = np.random.default_rng(seed)
    return pathway.clip_vector(preset.params + scale * rng.standard_normal((n, pathway.N_PARAMS)))


def test_deterministic_bit_for_bit(preset):
    a = simulate(preset.params, preset.qpos_si(), preset.qvel_si(), 1.5)
    b = simulate(preset.params, preset.qpos_si(), preset.qvel_si(), 1.5)
    assert a.t_sim == b.t_sim and a.distance == b.distance
    assert np.array_equal(a.coords, b.coords) and np.array_equal(a.force, b.force)


def test_results_do_not_depend_on_batching_or_threads(preset):
    P = population(preset, 6)
    one = evaluate_batch(P, preset, duration=1.5, nthread=1)
    two = evaluate_batch(P, preset, duration=1.5, nthread=2)
    single = evaluate_batch(P[3:4], preset, duration=1.5, nthread=1)
    assert np.array_equal(one.cost, two.cost) and np.array_equal(one.t_sim, two.t_sim)
    assert single.cost[0] == one.cost[3]
    assert len(set(one.cost.tolist())) > 1  # the candidates really differ


def test_initial_state_is_muscle_equilibrium(preset):
    """At t = 0 every fibre is in static equilibrium: tendon force = fibre force along the tendon."""
    sim = BatchSimulator(1, nthread=1)
    sim.reset(preset.params, preset.qpos_si(), preset.qvel_si(), t_end=0.1, record_dt=None)
    mp = sim.mp
    L, a = sim.L[0], sim.act[0]
    l = L / mp.lopt
    fl = np.where((l > 0.46899) & (l < 1.80528), 1.5 * (l - 1) ** 3 - 2.75 * (l - 1) ** 2 + 1, 0.0)
    fp = np.where(l > 1, 1.08027 * (l - 1) ** 3 + 1.27368 * (l - 1) ** 2, 0.0)
    cosa = np.sqrt(1 - (mp.width / L) ** 2)
    f_fibre = a * fl + fp
    lt = sim.lmt[0] - L * cosa
    f_tendon = curves_tendon((lt - mp.lslack) / mp.lslack)
    assert np.max(np.abs(f_tendon - f_fibre * cosa)) < 1e-6
    assert np.all(a == 0.01)  # muscles start relaxed (see BatchSimulator._initial_activation)


def test_delay_lines_exact_to_one_step(preset):
    """The recorded excitation at step k equals the reference controller fed the signals of k - delay."""
    dt = 0.001
    sim = BatchSimulator(1, timestep=dt, nthread=1)
    sim.reset(preset.params, preset.qpos_si(), preset.qvel_si(), t_end=0.3, record_dt=dt)
    sim.run()
    r = sim.rollout(0)
    d = pathway.delay_steps(dt)
    assert list(d) == [15, 20, 10, 10, 15, 20, 35, 35, 35]  # HAM BF GLU ILI RF VAS GAS SOL TA (MUSCLE_BASES order)
    L, F = r.fiber_length, r.force
    for k in (0, 5, 40, 120, 250):
        u = np.empty(18)
        for t in range(N_PER_LEG):
            src = max(k - d[t], 0)  # the lines start filled with the initial signals
            ref = pathway.excitation_reference(preset.params, L[src].reshape(2, N_PER_LEG), F[src].reshape(2, N_PER_LEG))
            u[t], u[N_PER_LEG + t] = ref[0, t], ref[1, t]
        assert np.allclose(r.excitation[k], u, atol=1e-12), k


def test_effort_accumulation_matches_recorded_integral(preset):
    dt = 0.001
    sim = BatchSimulator(1, timestep=dt, nthread=1)
    t_end = 0.6
    sim.reset(preset.params, preset.qpos_si(), preset.qvel_si(), t_end=t_end, effort_window=effort_window(t_end), record_dt=dt)
    sim.run()
    r = sim.rollout(0)
    assert r.status == "done"
    assert r.effort > 0
    assert r.effort == pytest.approx(effort_integral(r.time, r.activation, t_end), rel=1e-9)


def test_momentum_conserved_without_gravity_and_floor(preset):
    """Muscles and joint limits are internal forces: with no gravity and no contact the COM moves uniformly."""
    m = load_model()
    m.opt.gravity[:] = 0
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    sim = BatchSimulator(1, nthread=1, model=m)
    v = preset.qvel_si().copy()
    coords = preset.qpos_si().copy(); coords[COORDS.index("pelvis_ty")] = 1.3
    sim.reset(preset.params, coords, v, t_end=1.0, record_dt=0.01)
    sim.run()
    r = sim.rollout(0)
    assert r.status == "done"
    assert np.abs(r.activation).max() > 0.05  # muscles really pulled
    t = r.time
    travelled = r.com[-1, 0] - r.com[0, 0]
    assert travelled > 0.5
    for j in range(2):
        fit = np.polyfit(t, r.com[:, j], 1)
        # exact in continuous time; semi-implicit Euler leaves an O(dt) drift (0.12 mm over 1 s at 1 ms)
        assert np.max(np.abs(np.polyval(fit, t) - r.com[:, j])) < 1e-3


def test_diverging_simulation_is_reported_not_raised(preset):
    v = preset.qvel_si().copy()
    v[COORDS.index("knee_angle_r")] = 100.0  # rad/s: an absurd start that blows up within a few steps
    r = simulate(preset.params, preset.qpos_si(), v, 2.0)
    assert r.status == "diverged" and r.fell and 0 < r.t_sim < 0.1
    ev = evaluate_batch(np.stack([preset.params] * 2), preset, duration=1.0, velocities=np.stack([v, preset.qvel_si()]))
    assert ev.status[0] == kernel.DIVERGED and ev.status[1] != kernel.DIVERGED
    assert np.all(np.isfinite(ev.cost))


def test_fall_ends_simulation_at_com_height(preset):
    r = simulate(preset.params, preset.qpos_si(), preset.qvel_si(), 3.0)
    assert r.status == "fell"
    assert r.t_sim < 3.0
    assert r.com[-1, 1] >= 0.5 - 0.05  # the last record is just before the COM crossed 0.5 m


def test_bad_inputs_are_rejected(preset):
    sim = BatchSimulator(1, nthread=1)
    bad = preset.params.copy(); bad[pathway.PARAM_INDEX["kL.TA.SOL"]] = 0.5
    with pytest.raises(pathway.ParameterError, match="kL.TA.SOL"):
        sim.reset(bad, preset.qpos_si(), preset.qvel_si(), t_end=1.0)
    with pytest.raises(ValueError, match="t_end"):
        sim.reset(preset.params, preset.qpos_si(), preset.qvel_si(), t_end=-1.0)
    with pytest.raises(ValueError, match="finite"):
        sim.reset(preset.params, np.full(9, np.nan), preset.qvel_si(), t_end=1.0)


def test_controller_start_sets_activations_from_the_first_output(preset):
    """SCONE's start: with every gain zero the controller's output is its offsets c, so a(0) = clip(c)."""
    from reflexcore.physics import PAPER
    rng = np.random.default_rng(5)
    p = np.zeros(pathway.N_PARAMS)
    c = rng.uniform(-0.3, 0.9, size=len(pathway.C_INDEX))
    p[pathway.C_INDEX] = c
    sim = BatchSimulator(1, nthread=1, physics=PAPER)
    sim.reset(p, preset.qpos_si(), preset.qvel_si(), t_end=0.1, record_dt=None)
    expected = np.clip(np.concatenate([c, c]), 0.01, 1.0)
    assert np.allclose(sim.act[0], expected, atol=1e-12)
    relaxed = BatchSimulator(1, nthread=1)
    relaxed.reset(p, preset.qpos_si(), preset.qvel_si(), t_end=0.1, record_dt=None)
    assert np.all(relaxed.act[0] == 0.01)



def test_a_mixed_start_blends_the_relaxed_and_the_controller_activations(preset):
    """start_mix m: a(0) = 0.01 + m (clip(c) - 0.01) with the offsets c as the controller's output (all
    gains zero), so m = 0 is the relaxed start's 0.01 and m = 1 SCONE's; the fibres follow their activations."""
    from reflexcore.physics import Physics
    rng = np.random.default_rng(6)
    p = np.zeros(pathway.N_PARAMS)
    c = rng.uniform(-0.3, 0.9, size=len(pathway.C_INDEX))
    p[pathway.C_INDEX] = c
    full = np.clip(np.concatenate([c, c]), 0.01, 1.0)
    L = {}
    for m in (0.0, 0.35, 1.0):
        sim = BatchSimulator(1, nthread=1, physics=Physics(start_mix=m))
        sim.reset(p, preset.qpos_si(), preset.qvel_si(), t_end=0.1, record_dt=None)
        assert np.allclose(sim.act[0], 0.01 + m * (full - 0.01), atol=1e-12), m
        L[m] = sim.L[0].copy()
    relaxed = BatchSimulator(1, nthread=1, physics=Physics(start="relaxed"))
    relaxed.reset(p, preset.qpos_si(), preset.qvel_si(), t_end=0.1, record_dt=None)
    assert np.allclose(relaxed.L[0], L[0.0], atol=1e-12) and not np.allclose(L[0.35], L[1.0])


def test_controller_start_converges_with_the_step():
    """The first 0.1 s from SCONE's start (walk_fwd_mujoco, paper's physics) at 1 ms against 0.25 ms: no impulsive start."""
    from reflexcore.names import TRANSLATIONAL
    from reflexcore.physics import PAPER
    p = load_preset("walk_fwd_mujoco")
    runs = [simulate(p.params, p.qpos_si(), p.qvel_si(), 0.1, timestep=dt, physics=PAPER, record_dt=0.005)
            for dt in (0.001, 0.00025)]
    ang = [i for i, c in enumerate(COORDS) if c not in TRANSLATIONAL]
    n = min(len(r.time) for r in runs)
    assert np.degrees(np.abs(runs[0].coords[:n, ang] - runs[1].coords[:n, ang])).max() < 0.5
    assert np.abs(runs[0].force[:n] - runs[1].force[:n]).max() < 0.03
    assert np.abs(runs[0].activation[:n] - runs[1].activation[:n]).max() < 0.03
