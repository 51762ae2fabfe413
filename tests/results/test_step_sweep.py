"""The Walk Fwd row's walker as a gait of the physics at every time step from 1 to 0.5 ms
(reflexcore.step_size; docs/results.md, "Time steps")."""
from __future__ import annotations

import numpy as np

from reflexcore.preset import load_preset
from reflexcore.step_size import lasting_steps, step_sweep, sweep_steps


def test_walk_fwd_walks_30_s_at_every_step_from_1_to_0_5_ms_at_one_speed():
    """walk_fwd lasts 30 s in the walk class at all 11 steps (1, 0.95, ..., 0.5 ms), its velocity over whole
    strides within 0.05 m/s of its 1 ms value at each (measured 1.242-1.263 m/s): the walk is the physics',
    not one step size's. (run and walk_bkw_long fall at some of these steps: docs/results.md.)"""
    rows = step_sweep(load_preset("walk_fwd"), sweep_steps(11))
    assert len(lasting_steps(rows)) == 11, [(r["timestep"], r["t_sim"]) for r in rows]
    assert {r["gait"] for r in rows} == {"walk"}
    v = np.array([r["velocity"] for r in rows])
    assert np.all(np.abs(v - v[0]) < 0.05), v
