"""Time-step convergence of the full model: the study behind DEFAULT_TIMESTEP (README, 'Time step').

The same 2-second motion (the initial_mean preset: fixed parameters on the walking state) at dt and dt/4: joint angles within 0.5 degree and
muscle forces within 2% of F_max over the span both simulations ran.
"""
from __future__ import annotations

import numpy as np
import pytest

from reflexcore.names import COORDS, TRANSLATIONAL
from reflexcore.physics import PAPER
from reflexcore.preset import load_preset
from reflexcore.simulator import DEFAULT_TIMESTEP, simulate

ANGLES = [i for i, c in enumerate(COORDS) if c not in TRANSLATIONAL]


def differences(dt: float, duration: float = 2.0):
    p = load_preset("initial_mean")
    coarse = simulate(p.params, p.qpos_si(), p.qvel_si(), duration, timestep=dt)
    fine = simulate(p.params, p.qpos_si(), p.qvel_si(), duration, timestep=dt / 4)
    n = min(len(coarse.time), len(fine.time)) - 2   # drop the last samples around a fall
    ang = np.degrees(np.abs(coarse.coords[:n, ANGLES] - fine.coords[:n, ANGLES])).max()
    force = np.abs(coarse.force[:n] - fine.force[:n]).max()
    return coarse, fine, ang, force


@pytest.mark.slow
def test_default_timestep_converged():
    coarse, fine, ang, force = differences(DEFAULT_TIMESTEP)
    assert coarse.status == fine.status
    assert abs(coarse.t_sim - fine.t_sim) < 0.05  # the moment of a fall is the most sensitive event
    assert ang < 0.5, f"joint angles differ by {ang:.3f} deg between dt and dt/4"
    assert force < 0.02, f"muscle forces differ by {100 * force:.2f}% F_max between dt and dt/4"


@pytest.mark.slow
def test_error_shrinks_with_the_step():
    """Halving the step (2 ms -> 1 ms, each against its dt/4) makes the force error smaller."""
    *_, ang2, f2 = differences(0.002)
    *_, ang1, f1 = differences(0.001)
    assert f1 < f2


def paper_differences(dt: float, span: float = 0.5):
    """walk_fwd_mujoco's parameters on the paper's physics (Hunt-Crossley, Hyfydy, SCONE start) at dt and dt/4:
    max joint-angle (deg) and muscle-force (F_max) differences over the first `span` s."""
    p = load_preset("walk_fwd_mujoco")
    runs = [simulate(p.params, p.qpos_si(), p.qvel_si(), span, timestep=h, physics=PAPER) for h in (dt, dt / 4)]
    n = min(len(r.time) for r in runs)
    assert all(r.status == "done" for r in runs)
    ang = np.degrees(np.abs(runs[0].coords[:n, ANGLES] - runs[1].coords[:n, ANGLES])).max()
    return ang, np.abs(runs[0].force[:n] - runs[1].force[:n]).max()


@pytest.mark.slow
def test_paper_physics_converges_with_the_step():
    """On the paper's physics the default step is converged (measured at 1 ms: 0.28 deg, 2.1 % F_max over
    0.5 s) and the error shrinks with the step (2 ms: 1.1 deg, 6.2 %; 0.5 ms: 0.19 deg, 0.9 %)."""
    errs = [paper_differences(dt) for dt in (0.002, DEFAULT_TIMESTEP, 0.0005)]
    ang1, f1 = errs[1]
    assert ang1 < 0.5 and f1 < 0.03
    assert errs[0][0] > ang1 > errs[2][0] and errs[0][1] > f1 > errs[2][1]
