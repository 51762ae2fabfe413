"""The browser tuner: TunerApp holds the settings, the playback clock, the background simulation
and the optimiser behind one lock, and emits events (app.ui.events) that the panels subscribe to.

One TunerApp per viser server; every browser tab sees the same simulation (GUI and scene are
server-wide), notifications go to the tab that caused them. Widget callbacks run on viser's thread
pool, the simulation on its own thread, drawing on a render thread; `self.lock` guards the shared
state between them.
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import shutil
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Callable

import numpy as np
import viser

from reflexcore.pathway import short_repr
from reflexcore.preset import Preset, PresetError, load_preset

from . import DEFAULT_PRESET
from .events import Events
from .guard import MessageGuard
from .optimizer import OptimizerController
from .panels import Panels
from .playback import TRANSPORT, Playback, end_text, sample_index
from .push import BODIES, DURATION_RANGE, FORCE_MAX, Push, check_push, recovery_text
from .rerun_viewer import RerunViewer
from .robustness import RobustnessProbe
from .step_check import StepCheckProbe
from .run_summary import RunSummary
from .scene import GaitScene
from .sim import RECORD_DT, SimRunner, SimUpdate
from .tuner_state import OptimizeForm, TunerState
from .validation import InputError, check_choice, check_number
from .warmup import KernelWarmup

FPS = 40  # render loop rate (frames sent per second while playing)
CAMERAS = {  # view -> (camera position, look-at point), m
    "Side": ((0.4, -2.9, 1.15), (0.0, 0.0, 0.85)),
    "Front": ((2.9, 0.0, 1.1), (0.0, 0.0, 0.85)),
    "Back": ((-2.9, 0.0, 1.1), (0.0, 0.0, 0.85)),
    "Oblique": ((1.8, -2.3, 1.6), (0.0, 0.0, 0.8)),
}
MAX_IMPORTED = 20  # imported presets kept in memory (the dropdown's session entries)


class PresetLibrary:
    """The presets offered in the dropdown: a folder of .toml files (default: the shipped presets)
    plus those imported in this session (kept in memory)."""

    def __init__(self, folder: Path | None = None, max_imported: int = MAX_IMPORTED):
        self.folder = Path(folder) if folder is not None else None
        self.imported: dict[str, Preset] = {}
        self.max_imported = max_imported

    def _disk(self) -> list[str]:
        if self.folder is None:
            from reflexcore.preset import list_presets
            return list_presets()
        return sorted(p.stem for p in self.folder.glob("*.toml"))

    def names(self) -> list[str]:
        disk = self._disk()
        return disk + [n for n in self.imported if n not in disk]

    def add(self, preset: Preset, keep: str | None = None) -> str:
        """Offer an imported preset; returns its dropdown key (its name, or 'name (imported)' when a
        shipped preset has that name, so that the shipped one stays reachable). At most
        max_imported are kept: the oldest other than `keep` (the loaded one) is dropped."""
        key = preset.name if preset.name not in self._disk() else f"{preset.name} (imported)"
        self.imported.pop(key, None)
        self.imported[key] = preset
        for old in list(self.imported):
            if len(self.imported) <= self.max_imported:
                break
            if old not in (key, keep):
                del self.imported[old]
        return key

    def load(self, name: str) -> Preset:
        if name in self.imported:
            return self.imported[name]
        try:
            return load_preset(name if self.folder is None else self.folder / f"{name}.toml")
        except PresetError as e:
            raise InputError(str(e)) from None


def _locked(method):
    """Run a TunerApp method under its (reentrant) lock: safe to call from any thread."""
    import functools

    @functools.wraps(method)
    def wrapper(self, *a, **k):
        with self.lock:
            return method(self, *a, **k)
    return wrapper


class TunerApp:
    """The tuner behind one viser server (see module docstring)."""

    def __init__(self, server: viser.ViserServer, *, preset: str = DEFAULT_PRESET, presets_dir: Path | None = None,
                 workdir: Path | None = None, rerun_port: int | None = None, fps: float = FPS,
                 opt_workers: int | None = None):
        self.server = server
        self.lock = threading.RLock()
        self.library = PresetLibrary(presets_dir)
        first = self.library.load(preset)
        self.preset_key = first.name  # the dropdown entry of the loaded preset
        if first.name not in self.library.names() or os.sep in preset or preset.endswith(".toml"):
            self.preset_key = self.library.add(first)  # given as a file path: offer it in the dropdown
        self.state = TunerState(first)
        # the kernel compiles (first start after an install) or loads from cache while the page is built
        self.warmup = KernelWarmup(first)
        self.playback = Playback(RECORD_DT)
        self.opt_form = OptimizeForm(duration=min(10.0, self.state.objective.t_max))
        self.push_form = dict(body="torso", force=200.0, direction=0.0, start=2.0, duration=0.2)
        self.robustness = None  # app.ui.robustness.Robustness of the current settings, once asked
        self.step_check = None  # app.ui.step_check.StepCheck of the current settings, once asked
        self.reference = None   # (rollout, RunSummary, label) of a pinned run B
        self._own_workdir = workdir is None
        self.workdir = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="reflexgait-serve-"))
        self.workdir.mkdir(parents=True, exist_ok=True)
        # the optimisation gets all cores but one (the page and the preview keep theirs)
        workers = opt_workers or max(1, (os.cpu_count() or 2) - 1)
        self.optimizer = OptimizerController(self.workdir / "optimize", workers=workers)
        self.rerun = RerunViewer(rerun_port)
        self.fps = fps
        self.events = Events()

        # simulation results of the current generation
        self.rollout = None
        self.final = False
        self.preview: RunSummary | None = None
        self.full: RunSummary | None = None
        self.preview_wall_s: float | None = None
        self.final_wall_s: float | None = None
        self.sim_error = ""
        self.frames = 0
        self._frame_times: list[float] = []
        self._force = True      # redraw the scene on the next frame
        self._opt_dirty = True  # refresh the Optimise panel on the next tick

        self.scene = GaitScene(server, on_pick=self._on_muscle_pick)
        self.guard = MessageGuard(server, on_refuse=self._on_refused)
        self.guard.allow_click(self.scene.muscles.handle)
        self.panels = Panels(server, self)  # subscribes to self.events; the app never touches its widgets
        self.guard.install()
        self.events.emit("settings")
        server.on_client_connect(self._on_connect)

        self.runner = SimRunner(self._on_sim_update)
        self.probe = RobustnessProbe(lambda gen, res: self._on_probe("robustness", gen, res))
        self.step_probe = StepCheckProbe(lambda gen, res: self._on_probe("step_check", gen, res))
        self._restart()
        self._closing = threading.Event()
        self._render_thread = threading.Thread(target=self._render_loop, name="reflexgait-render", daemon=True)
        self._render_thread.start()

    # --- input handling --------------------------------------------------------------------------
    def notify(self, client, title: str, body: str, color: str = "red") -> None:
        """A notification in one browser tab (all tabs if client is None)."""
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            try:
                c.add_notification(title, body, auto_close_seconds=8.0, color=color)
            except Exception:  # noqa: BLE001 - a closed tab must not break the others
                pass

    def _on_refused(self, client_id: int, text: str) -> None:
        """A message the guard refused: tell the tab that sent it."""
        client = self.server.get_clients().get(client_id)
        if client is not None:
            self.notify(client, "Value refused", text)

    def handle_input(self, client, apply: Callable[[Any], Any], value: Any, locked: bool = True) -> bool:
        """Apply one browser edit, apply(value) (under the lock unless `locked` is False: slow actions
        that lock what they touch themselves); a refusal (InputError) is notified to the sender.
        Returns True if accepted (the caller puts a refused widget back)."""
        with self.lock if locked else contextlib.nullcontext():
            try:
                apply(value)
                return True
            except InputError as e:
                self.notify(client, "Value refused", str(e))
                return False
            except Exception as e:  # noqa: BLE001 - never let one bad event take the page down
                log_error("input handler", e)
                self.notify(client, "Error", f"{type(e).__name__}: {e}")
                return False

    # --- queries (what the panels show) ------------------------------------------------------------
    def param(self, name: str) -> float:
        return self.state.value(name)

    def position(self, coord: str) -> float:
        return float(self.state.positions[coord])

    def velocity(self, coord: str) -> float:
        return float(self.state.velocities[coord])

    def name(self) -> str:
        return self.state.name

    def dirty_text(self) -> str:
        return self.state.dirty_text()

    def is_dirty(self) -> bool:
        return self.state.dirty

    def speed(self) -> float:
        return self.playback.speed

    def time(self) -> float:
        return round(self.playback.t, 2)

    def t_max(self) -> float:
        return self.state.objective.t_max

    def push_settings(self) -> dict:
        return self.push_form

    def view(self, which: str) -> bool:
        return {"follow": self.scene.follow, "muscles": self.scene.show_muscles, "grf": self.scene.show_grf}[which]

    def opt_settings(self) -> OptimizeForm:
        return self.opt_form

    @property
    def body_weight(self) -> float:
        return self.scene.body_weight

    # --- settings -> restart --------------------------------------------------------------------
    def _restart(self) -> None:
        """A setting changed: forget the old record, rewind playback, simulate the new settings."""
        with self.lock:
            self.rollout = None
            self.final = False
            self.preview = self.full = None
            self.preview_wall_s = self.final_wall_s = None
            self.sim_error = ""
            self.playback.restart()
            self.events.emit("status", "")  # a message about the old run ("Fell at ...") goes with it
            self.events.emit("robustness", "")
            self.probe.cancel()
            self.events.emit("step_check", "")
            self.step_probe.cancel()
            self.events.emit("dirty", self.state.dirty_text())
            self.events.emit("changes", self.state.changes_markdown(), self.undo_depth())
            self.events.emit("summary", "*simulating…*" if self.warmup.ready or self.runner.warm else
                             "*simulating as soon as the kernel has warmed up…*")
            self.runner.request(self.state.snapshot())

    @_locked
    def set_param(self, name: str, value: Any) -> None:
        if self.state.set_param(name, value):
            self._restart()

    @_locked
    def set_position(self, coord: str, value: Any) -> None:
        if self.state.set_position(coord, value):
            self._restart()

    @_locked
    def set_velocity(self, coord: str, value: Any) -> None:
        if self.state.set_velocity(coord, value):
            self._restart()

    @_locked
    def reset_target(self, target: str) -> None:
        self.state.reset_target(target)
        self.events.emit("settings")
        self._restart()

    @_locked
    def reset_params(self) -> None:
        self.state.set_params(self.state.preset.params)
        self.events.emit("settings")
        self._restart()

    @_locked
    def reset_all(self) -> None:
        self.state.reset_all()
        self.events.emit("settings")
        self._restart()

    @_locked
    def undo(self) -> None:
        self.state.undo()
        self.events.emit("settings")
        self._restart()

    @_locked
    def redo(self) -> None:
        self.state.redo()
        self.events.emit("settings")
        self._restart()

    def timestep_label(self) -> str:
        return self.state.timestep_label()

    @_locked
    def set_timestep(self, choice: Any) -> None:
        """Simulate at another of the tuner's time steps (tuner_state.TIMESTEP_CHOICES, by label)."""
        if self.state.set_timestep(choice):
            self._restart()

    def limits(self) -> str:
        return self.state.limits

    @_locked
    def set_limits(self, choice: Any) -> None:
        """Integrate the joint limits explicitly or with the contact (tuner_state.LIMITS_CHOICES); undoable."""
        if self.state.set_limits(choice):
            self.events.emit("settings")
            self._restart()

    @_locked
    def set_objective(self, field_name: str, value: Any) -> None:
        if self.state.set_objective(field_name, value):
            self.events.emit("settings")
            self._restart()

    def objective(self):
        return self.state.objective

    def changes_markdown(self) -> str:
        return self.state.changes_markdown()

    def undo_depth(self) -> tuple[int, int]:
        return len(self.state.undo_stack), len(self.state.redo_stack)

    def opt_warning(self) -> str:
        """A warning when an optimisation would score a shorter run than the objective's t_max."""
        d, t = self.opt_form.duration, self.state.objective.t_max
        if d < t:
            return (f"⚠ Duration {d:g} s is shorter than the objective's t_max ({t:g} s): a short search "
                    "rewards gaits that fall just after the window.")
        return ""

    def kernel_status(self) -> dict:
        """The kernel warm-up's state ('warming', 'ready', 'failed'), its seconds and the page's line."""
        w = self.warmup
        return {"state": w.state, "seconds": round(w.elapsed(), 3), "error": w.error, "text": w.text()}

    def preset_names(self) -> list[str]:
        return self.library.names()

    @_locked
    def reload_preset(self) -> None:
        """Reset to the loaded preset read again (from its file, so edits there are picked up):
        parameters, initial state and objective; undoable, so nothing is asked first."""
        self.state.reset_all(self.library.load(self.preset_key))
        self.events.emit("settings")
        self._restart()

    @_locked
    def load_preset_name(self, name: Any) -> None:
        """Load a preset from the dropdown as a fresh start (its undo history is dropped)."""
        name = check_choice(name, self.library.names(), "preset")
        self.state.load(self.library.load(name))
        self.preset_key = name
        self.opt_form.duration = min(self.opt_form.duration, self.state.objective.t_max)
        self.events.emit("settings")
        self._restart()

    @_locked
    def import_preset(self, filename: str, content: bytes) -> Preset:
        source = os.path.basename(filename) if isinstance(filename, str) and filename else "upload"
        preset = self.state.parse_text(content, source=short_repr(source, 80).strip("'\""))
        # library, then state, then key: a thread that sees the new state or key (read without the
        # lock, as the browser tests do) also sees the dropdown entry
        key = self.library.add(preset, keep=self.preset_key)
        self.state.load(preset)
        self.preset_key = key
        self.events.emit("settings")
        self._restart()
        return preset

    def export_text(self, name: Any = None) -> tuple[str, str]:
        """(filename, TOML text) of the current settings; InputError for a bad name."""
        if name is not None and not isinstance(name, str):
            raise InputError(f"export name {short_repr(name)} is not text")
        text = self.state.export_text(name or None)
        fname = f"{(name or self.state.name)}.toml"
        return fname, text

    def export_preset(self, client, name: Any) -> None:
        fname, text = self.export_text(name)
        client.send_file_download(fname, text.encode("utf-8"), save_immediately=True)

    @_locked
    def set_params_vector(self, x) -> None:
        self.state.set_params(x)
        self.events.emit("settings")
        self._restart()

    # --- playback ----------------------------------------------------------------------------------
    @_locked
    def transport(self, action: Any) -> None:
        a = check_choice(action, TRANSPORT, "playback action")
        pb = self.playback
        if a == "Play":
            if self.final and self.rollout is not None and pb.t >= self._recorded_end() - 1e-9:
                pb.t = 0.0  # replay a run that has ended
            pb.play()
        elif a == "Pause":
            pb.pause()
        elif a == "Step":
            pb.step(self._recorded_end())
        elif a == "Back":
            pb.step_back()
        else:
            pb.reset()
        self.events.emit("status", pb.message)

    def _recorded_end(self) -> float:
        """Where playback may go: the last sample, or for an ended run its end time t_sim (a fall
        between two 10 ms samples: the clock shows the summary's fall time, the pose the last sample)."""
        ro = self.rollout
        if ro is None or not len(ro.time):
            return 0.0
        return max(float(ro.time[-1]), float(ro.t_sim)) if self.final else float(ro.time[-1])

    @_locked
    def seek(self, t: Any) -> float:
        """Jump to time t (s) of the run; a time not simulated yet is refused."""
        t = check_number(t, 0.0, self.state.objective.t_max, "time", "s")
        end = self._recorded_end()
        if t > end + 1e-9:
            raise InputError(f"time = {t:.2f} s is not simulated yet (the record ends at {end:.2f} s)")
        self.playback.seek(t, end)
        self.events.emit("status", "")
        return self.playback.t

    @_locked
    def jump_to_fall(self) -> float:
        """Jump to the last recorded moment before the fall of a run that fell."""
        ro = self.rollout
        if ro is None or not self.final or ro.status not in ("fell", "diverged"):
            raise InputError("this run does not fall" if self.final else "the run is still simulating")
        end = self._recorded_end()
        self.playback.seek(end, end)
        self.events.emit("status", end_text(ro.status, float(ro.t_sim)))
        return self.playback.t

    # --- push ------------------------------------------------------------------------------------
    def set_push_field(self, k: str, v: Any) -> None:
        """One field of the push form (validated when the push is applied, and here where it can be)."""
        if k == "body":
            v = check_choice(v, BODIES, "push body")
        elif k in ("force", "direction", "start", "duration"):
            lo, hi = {"force": (0.0, FORCE_MAX), "direction": (-180.0, 180.0),
                      "start": (0.0, 600.0), "duration": DURATION_RANGE}[k]
            v = check_number(v, lo, hi, f"push {k}")
        else:
            raise InputError(f"unknown push setting {short_repr(k)}")
        self.push_form[k] = v

    @_locked
    def apply_push(self, now: bool = False) -> Push:
        """Re-simulate with the form's push (at the playback time with now=True)."""
        f = dict(self.push_form)
        if now:
            f["start"] = round(self.playback.t, 3)
        push = check_push(f["body"], f["force"], f["direction"], f["start"], f["duration"],
                          self.state.objective.t_max)
        self.state.set_push(push)
        self._restart()
        if now:
            self.playback.seek(push.start, push.start)
        return push

    def _finished_run_unpushed(self):
        """The current settings without their push, once their full run is done (what the probes start from)."""
        if self.rollout is None or not self.final:
            raise InputError("wait for the full run first")
        return dataclasses.replace(self.state.snapshot(), push=None)

    @_locked
    def find_robustness(self) -> None:
        """Start the bisection for the largest forward and backward push the current gait survives."""
        snap = self._finished_run_unpushed()
        self.robustness = None
        self.probe.request(self.state.generation, snap, self.rollout, self.push_form["body"])
        self.events.emit("robustness", "*robustness: starting…*")

    @_locked
    def check_time_steps(self) -> None:
        """Start the current run (without its push) at the step sweep's time steps, in the background."""
        snap = self._finished_run_unpushed()
        self.step_check = None
        self.step_probe.request(self.state.generation, snap, float(snap.objective.t_max))
        self.events.emit("step_check", "*time steps: starting…*")

    def _on_probe(self, name: str, generation: int, res) -> None:
        """A background probe's progress: kept as self.<name> and shown by the event of that name."""
        with self.lock:
            if generation != self.state.generation:
                return  # the settings changed since
            setattr(self, name, res)
            self.events.emit(name, res.text())

    @_locked
    def pin_reference(self) -> str:
        """Keep the current full run as B, drawn beside later runs (A) in the channel charts."""
        if self.rollout is None or not self.final or self.full is None:
            raise InputError("wait for the full run first")
        d = self.state.diff()
        label = self.state.preset.name + (f" ({d.text()} changed)" if d else "")
        self.reference = (self.rollout, self.full, label)
        self.events.emit("reference", self.rollout)
        self.events.emit("summary", self.summary_markdown())
        return label

    @_locked
    def clear_reference(self) -> None:
        self.reference = None
        self.events.emit("reference", None)
        self.events.emit("summary", self.summary_markdown())

    @_locked
    def clear_push(self) -> None:
        if self.state.push is not None:
            self.state.set_push(None)
            self._restart()

    @_locked
    def set_speed(self, v: Any) -> None:
        self.playback.set_speed(v)

    def set_follow(self, v: Any) -> None:
        if not isinstance(v, bool):
            raise InputError(f"follow = {short_repr(v)} is not true/false")
        self.scene.follow = v
        self._force = True

    def _on_muscle_pick(self, client, muscle: int | None) -> None:
        """A click on the muscles in the 3D view: name the muscle in the page (and on the model)."""
        self._force = True  # draw the label now, also while paused
        self.events.emit("muscle", self.muscle_text())

    def muscle_text(self) -> str:
        """The page's line about the muscle last clicked in the 3D view."""
        from .muscles3d import muscle_title

        sel = self.scene.selected_muscle()
        if sel is None:
            return "*Click a muscle in the 3D view to name it.*"
        name, a = sel
        return f"Muscle: **{name}** · {muscle_title(name)} · activation {a:.2f} when clicked"

    def set_overlay(self, which: str, v: Any) -> None:
        if not isinstance(v, bool):
            raise InputError(f"{which} = {short_repr(v)} is not true/false")
        setattr(self.scene, "show_muscles" if which == "muscles" else "show_grf", v)
        self._force = True

    # --- simulation results --------------------------------------------------------------------
    def _on_sim_update(self, upd: SimUpdate) -> None:
        with self.lock:
            if upd.generation != self.state.generation:
                return  # stale
            if upd.phase == "error":
                self.sim_error = upd.message
                self.final = True
                self.events.emit("summary", f"**Simulation error:** {upd.message}")
                self.notify(None, "Simulation error", upd.message)
                return
            if upd.phase == "preview":
                self.preview, self.preview_wall_s = upd.summary, upd.wall_s
                if self.rollout is None or len(upd.rollout.time) > len(self.rollout.time):
                    self.rollout = upd.rollout
            elif upd.phase == "partial":
                if self.rollout is None or len(upd.rollout.time) >= len(self.rollout.time):
                    self.rollout = upd.rollout
            elif upd.phase == "final":
                self.full, self.final_wall_s = upd.summary, upd.wall_s
                self.rollout = upd.rollout
                self.final = True
                self.events.emit("final", upd.rollout)
            self.events.emit("summary", self.summary_markdown())
            self._force = True

    def summary_markdown(self) -> str:
        lines = []
        if self.preview is not None:
            h = self.preview.horizon
            lines.append(f"**Preview ({h:g} s):** {self.preview.text}"
                         + (f" <small>({self.preview_wall_s:.2f} s)</small>" if self.preview_wall_s else ""))
        if self.full is not None and (self.preview is None or self.full.horizon > self.preview.horizon):
            lines.append(f"**Full run ({self.full.horizon:g} s):** {self.full.text}")
        elif not self.final:
            lines.append("*full run simulating…*")
        if self.reference is not None:
            _, s, label = self.reference
            lines.append(f"**B (pinned, {label}):** {s.text}")
        push = self.state.push
        if push is not None:
            res = self.full.push_result if self.full is not None else None
            lines.append(f"**Push:** {push.text()}" + (f" · {recovery_text(push, res)}" if res else " · *simulating…*"))
        lines.append(f"<small>Physics: {self.state.physics().label} · time step {self.state.timestep_label()}</small>")
        return "  \n".join(lines)

    def metrics_markdown(self, t: float, i: int | None) -> str:
        s = self.full or self.preview
        g = s.data if s else {}

        def f(v, fmt, unit=""):
            return (fmt.format(v) + unit) if isinstance(v, (int, float)) and math.isfinite(v) else "–"
        dist = None
        if self.rollout is not None and i is not None and len(self.rollout.com):
            dist = float(self.rollout.com[i, 0] - self.rollout.com[0, 0])
        cls = s.gait_class if s else "–"
        jtxt = f(s.J, "{:.4g}") if s else "–"
        jlab = f"J ({s.horizon:g} s)" if s else "J"
        rows = [("time", f(t, "{:.2f}", " s")), ("distance (COM)", f(dist, "{:.2f}", " m")),
                ("velocity", f(g.get("velocity"), "{:.2f}", " m/s")),
                ("stride length", f(g.get("stride_length"), "{:.2f}", " m")),
                ("stride duration", f(g.get("stride_duration"), "{:.2f}", " s")),
                ("gait", cls), (jlab, jtxt)]
        return "| | |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)

    # --- rendering ---------------------------------------------------------------------------------
    def _pose_at(self, t: float):
        """(qpos, activation, grf, sample index) at playback time t from the record (or the initial pose)."""
        ro = self.rollout
        if ro is None or len(ro.time) == 0:
            snap = self.state.snapshot()
            return self.scene.initial_qpos(snap.coords), None, None, None
        i, j, w = sample_index(ro.time, t)
        coords = (1 - w) * ro.coords[i] + w * ro.coords[j]
        qpos = np.zeros(self.scene.model.nq)
        qpos[self.scene.lay.qpos_adr] = coords
        k = j if w >= 0.5 else i
        return qpos, ro.activation[k], ro.grf[k], k

    def _render_loop(self) -> None:
        period = 1.0 / self.fps
        last = time.perf_counter()
        deadline = last
        last_drawn = None
        next_slow = next_plot = next_opt = 0.0
        while not self._closing.is_set():
            now = time.perf_counter()
            dt, last = now - last, now
            try:
                with self.lock:
                    ro = self.rollout
                    avail = self._recorded_end() if ro is not None and len(ro.time) else None
                    status = ro.status if ro is not None else "running"
                    # the run's own end time (the summary's), not the last 10 ms sample before it
                    t_end = float(ro.t_sim) if ro is not None else 0.0
                    stopped = self.playback.advance(dt, avail, self.final,
                                                    end_text(status, t_end) if self.final else "")
                    if stopped:
                        self.events.emit("status", self.playback.message)
                        if status in ("fell", "diverged"):
                            self.notify(None, "Playback stopped", self.playback.message, color="yellow")
                    t = self.playback.t
                    key = (t, id(ro))
                    draw = key != last_drawn or self._force
                    if draw:
                        qpos, act, grf, i = self._pose_at(t)
                        self._force = False
                    else:
                        i = None if ro is None else sample_index(ro.time, t)[0]
                if draw:
                    self.scene.show(qpos, act, grf)
                    last_drawn = key
                    self.frames += 1
                    self._frame_times.append(now)
                    if len(self._frame_times) > 200:
                        del self._frame_times[:100]
                if now >= next_slow:
                    next_slow = now + 0.1
                    with self.lock:
                        end = f" / {self.state.objective.t_max:g} s"
                        mode = ("playing" if self.playback.playing else "paused") + f" at {self.playback.speed:g}x"
                        if self.playback.waiting:
                            mode += " · waiting for the simulation"
                        self.events.emit("clock", f"**t = {t:.2f} s**{end} · {mode}", self.metrics_markdown(t, i), t)
                if now >= next_plot:
                    next_plot = now + 0.2
                    with self.lock:
                        ro = self.rollout
                    self.events.emit("record", ro, t)
                if now >= next_opt:
                    next_opt = now + 0.3
                    self._opt_tick()
                    with self.lock:
                        self.events.emit("tick")
            except Exception as e:  # noqa: BLE001 - the loop must survive anything
                log_error("render loop", e)
                time.sleep(0.5)
            # absolute deadlines: a late wake-up (busy CPU) shortens the next sleep instead of adding up
            deadline += period
            slack = deadline - time.perf_counter()
            if slack < -period:
                deadline = time.perf_counter()  # too far behind: do not try to catch up with a burst
            elif slack > 0:
                time.sleep(slack)

    def measured_fps(self) -> float:
        ft = self._frame_times[-60:]
        if len(ft) < 2 or ft[-1] == ft[0]:
            return 0.0
        return (len(ft) - 1) / (ft[-1] - ft[0])

    def _on_connect(self, client: viser.ClientHandle) -> None:
        """A new tab: a side view of the model (the scene itself is shared). A tab that closed before
        this ran gets nothing: a message queued for it would never be delivered."""
        if client.client_id not in self.server.get_clients():
            return
        try:
            self.set_camera(client, "Side")
        except Exception:  # noqa: BLE001
            pass

    def set_camera(self, client, view: Any) -> None:
        """Put one tab's camera at a preset view of the model (the pelvis is at x = 0 when following)."""
        v = check_choice(view, tuple(CAMERAS), "camera view")
        pos, look = CAMERAS[v]
        with client.atomic():
            client.camera.position = pos
            client.camera.look_at = look
            client.camera.up_direction = (0.0, 0.0, 1.0)

    def screenshot(self, client) -> None:
        """The tab's 3D view at the tab's size as a PNG download (rendered by the browser; sent as
        JPEG, which stays under the websocket's message limit)."""
        import io

        import matplotlib.image

        h = int(client.camera.image_height or 900)
        w = int(client.camera.image_width or 1400)
        img = client.get_render(height=min(h, 2160), width=min(w, 3840), transport_format="jpeg", timeout=30.0)
        buf = io.BytesIO()
        matplotlib.image.imsave(buf, np.asarray(img), format="png")
        client.send_file_download(f"{self.state.name}_t{self.playback.t:.2f}s.png", buf.getvalue(),
                                  save_immediately=True)

    # --- optimisation ---------------------------------------------------------------------------
    def set_opt_field(self, k: str, v: Any) -> None:
        self.opt_form.set(k, v)
        self.events.emit("settings")

    def opt_start(self) -> None:
        ckpt = self.optimizer.start(self.state.current_preset(), self.opt_form)
        self.events.emit("optimise", self.optimizer.progress,
                         f"*{self.optimizer.progress.message}* (checkpoint `{ckpt.name}`)")

    def opt_stop(self) -> None:
        self.optimizer.stop()
        self._opt_tick(force=True)

    def opt_load_best(self) -> None:
        best = self.optimizer.best_params()
        if best is None:
            raise InputError("no best parameters yet: start an optimisation and wait for a generation")
        self.set_params_vector(best)
        self.optimizer.note_loaded(best)

    def _opt_tick(self, force: bool = False) -> None:
        opt = self.optimizer
        if opt.job is None:
            return
        events = opt.poll(blocking=force)
        if events is None:
            return  # the controller is busy (starting or stopping): next tick
        if not events and not force and not self._opt_dirty:
            return
        self._opt_dirty = bool(events) or opt.running
        p = opt.progress

        def f(v, fmt):
            return fmt.format(v) if v is not None else "–"
        eta = f(p.eta_s, "{:.0f} s")
        self.events.emit("optimise", p, (
            f"**{'running' if p.running else p.message or 'idle'}** · generation {p.generation}/{p.generations}  \n"
            f"best J {f(p.best, '{:.5g}')} · median J {f(p.median, '{:.5g}')} · sigma {f(p.sigma, '{:.3g}')}  \n"
            f"{p.evals} evals · {f(p.evals_per_s, '{:.1f}')} evals/s · ETA {eta}"))

    # --- rerun ---------------------------------------------------------------------------------------
    def _write_rrd(self) -> Path:
        with self.lock:
            ro = self.rollout
            final = self.final
        if ro is None:
            raise InputError("no simulation record yet; wait for the preview")
        try:
            from app.rerun_log import write_rrd
        except ImportError as e:
            raise InputError(f"Rerun export is not available: {e}") from None
        path = self.workdir / f"{self.state.name}{'' if final else '_partial'}.rrd"
        write_rrd(ro, path)
        return path

    def download_rrd(self, client) -> None:
        path = self._write_rrd()
        client.send_file_download(path.name, path.read_bytes(), save_immediately=True)

    def start_rerun_web(self) -> str:
        """Serve the current run in the Rerun web viewer on 127.0.0.1; returns the link."""
        link = self.rerun.start(self._write_rrd())
        self.events.emit("rerun", f"Rerun web viewer: [{link}]({link})")
        return link

    def stop_rerun_web(self) -> None:
        self.rerun.stop()

    # --- lifecycle -------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop threads, the optimisation and the Rerun viewer; remove the temporary work folder."""
        self._closing.set()
        self._render_thread.join(timeout=3)
        self.runner.stop()
        self.probe.stop()
        self.step_probe.stop()
        self.optimizer.close()
        self.stop_rerun_web()
        if self._own_workdir:
            shutil.rmtree(self.workdir, ignore_errors=True)


def log_error(where: str, e: BaseException) -> None:
    """One line on stderr for an unexpected error: what, and the innermost frame it came from."""
    tb = traceback.extract_tb(e.__traceback__)
    at = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    msg = " ".join(str(e).split())[:300]
    print(f"reflexgait: error in {where}{at}: {type(e).__name__}: {msg}", file=sys.stderr, flush=True)


def serve(host: str = "127.0.0.1", port: int = 8080, preset: str = DEFAULT_PRESET, rerun_port: int | None = None,
          token: str | None = None, **kw) -> tuple[viser.ViserServer, TunerApp]:
    """Start a viser server with the tuner on it (returns immediately; threads keep it running).
    With `token`, every HTTP request and websocket must carry it (see app.ui.access)."""
    from . import access

    server = viser.ViserServer(host=host, port=port, label="reflexgait", verbose=False)
    try:
        access.install(server, token)
        app = TunerApp(server, preset=preset, rerun_port=rerun_port, **kw)
    except BaseException:
        server.stop()
        raise
    return server, app


__all__ = ["DEFAULT_PRESET", "TunerApp", "PresetLibrary", "serve"]
