"""A run lasts its duration when it ends without a fall, at any time step: at a step that does not divide
the duration (0.9 ms into 3 s: 3333.3 steps) the simulation stops at the nearest whole step, which can be short of the
duration, and every survival rule (the batch's, the survival climb's, the speed creep's, the search's stage
criterion) must still count it as lasting."""
from __future__ import annotations

import dataclasses

import numpy as np

from reflexcore.evaluate import evaluate_batch
from reflexcore.preset import load_preset
from reflexcore.search import good_enough
from reflexcore.speed_creep import CreepSettings, late_speed
from reflexcore.tunability import AscentSettings, survival_score

DT, T = 0.0009, 3.0  # s: 3333.3 steps, so the run ends at its 3333rd, 0.3 ms short of T


def test_a_survivor_at_a_step_that_does_not_divide_the_duration_lasts():
    p = load_preset("walk_fwd")
    ev = evaluate_batch(p.params[None], p, duration=T, timestep=DT)
    assert ev.t_sim[0] < T - 1e-6 and ev.t_sim[0] > T - DT  # the last whole step, short of T
    assert not ev.fell[0] and ev.lasted[0]
    s = AscentSettings(pairs=2, t_end=T, late_from=1.0, v_target=1.2, v_tol=5.0)
    f, alive, _ = survival_score(p, p.params[None], s, timestep=DT)
    assert alive[0] and f[0] > 1.0 - DT / T - 1e-9
    _, alive = late_speed(p, p.params[None], CreepSettings(duration=T, speed_from=1.0, timestep=DT), DT)
    assert alive[0]
    stage = dataclasses.replace(p, objective=dataclasses.replace(p.objective, t_max=T))  # as a search's stage
    for stride in (False, True):
        ok, t_sim, _, _ = good_enough(stage, p.params, T, 0.1, stride=stride, timestep=DT)
        assert ok and t_sim < T - 1e-6, (stride, t_sim)


def test_a_fall_does_not_last():
    """The same rules on initial_mean, which falls at 0.82 s: nothing counts it as lasting."""
    p = load_preset("initial_mean")
    ev = evaluate_batch(p.params[None], p, duration=T, timestep=DT)
    assert ev.fell[0] and not ev.lasted[0]
    assert not survival_score(p, p.params[None], AscentSettings(pairs=2, t_end=T, late_from=1.0), timestep=DT)[1][0]
    stage = dataclasses.replace(p, objective=dataclasses.replace(p.objective, t_max=T))
    assert not any(good_enough(stage, p.params, T, 0.1, stride=s, timestep=DT)[0] for s in (False, True))
    assert np.isfinite(ev.t_sim[0]) and ev.t_sim[0] < 1.0
