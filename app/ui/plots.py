"""Live uPlot charts of the played-back record: two charts of any channel (app.ui.channels), muscle
activations (chosen muscles), vertical GRF of both feet in body weights, and joint angles; each
shows the last `window_s` seconds up to the playback time."""
from __future__ import annotations

from typing import Any

import numpy as np
import viser
import viser.uplot as up

from reflexcore.names import COORDS, MUSCLE_BASES, MUSCLES
from reflexcore.pathway import KEY_OF_BASE, short_repr

from . import channels
from .validation import InputError, check_choice, check_number

WINDOW_S = 4.0    # s of history shown by default (about three strides of walking)
WINDOW_RANGE = (0.5, 60.0)  # s
SIDE_STYLE = {0: ("#1f77b4", []), 1: ("#e6550d", [6, 3])}  # right: blue solid; left: orange dashed
B_STYLE = {0: ("#9e9e9e", []), 1: ("#bdbdbd", [6, 3])}  # the pinned run B: greys, same dashes
CHANNEL_DEFAULTS = (("activation", "SOL"), ("joint angle", "knee"))
ASPECT = 1.25     # width / height of a chart
MAX_POINTS = 400  # samples per series sent to the browser (decimated)
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#17becf")
DEFAULT_MUSCLES = ("GLU", "VAS", "GAS", "SOL", "TA")
JOINTS = ("hip_flexion", "knee_angle", "ankle_angle")
LEGS = {"right": "r", "left": "l"}


def window(time: np.ndarray, t: float, span: float = WINDOW_S, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of the record samples in [t - span, t], decimated to at most max_points."""
    if len(time) == 0:
        return np.zeros(0, np.int64)
    j = int(np.searchsorted(time, t, side="right"))
    i = int(np.searchsorted(time, t - span, side="left"))
    idx = np.arange(i, max(j, i))
    if len(idx) > max_points:
        idx = idx[np.linspace(0, len(idx) - 1, max_points).round().astype(np.int64)]
    return idx


def _x_scale() -> dict:
    return {"x": up.Scale(time=False, auto=True)}


class LivePlots:
    """The three charts and the muscle chooser; update(rollout, t) redraws them."""

    def __init__(self, server: viser.ViserServer):
        self.server = server
        gui = server.gui
        self.leg = "right"
        self.window_s = WINDOW_S
        self.reference = None  # a pinned Rollout drawn beside the current one (A/B)
        self.shown = {k: (k in DEFAULT_MUSCLES) for k in (KEY_OF_BASE[b] for b in MUSCLE_BASES)}
        self.window = gui.add_number("Window (s)", WINDOW_S, min=WINDOW_RANGE[0], max=WINDOW_RANGE[1], step=0.5,
                                     hint="seconds of the record shown, up to the playback time")
        self.channel = []  # per channel chart: [signal, which]
        self.channel_dd = []
        self.channel_plots = []
        for k, (sig, which) in enumerate(CHANNEL_DEFAULTS):
            with gui.add_folder(f"Channel {'AB'[k]}", expand_by_default=True):
                sd = gui.add_dropdown("Signal", channels.SIGNALS, initial_value=sig)
                wd = gui.add_dropdown("Which", channels.choices(sig), initial_value=which)
                plot = gui.add_uplot((np.zeros(0), np.zeros(0), np.zeros(0)), self._channel_series(sig, which),
                                     title=self._channel_title(sig, which),
                                     scales={**_x_scale(), "y": up.Scale(auto=True)}, aspect=ASPECT)
            self.channel.append([sig, which])
            self.channel_dd.append((sd, wd))
            self.channel_plots.append(plot)
        with gui.add_folder("Muscles shown", expand_by_default=False):
            self.leg_dd = gui.add_dropdown("leg", tuple(LEGS), initial_value=self.leg)
            self.checks = {k: gui.add_checkbox(k, initial_value=v, hint=f"plot the activation of {k}")
                           for k, v in self.shown.items()}
        empty = (np.zeros(0), *[np.zeros(0)] * len(MUSCLE_BASES))
        self.act = gui.add_uplot(empty, self._act_series(), title="Activation", scales={
            **_x_scale(), "y": up.Scale(auto=False, range=(0.0, 1.0))}, aspect=ASPECT)
        self.grf = gui.add_uplot((np.zeros(0), np.zeros(0), np.zeros(0)), (
            up.Series(label="t (s)"), up.Series(label="right (BW)", stroke="#2ca02c", width=1.5),
            up.Series(label="left (BW)", stroke="#ff7f0e", width=1.5)),
            title="Vertical GRF (body weights)", scales={**_x_scale(), "y": up.Scale(auto=True)}, aspect=ASPECT)
        self.ang = gui.add_uplot((np.zeros(0),) + tuple(np.zeros(0) for _ in range(6)), self._ang_series(),
                                 title="Joint angles (deg)", scales={**_x_scale(), "y": up.Scale(auto=True)},
                                 aspect=ASPECT)
        self._last = None

    def _act_series(self) -> tuple:
        s = LEGS[self.leg]
        return (up.Series(label="t (s)"),) + tuple(
            up.Series(label=f"{KEY_OF_BASE[b]}_{s}", stroke=PALETTE[i], width=1.5,
                      show=self.shown[KEY_OF_BASE[b]]) for i, b in enumerate(MUSCLE_BASES))

    @staticmethod
    def _ang_series() -> tuple:
        out = [up.Series(label="t (s)")]
        for k, side in enumerate(("r", "l")):
            for i, j in enumerate(JOINTS):
                out.append(up.Series(label=f"{j.split('_')[0]}_{side}", stroke=PALETTE[i],
                                     width=1.5, dash=[] if side == "r" else [5, 4]))
        return tuple(out)

    @staticmethod
    def _channel_title(signal: str, which: str) -> str:
        u = channels.unit(signal)
        return f"{signal} · {which}" + (f" ({u})" if u else "")

    def _channel_series(self, signal: str, which: str) -> tuple:
        labels = [f"COM {which}"] if signal == "centre of mass" else [f"{which} right", f"{which} left"]
        out = [up.Series(label="t (s)")] + [
            up.Series(label=lab, stroke=SIDE_STYLE[k][0], width=2, dash=SIDE_STYLE[k][1]) for k, lab in enumerate(labels)]
        if self.reference is not None:  # the pinned run B, paler
            out += [up.Series(label=f"B {lab}", stroke=B_STYLE[k][0], width=1.5, dash=B_STYLE[k][1])
                    for k, lab in enumerate(labels)]
        return tuple(out)

    def set_reference(self, rollout) -> None:
        """Overlay a pinned run B (None: remove it) on the channel charts."""
        self.reference = rollout
        for (sig, which), plot in zip(self.channel, self.channel_plots):
            plot.series = self._channel_series(sig, which)
        self._last = None

    def set_channel(self, k: int, part: str, value: Any) -> None:
        """Chart k shows another signal ('signal') or another muscle/joint/part of it ('which')."""
        sig, which = self.channel[k]
        sd, wd = self.channel_dd[k]
        if part == "signal":
            sig = check_choice(value, channels.SIGNALS, "signal")
            opts = channels.choices(sig)
            which = which if which in opts else opts[0]
            wd.options = opts
            wd.value = which
        else:
            sig, which = channels.check_channel(sig, value)
        self.channel[k] = [sig, which]
        plot = self.channel_plots[k]
        plot.series = self._channel_series(sig, which)
        plot.title = self._channel_title(sig, which)
        self._last = None

    def set_window(self, v: Any) -> None:
        self.window_s = check_number(v, WINDOW_RANGE[0], WINDOW_RANGE[1], "plot window", "s")
        self._last = None

    def set_leg(self, leg: Any) -> None:
        self.leg = check_choice(leg, tuple(LEGS), "leg")
        self.act.series = self._act_series()
        self._last = None

    def set_shown(self, key: str, on: Any) -> None:
        if not isinstance(on, bool):
            raise InputError(f"{key} = {short_repr(on)} is not true/false")
        self.shown[key] = on
        self.act.series = self._act_series()

    def update(self, rollout, t: float, body_weight: float) -> None:
        """Redraw the charts for the record up to t (s); no-op if nothing changed."""
        if rollout is None:
            return
        key = (id(rollout), len(rollout.time), round(t, 3), self.leg)
        if key == self._last:
            return
        self._last = key
        idx = window(rollout.time, t, self.window_s)
        tt = rollout.time[idx]
        side = LEGS[self.leg]
        cols = [MUSCLES.index(f"{b}_{side}") for b in MUSCLE_BASES]
        a = rollout.activation[idx][:, cols]
        with self.server.atomic():
            self.act.data = (tt, *[a[:, k] for k in range(a.shape[1])])
            g = rollout.grf[idx, :, 1] / body_weight
            self.grf.data = (tt, g[:, 0], g[:, 1])
            q = np.degrees(rollout.coords[idx])
            ang = [q[:, COORDS.index(f"{j}_{s}")] for s in ("r", "l") for j in JOINTS]
            self.ang.data = (tt, *ang)
            ref = self.reference
            for (sig, which), plot in zip(self.channel, self.channel_plots):
                cols = [v for _, v in channels.series(rollout, sig, which, idx)]
                if ref is not None and len(ref.time):
                    all_b = channels.series(ref, sig, which, np.arange(len(ref.time)))
                    beyond = tt > ref.time[-1] + 1e-9
                    for _, v in all_b:
                        b = np.interp(tt, ref.time, v)
                        b[beyond] = np.nan
                        cols.append(b)
                plot.data = (tt, *cols)
