"""The Optimise tab's engine, without GUI: one reflexcore.optimize.OptimizationJob at a time.

The job runs in its own process; `poll()` drains its progress events. Checkpoints live in a
per-server work folder, one file per (objective, initial state, starting mean, popsize, sigma,
seed, duration): Stop then Start with the same settings resumes (also after "load best into
sliders": the run keeps its own starting mean), changed settings start a new run from the sliders.
"""
from __future__ import annotations

import hashlib
import inspect
import json
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reflexcore.preset import Preset

from .tuner_state import OptimizeForm, objective_for_choice
from .validation import InputError


def _optimize_module():
    try:
        from reflexcore import optimize
    except ImportError as e:
        raise InputError(f"optimisation is not available: {e}") from None
    return optimize


def _kwargs_for(cls, wanted: dict) -> dict:
    """The entries of `wanted` that cls's constructor accepts (the settings class may grow)."""
    try:
        params = inspect.signature(cls).parameters
    except (TypeError, ValueError):
        return wanted
    if any(p.kind == p.VAR_KEYWORD for p in params.values()):
        return wanted
    return {k: v for k, v in wanted.items() if k in params}


@dataclass
class Progress:
    """Latest state of the optimisation, for the panel."""
    running: bool = False
    generation: int = 0
    generations: int = 0
    best: float | None = None
    median: float | None = None
    sigma: float | None = None
    evals: int = 0
    evals_per_s: float | None = None
    eta_s: float | None = None
    done: bool = False
    message: str = ""
    history_gen: list[int] = field(default_factory=list)
    history_best: list[float] = field(default_factory=list)
    history_median: list[float] = field(default_factory=list)

    @property
    def fraction(self) -> float:
        return min(1.0, self.generation / self.generations) if self.generations else 0.0


def _finite(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


class OptimizerController:
    """Start/stop/poll one optimisation job; thread-safe."""

    def __init__(self, workdir: Path, workers: int = 1):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.workers = workers
        self.lock = threading.RLock()
        self.job = None
        self.progress = Progress()
        self._best: np.ndarray | None = None
        self.checkpoint: Path | None = None
        self._origin_params: np.ndarray | None = None  # starting mean of the last job
        self._loaded: np.ndarray | None = None         # the best last loaded into the sliders

    def checkpoint_for(self, preset: Preset, form: OptimizeForm) -> Path:
        """Checkpoint file of a run from `preset` (its objective as the run uses it) with the form's
        settings (generations excluded: asking for more of them resumes)."""
        key = json.dumps({
            "objective": preset.objective.to_dict(), "pos": preset.init_positions, "vel": preset.init_velocities,
            "mean": [float(x) for x in preset.params], "popsize": form.popsize, "sigma": form.sigma,
            "seed": form.seed, "duration": form.duration}, sort_keys=True)
        return self.workdir / f"opt_{hashlib.sha1(key.encode()).hexdigest()[:16]}.ckpt"

    @property
    def running(self) -> bool:
        with self.lock:
            return bool(self.job is not None and getattr(self.job, "running", False))

    def start(self, current: Preset, form: OptimizeForm) -> Path:
        """Start (or resume) an optimisation from `current` (mean = its params, its initial state) with
        the form's objective; InputError if one is already running or the module is missing."""
        opt = _optimize_module()
        with self.lock:
            if self.running:
                raise InputError("an optimisation is already running; stop it first")
            obj = objective_for_choice(form.objective, current.objective, form.duration)

            def run_preset(mean) -> Preset:
                return Preset(name=current.name, description=current.description, params=mean,
                              init_positions=current.init_positions, init_velocities=current.init_velocities,
                              objective=obj, meta=current.meta)
            preset = run_preset(np.asarray(current.params, float))
            ckpt = self.checkpoint_for(preset, form)
            if (self._origin_params is not None and self._loaded is not None
                    and np.array_equal(current.params, self._loaded)):
                # the sliders show the last run's own best: continue that run if nothing else changed
                p2 = run_preset(self._origin_params)
                c2 = self.checkpoint_for(p2, form)
                if c2.exists():
                    preset, ckpt = p2, c2
            mean = np.asarray(preset.params, float)
            settings = opt.OptimizeSettings(**_kwargs_for(opt.OptimizeSettings, dict(
                generations=form.generations, seed=form.seed, sigma=form.sigma, popsize=form.popsize,
                duration=form.duration, workers=self.workers)))
            resumed = ckpt.exists()
            try:
                job = opt.OptimizationJob(preset, settings, ckpt)
                job.start(resume=True)
            except (ValueError, RuntimeError, OSError) as e:  # OptimizeError/CheckpointError are ValueErrors
                raise InputError(f"cannot start the optimisation: {e}") from None
            self.job, self.checkpoint = job, ckpt
            self._origin_params = mean.copy()
            keep = resumed and self.progress.history_gen
            self.progress = Progress(running=True, generations=form.generations,
                                     message="resumed from checkpoint" if resumed else "started",
                                     history_gen=list(self.progress.history_gen) if keep else [],
                                     history_best=list(self.progress.history_best) if keep else [],
                                     history_median=list(self.progress.history_median) if keep else [])
            if resumed and not keep:
                self._load_history(job)
            return ckpt

    def _load_history(self, job) -> None:
        try:
            hist = job.history()
        except Exception:  # noqa: BLE001 - history is a nicety
            return
        for ev in hist or []:
            self._record(ev)

    def _record(self, ev: dict) -> None:
        p = self.progress
        g = ev.get("generation")
        b = _finite(ev.get("best"))
        if g is None or b is None:
            return
        g = int(g)
        if p.history_gen and g <= p.history_gen[-1]:
            return
        p.history_gen.append(g)
        p.history_best.append(b)
        p.history_median.append(_finite(ev.get("median")) or float("nan"))

    def stop(self) -> None:
        with self.lock:
            if self.job is not None:
                try:
                    self.job.stop()
                finally:
                    self.poll()
                    self.progress.running = False
                    if not self.progress.done:  # a finished run stays "finished"
                        self.progress.message = "stopped (Start resumes)"

    def poll(self, blocking: bool = True) -> list[dict] | None:
        """Drain the job's new events into progress; returns them (None if not blocking and the
        controller is busy starting or stopping the job)."""
        if not self.lock.acquire(blocking=blocking):
            return None
        try:
            return self._poll()
        finally:
            self.lock.release()

    def _poll(self) -> list[dict]:
        with self.lock:
            job = self.job
            if job is None:
                return []
            try:
                events = list(job.poll() or [])
            except Exception as e:  # noqa: BLE001
                self.progress.message = f"optimisation error: {e}"
                self.progress.running = False
                return []
            p = self.progress
            for ev in events:
                if "error" in ev and ev["error"]:
                    p.message = f"optimisation error: {ev['error']}"
                if ev.get("generation") is not None:
                    p.generation = int(ev["generation"])
                for k in ("best", "median", "sigma", "evals_per_s", "eta_s"):
                    if k in ev:
                        setattr(p, k, _finite(ev[k]))
                if ev.get("evals") is not None:
                    p.evals = int(ev["evals"])
                if ev.get("best_params") is not None:
                    self._best = np.asarray(ev["best_params"], float)
                self._record(ev)
                if ev.get("done"):
                    p.done = True
                    reason = ev.get("stop_reason")
                    p.message = f"finished ({reason})" if reason else "finished"
            p.running = bool(getattr(job, "running", False))
            if not p.running and not p.done and events == [] and p.message in ("started", "resumed from checkpoint"):
                p.message = "ended"
            return events

    def note_loaded(self, params) -> None:
        """The sliders now hold `params` (this run's best): Start with them resumes the run."""
        with self.lock:
            self._loaded = np.array(params, float)

    def best_params(self) -> np.ndarray | None:
        """Best parameter vector so far (None before the first generation)."""
        with self.lock:
            if self.job is not None:
                try:
                    b = self.job.best_params()
                    if b is not None:
                        self._best = np.asarray(b, float)
                except Exception:  # noqa: BLE001 - fall back to the last event's
                    pass
            return None if self._best is None else self._best.copy()

    def close(self) -> None:
        with self.lock:
            if self.job is not None and self.running:
                try:
                    self.job.stop()
                except Exception:  # noqa: BLE001
                    pass
