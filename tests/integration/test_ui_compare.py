"""A/B comparison: a pinned run B is drawn beside the current run A in the channel charts (app.ui.plots),
on A's time axis, and nowhere past B's own end."""
from __future__ import annotations

import numpy as np
import pytest

from reflexcore.names import MUSCLES
from reflexcore.preset import load_preset


@pytest.fixture(scope="module")
def runs():
    from reflexcore.simulator import simulate

    p = load_preset("walk_fwd_mujoco")
    a = simulate(p.params, p.qpos_si(), p.qvel_si(), 3.0)
    x = np.array(p.params, float)
    x[0] = 0.0  # another c.GLU: a different run B
    b = simulate(x, p.qpos_si(), p.qvel_si(), 2.0)
    return a, b


def test_pinned_run_is_overlaid(runs):
    import viser

    from app.ui.plots import LivePlots

    a, b = runs
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        plots = LivePlots(server)
        plots.set_channel(0, "signal", "activation")
        plots.set_channel(0, "which", "GLU")
        plots.set_reference(b)
        assert [s["label"] for s in plots.channel_plots[0].series] == [
            "t (s)", "GLU right", "GLU left", "B GLU right", "B GLU left"]
        plots.update(a, 2.5, a.body_weight)
        t, ar, al, br, bl = plots.channel_plots[0].data
        k = MUSCLES.index("glut_max_r")
        i = np.searchsorted(a.time, t)
        assert np.allclose(ar, a.activation[i, k])
        inside = t <= b.time[-1]
        j = np.searchsorted(b.time, t[inside])
        assert np.allclose(br[inside], b.activation[j, k])
        assert np.all(np.isnan(br[~inside])) and (~inside).any()
        assert not np.allclose(ar[inside], br[inside])
        plots.set_reference(None)
        assert len(plots.channel_plots[0].series) == 3
    finally:
        server.stop()
