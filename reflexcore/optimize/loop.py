"""The CMA-ES loop: ask, evaluate, tell, checkpoint, log, stop rule; several seeds one after another."""
from __future__ import annotations

import csv
import dataclasses
import io
import os
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .. import pathway
from ..atomic import atomic_write
from ..preset import Preset
from .backends import make_backend
from .checkpoint import (_ask, _new_state, _remove_stale_temps, check_checkpoint, load_checkpoint, restore_es,
                         save_checkpoint)
from .settings import CheckpointError, OptimizeResult, OptimizeSettings, _is_int

LOG_COLUMNS = ("generation", "best", "median", "sigma", "evals", "wall_s")
_REL_FLOOR = 1e-300


def mean_relative_improvement(best: Sequence[float], window: int) -> float | None:
    """Mean over the last `window` generations of (b_{k-1} - b_k) / |b_{k-1}|, per generation;
    `best` is the best-so-far J after generations 1..g. None while g <= window."""
    b = np.asarray(best, dtype=float)
    if b.size <= window:
        return None
    prev, cur = b[-window - 1:-1], b[-window:]
    return float(np.mean((prev - cur) / np.maximum(np.abs(prev), _REL_FLOOR)))


def converged(best: Sequence[float], window: int, min_progress: float) -> bool:
    """The paper's stop rule (module doc): mean relative improvement over `window` below min_progress."""
    r = mean_relative_improvement(best, window)
    return r is not None and r < min_progress


def _csv_rows(rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for r in rows:
        w.writerow([r[c] if isinstance(r[c], int) else repr(float(r[c])) for c in LOG_COLUMNS])
    return buf.getvalue()


def _rewrite_log(path, history) -> None:
    """CSV with a header and one row per finished generation, from the checkpoint's history (atomic)."""
    atomic_write(path, (",".join(LOG_COLUMNS) + "\n" + _csv_rows(history)).encode())


def _append_log(path, row) -> None:
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(_csv_rows([row]))
        fh.flush()


def _result(state: dict, seed: int) -> OptimizeResult:
    bp = state["best_params"]
    return OptimizeResult(best_params=None if bp is None else np.array(bp, dtype=float),
                          best_cost=float(state["best_cost"]), generations=int(state["generation"]),
                          evaluations=int(state["evaluations"]), wall_s=float(state["wall_s"]),
                          stop_reason=str(state["stop_reason"]), seed=seed, history=list(state["history"]))


def _stop_reason(state, settings, es, stop_event, t0, gen0) -> str | None:
    if stop_event is not None and stop_event.is_set():
        return "stopped"
    if state["generation"] >= settings.generations:
        return "generations"
    if settings.min_progress > 0 and converged([r["best"] for r in state["history"]], settings.window,
                                               settings.min_progress):
        return "converged"
    if state["generation"] > 0:
        st = es.stop()
        if st:
            return "cma:" + ",".join(sorted(st))
    if settings.wall_time is not None and state["generation"] > gen0 and time.monotonic() - t0 >= settings.wall_time:
        return "wall_time"
    return None


def optimize(preset: Preset, settings: OptimizeSettings, *, checkpoint: str | os.PathLike | None = None,
             resume: bool = False, log_csv: str | os.PathLike | None = None,
             progress: Callable[[dict], None] | None = None, stop_event=None,
             score: Callable | None = None) -> OptimizeResult:
    """Run CMA-ES on `preset`'s objective from its params (module doc for rules and formats).

    checkpoint: file rewritten atomically after every generation (None: no checkpoint).
    resume: continue from `checkpoint` (CheckpointError if missing, corrupt or mismatched); otherwise a
    fresh run that overwrites it. log_csv: CSV of LOG_COLUMNS, one row per generation (rewritten from
    the checkpoint's history at start, appended after). progress(event) after every generation and once
    with done=True. stop_event: anything with is_set(); checked between generations.
    score: optional search-shaping cost, score(P, evaluation) -> (N,) costs used instead of the
    objective's J, for candidates P (N, 71) and their evaluation (it may simulate more itself:
    tools/staged_search.py's speed weighting and perturbed variants); None ranks by the preset's J.
    """
    settings.validate()
    if resume and checkpoint is None:
        raise CheckpointError("resume needs a checkpoint file")
    state = load_checkpoint(checkpoint) if resume else None
    if state is not None:
        check_checkpoint(state, preset, settings, checkpoint)
        state["settings"] = dataclasses.asdict(settings)
    else:
        state = _new_state(preset, settings)
    for f in (checkpoint, log_csv):
        if f is not None:
            _remove_stale_temps(f)
    backend = make_backend(preset, settings)
    total = settings.generations
    t0 = time.monotonic()
    gen0, evals0, wall0 = state["generation"], state["evaluations"], state["wall_s"]
    es = restore_es(preset, settings, state["costs"])

    def event(row_or_none, done=False):
        g = state["generation"]
        el = time.monotonic() - t0
        ng = g - gen0
        ev = {"generation": g, "seed": int(settings.seed), "best": float(state["best_cost"]),
              "evals": int(state["evaluations"]), "wall_s": float(state["wall_s"]), "sigma": float(es.sigma),
              "evals_per_s": (state["evaluations"] - evals0) / el if el > 0 else 0.0,
              "eta_s": max(0, total - g) * el / ng if ng > 0 else None,
              "best_params": None if state["best_params"] is None else [float(x) for x in state["best_params"]],
              "done": done}
        if row_or_none is not None:
            ev.update(gen_best=row_or_none["gen_best"], median=row_or_none["median"])
        elif state["history"]:
            ev.update(gen_best=state["history"][-1]["gen_best"], median=state["history"][-1]["median"])
        else:
            ev.update(gen_best=None, median=None)
        if done:
            ev["stop_reason"] = state["stop_reason"]
            ev["eta_s"] = 0.0
        return ev

    try:
        if log_csv is not None:
            _rewrite_log(log_csv, state["history"])
        while True:
            reason = _stop_reason(state, settings, es, stop_event, t0, gen0)
            if reason:
                break
            X = _ask(es, state["generation"])  # generation 0 holds the starting mean: never worse than it
            P = np.array(X, dtype=float)
            for x in P:
                try:
                    pathway.validate_vector(x)
                except pathway.ParameterError as e:  # the bound transform guarantees this never happens
                    raise RuntimeError(f"CMA-ES proposed an out-of-bounds candidate: {e}") from None
            ev = backend(P)
            cost = np.asarray(ev.cost if score is None else score(P, ev), dtype=float)
            if cost.shape != (len(P),):
                raise RuntimeError(f"evaluation returned {cost.shape} costs for {len(P)} candidates")
            es.tell(X, cost.tolist())
            state["costs"].append(cost.tolist())
            i = int(np.argmin(cost))
            if cost[i] < state["best_cost"]:
                state["best_cost"], state["best_params"] = float(cost[i]), P[i].copy()
            state["generation"] += 1
            state["evaluations"] += len(P)
            state["wall_s"] = wall0 + (time.monotonic() - t0)
            row = {"generation": state["generation"], "best": float(state["best_cost"]),
                   "gen_best": float(cost[i]), "median": float(np.median(cost)), "sigma": float(es.sigma),
                   "evals": int(state["evaluations"]), "wall_s": float(state["wall_s"])}
            state["history"].append(row)
            state["stop_reason"] = None
            if checkpoint is not None:
                save_checkpoint(checkpoint, state)
            if log_csv is not None:
                _append_log(log_csv, row)
            if progress is not None:
                progress(event(row))
        state["stop_reason"] = reason
        if checkpoint is not None:
            save_checkpoint(checkpoint, state)
    finally:
        backend.close()
    if progress is not None:
        progress(event(None, done=True))
    if state["best_params"] is None:  # stopped before the first generation: the mean is all we have
        state["best_params"] = np.array(preset.params, dtype=float)
    return _result(state, int(settings.seed))


# --- several seeds ---------------------------------------------------------------------------------
def seed_path(path: str | os.PathLike | None, seed: int, seeds: int) -> Path | None:
    """Per-seed file: `path` itself for a single run, else '<path>.seed<N>' (CSV: '<stem>.seed<N>.csv')."""
    if path is None:
        return None
    p = Path(path)
    if seeds == 1:
        return p
    if p.suffix.lower() == ".csv":
        return p.with_name(f"{p.stem}.seed{seed}.csv")
    return p.with_name(f"{p.name}.seed{seed}")


def optimize_seeds(preset: Preset, settings: OptimizeSettings, seeds: int = 1, *, checkpoint=None,
                   resume: bool = False, log_csv=None, progress=None, stop_event=None,
                   on_start: Callable[[int], None] | None = None) -> list[OptimizeResult]:
    """K = `seeds` independent runs with seeds settings.seed, +1, ..., one after the other, each with its
    own checkpoint and log (seed_path). With resume, a seed whose checkpoint exists continues it and
    one without starts fresh. A stop request ends the series. on_start(seed) before each run."""
    if not _is_int(seeds) or seeds < 1:
        raise ValueError(f"seeds = {seeds!r} out of range [1, inf) (an integer)")
    settings.validate()
    if resume and checkpoint is None:
        raise CheckpointError("resume needs a checkpoint file")
    if resume and seeds > 1 and not any(seed_path(checkpoint, settings.seed + k, seeds).is_file()
                                        for k in range(seeds)):
        raise CheckpointError(f"{checkpoint}: no checkpoint of any of the {seeds} seeds "
                              f"({seed_path(checkpoint, settings.seed, seeds)}, ...)")
    out = []
    for k in range(seeds):
        s = dataclasses.replace(settings, seed=settings.seed + k)
        ck = seed_path(checkpoint, s.seed, seeds)
        if on_start is not None:
            on_start(s.seed)
        r = optimize(preset, s, checkpoint=ck, resume=bool(resume and ck is not None and (seeds == 1 or ck.is_file())),
                     log_csv=seed_path(log_csv, s.seed, seeds), progress=progress, stop_event=stop_event)
        out.append(r)
        if r.stop_reason == "stopped":
            break
    return out


def best_of(results: Sequence[OptimizeResult]) -> OptimizeResult:
    """The run with the lowest J (the first on ties)."""
    return min(results, key=lambda r: r.best_cost)
