"""The tuner's control panel: transport, run summary and metrics, presets, initial state, the 71
reflex sliders, and the Optimise and Rerun tabs. The panels own their widgets: every value goes to
TunerApp, which validates it (a refused value is put back on the widget, the sender is notified), and
what the app publishes arrives through its events."""
from __future__ import annotations

from typing import Any, Callable

import numpy as np
import viser
import viser.uplot as up

from reflexcore.names import COORDS
from reflexcore.pathway import DELAY, MUSCLE_KEYS, PARAMS, SOURCES, TARGETS

from .playback import TRANSPORT
from .push import BODIES, DURATION_RANGE, FORCE_MAX
from .step_check import N_STEPS as STEP_CHECK_STEPS
from .tuner_state import LIMITS_CHOICES, OBJECTIVE_CHOICES, TIMESTEP_CHOICES, OptimizeForm, param_label
from .validation import (SPEED_RANGE, InputError, check_choice, check_param, check_position, check_speed, check_velocity,
                         position_range, velocity_range)

MUSCLE_TITLES = {"GLU": "gluteus", "ILI": "iliopsoas", "RF": "rectus femoris", "HAM": "hamstrings",
                 "BF": "biceps femoris s.h.", "VAS": "vasti", "GAS": "gastrocnemius", "TA": "tibialis anterior",
                 "SOL": "soleus"}


def _hint(p) -> str:
    if p.kind == "c":
        return f"constant excitation offset of {p.target} ({MUSCLE_KEYS[p.target]}), |c| <= 1"
    what = "length" if p.kind == "kL" else "force"
    kind = "homonymous" if p.source == p.target else "antagonistic"
    rng = {"kL": ">= 0" if p.source == p.target else "<= 0", "kF": "|kF| <= 2"}[p.kind]
    return (f"{what} gain {p.target} <- {p.source} ({kind}, {rng}, delay {DELAY[p.target] * 1000:.0f} ms)")


class Panels:
    """Creates every widget and routes its events to the app; sync() copies the app state back."""

    def __init__(self, server: viser.ViserServer, app):
        self.server = server
        self.app = app
        self._guarded: list[tuple[Any, Callable[[], Any]]] = []
        gui = server.gui
        gui.configure_theme(control_width="large", show_share_button=False, dark_mode=False)
        gui.add_markdown("**reflexgait** · reflex-controlled planar gait (Bunz et al. 2025)")

        # --- always visible: summary, transport, time, metrics ---
        self.summary = gui.add_markdown("*starting…*")
        self.kernel_md = gui.add_markdown(app.kernel_status()["text"])  # warming up -> ready (app.ui.warmup)
        self.transport = gui.add_button_group("Playback", TRANSPORT)
        self.speed = gui.add_slider("Speed (x)", min=SPEED_RANGE[0], max=SPEED_RANGE[1], step=0.1,
                                    initial_value=1.0, hint="playback speed, 0.1x to 4x real time")
        self.time_md = gui.add_markdown("t = 0.00 s")
        self.time_slider = gui.add_slider("Time (s)", min=0.0, max=float(app.t_max()), step=0.01, initial_value=0.0,
                                          hint="jump to any simulated time (pauses playback)")
        self.fall_btn = gui.add_button("Jump to the fall", icon=viser.Icon.ARROW_BAR_TO_RIGHT)
        self.status_md = gui.add_markdown("")
        with gui.add_folder("View", expand_by_default=False):
            self.follow = gui.add_checkbox("Follow pelvis", initial_value=True)
            self.show_muscles = gui.add_checkbox("Muscles", initial_value=True)
            gui.add_markdown("Muscle colour = activation: blue 0 · purple 0.5 · red 1 (bones see-through)")
            self.muscle_md = gui.add_markdown(app.muscle_text())
            self.show_grf = gui.add_checkbox("GRF arrows", initial_value=True)
            self.camera = gui.add_button_group("Camera", ("Side", "Front", "Back", "Oblique"))
            self.shot_btn = gui.add_button("Screenshot of the 3D view (PNG)", icon=viser.Icon.CAMERA)
        with gui.add_folder("Metrics", expand_by_default=True):
            self.metrics_md = gui.add_markdown("")

        self._guard(self.speed, app.set_speed, app.speed, check_speed)
        self._guard(self.time_slider, app.seek, app.time)
        self._button(self.fall_btn, lambda c: app.jump_to_fall())
        self.transport.on_click(self._on_transport)
        app.guard.allow(self.transport)
        self._guard(self.follow, app.set_follow, lambda: app.view("follow"))
        self._guard(self.show_muscles, lambda v: app.set_overlay("muscles", v), lambda: app.view("muscles"))
        self._guard(self.show_grf, lambda v: app.set_overlay("grf", v), lambda: app.view("grf"))
        app.guard.allow(self.camera)
        self.camera.on_click(lambda e: e.client is not None and app.handle_input(
            e.client, lambda v: app.set_camera(e.client, v), self.camera.value, locked=False))
        self._button(self.shot_btn, lambda c: app.screenshot(c), locked=False)

        tabs = gui.add_tab_group()
        with tabs.add_tab("Tune", icon=viser.Icon.ADJUSTMENTS):
            self._build_presets()
            self._build_objective()
            self._build_init()
            self._build_params()
        with tabs.add_tab("Plots", icon=viser.Icon.CHART_LINE):
            from .plots import LivePlots
            self.plots = LivePlots(server)
            self._guard(self.plots.window, self.plots.set_window, lambda: self.plots.window_s)
            for k, (sd, wd) in enumerate(self.plots.channel_dd):
                self._guard(sd, (lambda v, k=k: self.plots.set_channel(k, "signal", v)),
                            (lambda k=k: self.plots.channel[k][0]))
                self._guard(wd, (lambda v, k=k: self.plots.set_channel(k, "which", v)),
                            (lambda k=k: self.plots.channel[k][1]))
            self._guard(self.plots.leg_dd, self.plots.set_leg, lambda: self.plots.leg)
            self.pin_btn = gui.add_button("Pin this run as B (compare)", icon=viser.Icon.PIN,
                                          hint="later runs (A) are drawn beside it in the channel charts")
            self.unpin_btn = gui.add_button("Remove B", icon=viser.Icon.PINNED_OFF)
            self._button(self.pin_btn, lambda c: app.pin_reference())
            self._button(self.unpin_btn, lambda c: app.clear_reference())
            from .cycle_view import CycleChart
            self.cycle = CycleChart(server)
            self._guard(self.cycle.dropdown, self.cycle.set_curve, lambda: self.cycle.curve)
            for key, cb in self.plots.checks.items():
                self._guard(cb, (lambda v, k=key: self.plots.set_shown(k, v)), (lambda k=key: self.plots.shown[k]))
        with tabs.add_tab("Push", icon=viser.Icon.HAND_STOP):
            self._build_push()
        with tabs.add_tab("Optimise", icon=viser.Icon.TRENDING_DOWN):
            self._build_optimise()
        with tabs.add_tab("Rerun", icon=viser.Icon.MOVIE):
            self._build_rerun()
        self._subscribe(app.events)

    def _subscribe(self, events) -> None:
        """What the app publishes, shown in these widgets."""
        def content(handle):
            def set_content(text: str) -> None:
                handle.content = text
            return set_content
        events.subscribe("settings", self.sync)
        events.subscribe("dirty", content(self.dirty_md))
        events.subscribe("dirty", lambda _text: self._show_preset())

        def changes(table: str, depth: tuple[int, int]) -> None:
            with self.server.atomic():
                self.changes_md.content = table or "*none*"
                self.undo_btn.disabled = depth[0] == 0
                self.redo_btn.disabled = depth[1] == 0
        events.subscribe("changes", changes)
        events.subscribe("summary", content(self.summary))
        events.subscribe("status", content(self.status_md))
        events.subscribe("rerun", content(self.rerun_md))
        events.subscribe("muscle", content(self.muscle_md))
        events.subscribe("robustness", content(self.robust_md))
        events.subscribe("step_check", content(self.steps_md))
        events.subscribe("final", self.cycle.show)
        events.subscribe("reference", self.plots.set_reference)
        events.subscribe("tick", self.reconcile)
        events.subscribe("tick", self._show_kernel)
        events.subscribe("record", lambda ro, t: self.plots.update(ro, t, self.app.body_weight))

        def clock(time_text: str, metrics: str, t: float) -> None:
            self.time_md.content = time_text
            self.metrics_md.content = metrics
            restore(self.time_slider, round(float(t), 2))
        events.subscribe("clock", clock)

        def optimise(p, text: str) -> None:
            with self.server.atomic():
                self.opt_progress.value = 100.0 * p.fraction
                self.opt_md.content = text
                if p.history_gen:
                    self.opt_plot.data = (np.array(p.history_gen, float), np.array(p.history_best, float),
                                          np.array(p.history_median, float))
        events.subscribe("optimise", optimise)

    # -- plumbing --
    def _guard(self, handle, apply: Callable[[Any], Any], current: Callable[[], Any],
               check: Callable[[Any], Any] | None = None) -> None:
        """Route a widget's user edits to apply(value); on InputError restore current() and notify.
        The message guard lets a browser set this widget's value only if `check` (and the widget's
        own limits) accept it."""
        self._guarded.append((handle, current))
        self.app.guard.allow(handle, check)

        @handle.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:  # our own programmatic update (sync), not a browser edit
                return
            if not self.app.handle_input(event.client, apply, self.app.guard.browser_value(handle)):
                restore(handle, current())

    def _button(self, handle, action: Callable[[Any], Any], locked: bool = True) -> None:
        """A button whose clicks (from a browser) run action(client) through the app's input handling."""
        self.app.guard.allow(handle)
        handle.on_click(lambda e: e.client is not None and self.app.handle_input(
            e.client, lambda _v: action(e.client), None, locked=locked))

    def _on_transport(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        self.app.handle_input(event.client, self.app.transport, self.transport.value)

    # -- presets --
    def _build_presets(self) -> None:
        gui, app = self.server.gui, self.app
        with gui.add_folder("Preset", expand_by_default=True):
            options, value = self._preset_choices()
            self.preset_dd = gui.add_dropdown("Preset", options, initial_value=value,
                                              hint="choose the loaded preset again to reset to it (undoable)")
            self.timestep_dd = gui.add_dropdown("Time step", tuple(TIMESTEP_CHOICES), initial_value=app.timestep_label(),
                                                hint="1 ms is the default step, at which the rows are measured; a gait of "
                                                     "the physics lasts at the finer steps too (kept when another preset "
                                                     "is loaded)")
            self.limits_dd = gui.add_dropdown("Joint limits", LIMITS_CHOICES, initial_value=app.limits(),
                                              hint="how the joint-limit spring-dampers are integrated: explicit (every "
                                                   "preset before hop_bkw) or implicit, solved with the Hunt-Crossley "
                                                   "contact (the same equations; no 1 ms chatter of a grounded foot's "
                                                   "ankle limit). Undoable; exported with the preset")
            self.dirty_md = gui.add_markdown("")
            # asked before a switch would drop unsaved changes
            self.confirm_md = gui.add_markdown("", visible=False)
            self.confirm_btn = gui.add_button("Discard changes and load", color="red", visible=False)
            self.keep_btn = gui.add_button("Keep editing", visible=False)
            self._pending_preset: str | None = None
            self.reset_all_btn = gui.add_button("Reset all to preset", icon=viser.Icon.RESTORE)
            self.undo_btn = gui.add_button("Undo", icon=viser.Icon.ARROW_BACK_UP, disabled=True)
            self.redo_btn = gui.add_button("Redo", icon=viser.Icon.ARROW_FORWARD_UP, disabled=True)
            with gui.add_folder("Changes from the preset", expand_by_default=False):
                self.changes_md = gui.add_markdown("*none*")
            self.export_name = gui.add_text("Export name", initial_value=app.name())
            self.export_btn = gui.add_button("Export preset (.toml)", icon=viser.Icon.DOWNLOAD)
            self.import_btn = gui.add_upload_button("Import preset (.toml)", icon=viser.Icon.UPLOAD,
                                                    mime_type=".toml,text/plain,application/toml")
        self._guard(self.preset_dd, self._choose_preset, self._preset_value,
                    lambda v: check_choice(v, self.preset_dd.options, "preset"))
        self._guard(self.timestep_dd, app.set_timestep, app.timestep_label,
                    lambda v: check_choice(v, tuple(TIMESTEP_CHOICES), "time step"))
        self._guard(self.limits_dd, app.set_limits, app.limits,
                    lambda v: check_choice(v, LIMITS_CHOICES, "physics.limits"))
        self._button(self.confirm_btn, lambda c: self._confirm_preset(True))
        self._button(self.keep_btn, lambda c: self._confirm_preset(False))
        self._button(self.reset_all_btn, lambda c: app.reset_all())
        self._button(self.undo_btn, lambda c: app.undo())
        self._button(self.redo_btn, lambda c: app.redo())
        self._button(self.export_btn, lambda c: app.export_preset(c, self.export_name.value))
        app.guard.allow(self.export_name)
        app.guard.allow_upload(self.import_btn)

        @self.import_btn.on_upload
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            f = self.import_btn.value
            app.handle_input(event.client, lambda _v: app.import_preset(f.name, f.content), None)

    def _choose_preset(self, name: str) -> None:
        """The loaded preset chosen again: reset to it (undoable). Another preset: load it, or ask
        first when that would drop unsaved changes. The '(modified)' entry: nothing to do."""
        app = self.app
        if name == self._preset_value() and app.is_dirty():
            return
        if name == app.preset_key:
            self._ask(None)
            app.reload_preset()
            return
        if not app.is_dirty():
            self._ask(None)
            app.load_preset_name(name)
            return
        self._ask(name)
        restore(self.preset_dd, self._preset_value())  # the dropdown shows what is loaded until confirmed

    def _preset_choices(self) -> tuple[tuple[str, ...], str]:
        """preset_choices for the app's presets, loaded preset and its unsaved changes."""
        return preset_choices(self.app.preset_names(), self.app.preset_key, self.app.is_dirty())

    def _preset_value(self) -> str:
        return self._preset_choices()[1]

    def _show_preset(self) -> None:
        """The dropdown's entries and value for the loaded preset and whether it was modified."""
        options, value = self._preset_choices()
        with self.server.atomic():
            if tuple(self.preset_dd.options) != options:
                self.preset_dd.options = options
            if self.preset_dd.value != value:
                self.preset_dd.value = value

    def _confirm_preset(self, discard: bool) -> None:
        name, self._pending_preset = self._pending_preset, None
        self._ask(None)
        if discard and name is not None:
            self.app.load_preset_name(name)

    def _ask(self, name: str | None) -> None:
        self._pending_preset = name
        with self.server.atomic():
            for h in (self.confirm_md, self.confirm_btn, self.keep_btn):
                h.visible = name is not None
            if name is not None:
                self.confirm_md.content = (f"**Unsaved changes** ({self.app.dirty_text().split('(')[-1].rstrip(')')})"
                                           f" would be lost by loading **{name}**.")
                self.confirm_btn.label = f"Discard changes and load {name}"

    # -- objective --
    def _build_objective(self) -> None:
        gui, app = self.server.gui, self.app
        o = app.objective()
        with gui.add_folder("Objective", expand_by_default=False):
            gui.add_markdown("J = w_vel J_vel + w_act J_act over t_max (validated as a preset file's [objective]).")
            self.obj = {
                "sv": gui.add_dropdown("sv", ("-1", "0", "1"), initial_value=str(o.sv),
                                       hint="-1 maximise backward speed, 0 reach v_tgt, +1 maximise forward speed"),
                "v_tgt": gui.add_number("v_tgt (m/s)", float(o.v_tgt if o.v_tgt is not None else 1.2), min=-10.0,
                                        max=10.0, step=0.01, disabled=o.sv != 0, hint="target speed (sv = 0 only)"),
                "w_vel": gui.add_number("w_vel", float(o.w_vel), min=0.0, max=1e9, step=1.0),
                "w_act": gui.add_number("w_act", float(o.w_act), min=0.0, max=1e9, step=1.0),
                "t_max": gui.add_number("t_max (s)", float(o.t_max), min=0.1, max=600.0, step=0.1,
                                        hint="simulated seconds of a run (and of the effort window)"),
            }
        for k, h in self.obj.items():
            self._guard(h, (lambda v, k=k: app.set_objective(k, v)), (lambda k=k: self._objective_value(k)))

    def _objective_value(self, k: str):
        o = self.app.objective()
        if k == "sv":
            return str(o.sv)
        if k == "v_tgt":
            return float(o.v_tgt) if o.v_tgt is not None else self.obj["v_tgt"].value
        return float(getattr(o, k))

    # -- initial state --
    def _build_init(self) -> None:
        gui, app = self.server.gui, self.app
        self.pos: dict[str, viser.GuiInputHandle] = {}
        self.vel: dict[str, viser.GuiInputHandle] = {}
        with gui.add_folder("Initial state", expand_by_default=False):
            self._init_inputs("Positions", True, position_range, "initial {c}", app.position,
                              app.set_position, self.pos, check_position)
            self._init_inputs("Velocities", False, velocity_range, "initial velocity of {c}",
                              app.velocity, app.set_velocity, self.vel, check_velocity)

    def _init_inputs(self, title, expand, value_range, hint, current, setter, handles, check) -> None:
        """One validated number input per coordinate, in a folder; edits go through `setter`
        (check(coord, value) validates what a browser sends).

        current(coord) returns the app's value at call time."""
        gui = self.server.gui
        with gui.add_folder(title, expand_by_default=expand):
            for c in COORDS:
                lo, hi, unit = value_range(c)
                h = gui.add_number(f"{c} [{unit}]", float(current(c)), min=lo, max=hi,
                                   step=1e-5, hint=f"{hint.format(c=c)}, {lo:g} to {hi:g} {unit}")
                handles[c] = h
                self._guard(h, (lambda v, c=c: setter(c, v)), (lambda c=c: current(c)),
                            (lambda v, c=c: check(c, v)))

    # -- reflex parameters --
    def _build_params(self) -> None:
        gui, app = self.server.gui, self.app
        self.sliders: dict[str, viser.GuiInputHandle] = {}
        self.reset_btns: dict[str, viser.GuiButtonHandle] = {}
        with gui.add_folder("Reflex parameters", expand_by_default=True):
            self.reset_params_btn = gui.add_button("Reset all reflexes to preset", icon=viser.Icon.RESTORE)
            self._button(self.reset_params_btn, lambda c: app.reset_params())
            for t in TARGETS:
                with gui.add_folder(f"{t} · {MUSCLE_TITLES[t]} ← {', '.join(SOURCES[t])}", expand_by_default=False):
                    for p in (p for p in PARAMS if p.target == t):
                        h = gui.add_slider(param_label(p.name), min=p.lower, max=p.upper, step=0.001,
                                           initial_value=float(app.param(p.name)), hint=_hint(p))
                        self.sliders[p.name] = h
                        self._guard(h, (lambda v, n=p.name: app.set_param(n, v)),
                                    (lambda n=p.name: app.param(n)), (lambda v, n=p.name: check_param(n, v)))
                    b = gui.add_button(f"Reset {t}", icon=viser.Icon.RESTORE)
                    self._button(b, lambda c, t=t: app.reset_target(t))
                    self.reset_btns[t] = b

    # -- push --
    def _build_push(self) -> None:
        gui, app = self.server.gui, self.app
        f = app.push_settings()
        gui.add_markdown("A constant force at the body's centre of mass, in the sagittal plane "
                         "(0 deg forward, 90 deg up, 180 deg backward); the run is simulated again with it.")
        self.push = {
            "body": gui.add_dropdown("Body", BODIES, initial_value=f["body"]),
            "force": gui.add_number("Force (N)", float(f["force"]), min=0.0, max=FORCE_MAX, step=1.0),
            "direction": gui.add_number("Direction (deg)", float(f["direction"]), min=-180.0, max=180.0, step=1.0),
            "start": gui.add_number("Start (s)", float(f["start"]), min=0.0, max=600.0, step=0.01),
            "duration": gui.add_number("Push duration (s)", float(f["duration"]), min=DURATION_RANGE[0],
                                       max=DURATION_RANGE[1], step=0.01),
        }
        for k, h in self.push.items():
            self._guard(h, (lambda v, k=k: app.set_push_field(k, v)), (lambda k=k: app.push_settings()[k]))
        self.push_btn = gui.add_button("Push at the start time", icon=viser.Icon.HAND_STOP, color="orange")
        self.push_now_btn = gui.add_button("Push now (at the playback time)", icon=viser.Icon.PLAYER_PLAY)
        self.push_clear_btn = gui.add_button("Remove the push", icon=viser.Icon.X)
        self._button(self.push_btn, lambda c: app.apply_push())
        self._button(self.push_now_btn, lambda c: app.apply_push(now=True))
        self._button(self.push_clear_btn, lambda c: app.clear_push())
        self.robust_btn = gui.add_button("Find the largest push it survives", icon=viser.Icon.SEARCH,
                                         hint="bisection of forward and backward pushes (0.1 s on the chosen body at a "
                                              "heel strike), in the background")
        self.robust_md = gui.add_markdown("")
        self._button(self.robust_btn, lambda c: app.find_robustness())
        self.steps_btn = gui.add_button(f"Check it at {STEP_CHECK_STEPS} time steps (1 to 0.5 ms)",
                                        icon=viser.Icon.RULER_MEASURE,
                                        hint="the run without its push at every 0.05 ms from 1 ms down to 0.5 ms, in "
                                             "the background: a gait of the physics lasts at each")
        self.steps_md = gui.add_markdown("")
        self._button(self.steps_btn, lambda c: app.check_time_steps())

    # -- optimise --
    def _build_optimise(self) -> None:
        gui, app = self.server.gui, self.app
        f = app.opt_settings()
        self.opt = {
            "objective": gui.add_dropdown("Objective", OBJECTIVE_CHOICES, initial_value=f.objective,
                                          hint="a row of the paper's Table 3 (Bunz et al. 2025), or the loaded preset's own objective"),
            "generations": gui.add_number("Generations", int(f.generations), min=1, max=100_000, step=1),
            "popsize": gui.add_number("Population", int(f.popsize), min=2, max=512, step=1),
            "sigma": gui.add_number("Sigma", float(f.sigma), min=0.001, max=2.0, step=0.001),
            "seed": gui.add_number("Seed", int(f.seed), min=0, max=2**31 - 1, step=1),
            "duration": gui.add_number("Duration (s)", float(f.duration), min=0.1, max=600.0, step=0.1,
                                       hint="simulated seconds per candidate (t_max of the objective)"),
        }
        for k, h in self.opt.items():
            self._guard(h, (lambda v, k=k: app.set_opt_field(k, v)), (lambda k=k: getattr(app.opt_settings(), k)),
                        (lambda v, k=k: OptimizeForm.check(k, v)))
        self.opt_start = gui.add_button(
            "Start / resume", icon=viser.Icon.PLAYER_PLAY, color="green",
            hint="continues the last run if its settings are unchanged (loading its best counts as unchanged); "
                 "otherwise starts a new run from the current sliders")
        self.opt_stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP, color="red")
        self.opt_load = gui.add_button("Load best into sliders", icon=viser.Icon.ARROW_BAR_TO_DOWN)
        self.opt_warn_md = gui.add_markdown("")
        self.opt_progress = gui.add_progress_bar(0.0, animated=False)
        self.opt_md = gui.add_markdown("*not started*")
        self.opt_plot = gui.add_uplot((np.zeros(0), np.zeros(0), np.zeros(0)), (
            up.Series(label="generation"), up.Series(label="best J", stroke="#d62728", width=2),
            up.Series(label="median J", stroke="#7f7f7f", width=1)),
            title="J per generation", scales={"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=True)},
            aspect=1.6)
        self._button(self.opt_start, lambda c: app.opt_start())
        self._button(self.opt_stop, lambda c: app.opt_stop(), locked=False)
        self._button(self.opt_load, lambda c: app.opt_load_best())

    # -- rerun --
    def _build_rerun(self) -> None:
        gui, app = self.server.gui, self.app
        gui.add_markdown("Rerun recording of the current run (full run once it is computed).")
        self.rrd_btn = gui.add_button("Record to .rrd (download)", icon=viser.Icon.DOWNLOAD)
        self.rerun_web_btn = gui.add_button("Open in Rerun web viewer", icon=viser.Icon.EXTERNAL_LINK)
        self.rerun_md = gui.add_markdown("")
        self._button(self.rrd_btn, lambda c: app.download_rrd(c), locked=False)
        self._button(self.rerun_web_btn, lambda c: app.start_rerun_web(), locked=False)

    # -- state -> widgets --
    def sync(self) -> None:
        """Copy the app's settings into every widget (after a preset load, reset or best-params load)."""
        app = self.app
        with self.server.atomic():
            for n, h in self.sliders.items():
                h.value = float(app.param(n))
            for c, h in self.pos.items():
                h.value = float(app.position(c))
            for c, h in self.vel.items():
                h.value = float(app.velocity(c))
            self._show_preset()
            self.export_name.value = app.name()
            self.limits_dd.value = app.limits()
            self.time_slider.max = float(app.t_max())
            for k, h in self.obj.items():
                h.value = self._objective_value(k)
            self.obj["v_tgt"].disabled = app.objective().sv != 0
            self.opt_warn_md.content = app.opt_warning()
        self.dirty_md.content = app.dirty_text()

    def _show_kernel(self) -> None:
        """The kernel's warm-up line (its seconds count up while it warms)."""
        text = self.app.kernel_status()["text"]
        if self.kernel_md.content != text:
            self.kernel_md.content = text

    def reconcile(self, settle_s: float = 2.0) -> int:
        """Put back any widget whose value differs from the server's for longer than settle_s.

        viser stores (and relays to other tabs) a value from a connection before our callback
        runs, and skips the callback for a connection that never completed its handshake; this
        catches such leftovers. Returns how many widgets were put back."""
        import time as _time

        now, n = _time.time(), 0
        for handle, current in self._guarded:
            try:
                want = current()
                if handle.value != want and now - handle.update_timestamp > settle_s:
                    restore(handle, want)
                    n += 1
            except Exception:  # noqa: BLE001 - best effort
                pass
        return n


def preset_choices(names: list[str], key: str, dirty: bool) -> tuple[tuple[str, ...], str]:
    """(dropdown entries, shown value) for the loaded preset `key`. While the settings differ from
    it, the dropdown shows an extra entry '<key> (modified)', so that choosing `key` itself is a
    change the browser sends (choosing the entry already shown sends nothing) and resets to it."""
    options = list(names) if key in names else [*names, key]
    if not dirty:
        return tuple(options), key
    label = modified_label(key)
    return (label, *options), label


def modified_label(key: str) -> str:
    return f"{key} (modified)"


def restore(handle, value: Any) -> None:
    """Put a refused widget back to the server's value."""
    try:
        handle.value = value
    except (TypeError, ValueError, InputError):
        pass
