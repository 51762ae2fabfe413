"""The gait-cycle chart of the Plots tab: the run's mean right-leg cycle with its spread (mean ± SD
over cycles) against the bundled human curves, with R, as `reflexgait report` computes them
(reflexcore.gait.cycle_curves, load_reference, max_xcorr; the reference kind of reflexcore.summary)."""
from __future__ import annotations

from typing import Any

import numpy as np
import viser
import viser.uplot as up

from reflexcore import gait
from reflexcore.summary import CURVES, no_cycle_reason, reference_kind

from .validation import check_choice

UNITS = {"hip": "deg", "knee": "deg", "ankle": "deg", "grf": "BW"}


def cycle_data(rollout) -> dict | None:
    """Per curve name (hip, knee, ankle, grf): cycle %, mean, mean - SD, mean + SD, human reference,
    R; plus n_cycles and the reference kind. None when the run has no complete analysed cycle."""
    g = gait.analyze(rollout.time, rollout.coords, rollout.grf, rollout.com, rollout.body_weight, rollout.fell)
    strikes = g.analysed_strikes_r
    if len(strikes) < 2:
        return None
    grf = rollout.grf[:, 0, 1]

    def curves(hs):
        return gait.cycle_curves(rollout.time, rollout.coords, grf, hs, body_weight=rollout.body_weight)
    mean = curves(strikes)
    per = [curves(strikes[i:i + 2]) for i in range(len(strikes) - 1)]
    kind = reference_kind(g.gait_class)
    ref = gait.load_reference(kind)
    out: dict[str, Any] = {"n_cycles": mean["n_cycles"], "reference": kind}
    for name, key in zip(CURVES, gait.CURVE_KEYS):
        sd = np.std([c[key] for c in per], axis=0)
        R, _ = gait.max_xcorr(mean[key], ref[key])
        out[name] = dict(pct=mean["cycle_pct"], mean=mean[key], lo=mean[key] - sd, hi=mean[key] + sd,
                         ref=ref[key], R=float(R))
    return out


class CycleChart:
    """A dropdown of the four curves and one chart; show(rollout) recomputes it (for a finished run)."""

    def __init__(self, server: viser.ViserServer):
        gui = server.gui
        self.server = server
        self.curve = "knee"
        self.data: dict | None = None
        self.reason: str | None = None
        with gui.add_folder("Gait cycle vs human", expand_by_default=False):
            self.dropdown = gui.add_dropdown("Curve", CURVES, initial_value=self.curve)
            self.note = gui.add_markdown("*waiting for the full run*")
            z = np.zeros(0)
            self.plot = gui.add_uplot((z, z, z, z, z), (
                up.Series(label="cycle (%)"),
                up.Series(label="mean", stroke="#1f77b4", width=2),
                up.Series(label="-SD", stroke="#9ecae1", width=1),
                up.Series(label="+SD", stroke="#9ecae1", width=1),
                up.Series(label="human", stroke="#222222", width=2, dash=[6, 4])),
                title="right leg, one cycle", scales={"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=True)},
                aspect=1.25)

    def set_curve(self, v: Any) -> None:
        self.curve = check_choice(v, CURVES, "curve")
        self._draw()

    def show(self, rollout) -> None:
        self.data = cycle_data(rollout) if rollout is not None else None
        self.reason = no_cycle_reason(rollout) if rollout is not None and self.data is None else None
        self._draw()

    def _draw(self) -> None:
        d = self.data
        with self.server.atomic():
            if d is None:
                z = np.zeros(0)
                self.plot.data = (z, z, z, z, z)
                self.note.content = f"*{self.reason or 'no complete gait cycle in this run'}: nothing to compare*"
                return
            c = d[self.curve]
            self.plot.data = (c["pct"], c["mean"], c["lo"], c["hi"], c["ref"])
            self.plot.title = f"{self.curve} ({UNITS[self.curve]}) · R = {c['R']:.2f}"
            self.note.content = (f"mean ± SD of {d['n_cycles']} right-leg cycles against the human "
                                 f"{'running' if d['reference'] == 'run' else 'walking'} data · "
                                 + " · ".join(f"R {k} {d[k]['R']:.2f}" for k in CURVES))
