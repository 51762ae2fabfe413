"""Every plottable channel of a real record (app.ui.channels): the values are the Rollout's own,
in the stated units, right and left leg both present."""
from __future__ import annotations

import numpy as np
import pytest

from app.ui import channels
from app.ui.validation import InputError
from reflexcore.names import COORDS, MUSCLES
from reflexcore.preset import load_preset


@pytest.fixture(scope="module")
def rollout():
    from reflexcore.simulator import simulate

    p = load_preset("walk_fwd_mujoco")
    return simulate(p.params, p.qpos_si(), p.qvel_si(), 1.0)


def test_every_channel_reads_the_record(rollout):
    idx = np.arange(10, 60)
    n = 0
    for sig in channels.SIGNALS:
        for which in channels.choices(sig):
            out = channels.series(rollout, sig, which, idx)
            assert all(v.shape == (50,) and np.all(np.isfinite(v)) for _, v in out)
            n += 1
    assert n == 4 * 9 + 3 + 3 + 2 + 2
    (lr, r), (ll, left) = channels.series(rollout, "force", "GAS", idx)
    assert lr == "GAS right" and ll == "GAS left"
    assert np.array_equal(r, rollout.force[idx, MUSCLES.index("gastroc_r")])
    assert np.array_equal(left, rollout.force[idx, MUSCLES.index("gastroc_l")])
    (_, kv), _ = channels.series(rollout, "joint velocity", "knee", idx)
    assert np.allclose(kv, np.degrees(rollout.velocities[idx, COORDS.index("knee_angle_r")]))
    (_, gy), _ = channels.series(rollout, "ground reaction force", "vertical", idx)
    assert np.allclose(gy, rollout.grf[idx, 0, 1] / rollout.body_weight)
    [(label, h)] = channels.series(rollout, "centre of mass", "height", idx)
    assert label == "COM height" and np.array_equal(h, rollout.com[idx, 1])
    assert channels.unit("fibre length") == "L/l_opt" and channels.unit("joint angle") == "deg"


def test_bad_channels_are_refused():
    with pytest.raises(InputError, match="signal = 'pressure' is not one of"):
        channels.check_channel("pressure", "GLU")
    with pytest.raises(InputError, match="joint angle channel = 'GLU' is not one of: hip, knee, ankle"):
        channels.check_channel("joint angle", "GLU")
