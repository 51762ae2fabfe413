"""Staged CMA-ES gait search on top of reflexcore.optimize: lengthening stages, then the full objective.

Stages lengthen t_max (default 3, 6, 12, 20, 30 s) with the effort term off (w_act = 0); a stage
ends when the best candidate so far survives the stage's t_max at >= 50% of the target speed
(sv = 0) or >= 0.5 m/s in the right direction (sv = +-1; speed_fraction). A stage attempt that ends short of
it (stage_generations, the sigma floor, convergence) restarts from its best with a new seed, unless
keep_at_limit ends the stage at stage_generations and goes on from its best. A final
stage runs the preset's full objective (effort on) for final_generations; its result replaces the
effort-free survivor only if it still passes the last criterion (the full objective can prefer a
fall before the effort window). Every stage is a
checkpointed `optimize()` run: re-running the same command continues where it stopped. The result
is written as a preset with the whole stage history in [meta.search], restarted attempts included
(`abandoned`, counted in `generations_with_abandoned` and `wall_s_with_abandoned`).

speed_weight K (> 1) ranks the sv = 0 lengthening stages by K |1 - v/v_tgt| + (1 - t_sim/t_max):
with the paper's K = 1 a search can trade speed for survival (docs/search-log.md).

For the speed objectives of hopping and running (sv = +-1: J = -+d/t_max), a candidate that lunges
and falls beats one that survives standing, so their lengthening stages can use the target-speed
objective instead (early_v_tgt), which rewards survival at speed. Their criterion is then a
fraction of that v_tgt (speed_fraction 0.5 with early_v_tgt 3 asks for 1.5 m/s).

late_speed T0 measures the speed of those stages from T0 (s) on: the whole-body COM's travel over
[T0, end], which is what `reflexgait simulate`'s velocity (over whole strides after the first third)
measures, rather than d / t_max with its start-up transient.
steady_speed T0 instead takes the mean of |1 - v/v_tgt| over consecutive 1 s windows from T0 on
(steady_speed_error): an average over a gait that speeds up and falls can sit on the target, its
windows cannot.
stride_criterion makes the criterion that velocity itself (gait analysis of a recorded run).

scuff_weight W adds W x the scuffs per second (foot contacts shorter than 50 ms from 1 s on,
Evaluation.scuffs) to the lengthening stages' score, for toe clearance: on the paper's contact a
swing foot brushing the ground takes an impulse of about 4 N s (OpenSim's viscous friction).

knee_limit L (deg of OpenSim's knee_angle, > 0 hyperextended) adds knee_weight x the mean over 0.5 s
windows from 1 s on of the knee's excess over L (knee_excess) to the lengthening stages' score, and
makes a peak knee angle <= L after the first third part of their criterion: a walker that bends its
knee backwards in stance (the paper's "straight knee", here up to +30 deg) is pushed towards stance
knee flexion, as in the paper's Walk Fwd 2.

winter_weight W adds W x (1 - R) to the lengthening stages' score, R the candidate's correlation with
Winter's `winter_curve` (hip, knee, ankle or grf; gait.max_xcorr over the recorded run's cycles, 0 without a
whole cycle; with both_steps the worse step's): among survivors the gait nearer the human curve ranks first. winter_min makes R >= it part of
the criterion (it needs stride_criterion, whose recorded run measures R): the rows ask for R >= the paper's.

stride_weight W with stride_target T* (s) adds W x min(|T - T*| / T*, 1) to the lengthening stages' score, T
the recorded run's mean stride duration (1 x W without a whole stride; with both_steps the worse step's
error): a search that survival alone pulls
into long slow strides is held near a cadence (the paper's Walk Bkw: 0.69 s). stride_max makes T <= it part
of the criterion (with stride_criterion, whose recorded run measures T).

class_weight W with class_target C (walk, hop or run) adds W x gait.class_error(C) of the recorded run (its
phase, flight and double support; with both_steps the worse step's) to the lengthening stages' score:
a backward walker at the row's speed with flight phases and a limp (phase 0.36) is then pushed towards
the walk class, not only a speed. class_criterion makes the recorded run's gait class == C part of the
criterion (with stride_criterion).

timestep sets the simulations' step (s, default 1 ms). both_steps also simulates every candidate at
half of it and scores the worse run (finer_step), and a stage passes only if it passes at both: on
Hunt-Crossley contact a search at one step can find a trajectory of that step rather than a gait (a
backward walker that walked 30 s at 1 ms fell at 3.1 s at 0.5 ms). It costs 3x a one-step search.
fine_survival_only keeps both steps' runs and criterion but lets the half step's score count only where
that run falls: a walker that lives through both is ranked by its run at the search's own step, the step
the rows are measured at (a 0.5 ms run of one set can be 0.04 m/s faster than its 1 ms run, and the
worse of the two would then rank the speed of a run the rows never see). The recorded-run terms
(Winter, stride, class) still take the worse step.

Options are SearchPlan's fields (the command line tools/staged_search.py spells them --field-name);
run_search runs a plan. Experiment outcomes are in docs/search-log.md.
"""
from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

from . import gait, pathway, stability
from .atomic import atomic_write
from .evaluate import TRACK_DT, evaluate_batch, first_window_after
from .names import COORDS, KNEES
from .objective import PENALTY, cost_terms
from .optimize import OptimizeSettings, load_checkpoint, optimize
from .preset import T_MAX_MAX, Preset, keep_earlier, objective_for, save_preset
from .simulator import DEFAULT_TIMESTEP, SCUFF_FROM, BatchSimulator, simulate
from .summary import CURVES, summarize
from .tunability import recorded_summaries


def good_enough(preset, params, t_max: float, fraction: float, stride: bool = False,
                knee_limit: float | None = None, timestep: float = DEFAULT_TIMESTEP,
                winter: tuple[str, float] | None = None,
                stride_max: float | None = None, gait_class: str | None = None) -> tuple[bool, float, float, float]:
    """(passes, t_sim, velocity, J) of params under the stage objective: survives t_max at speed
    (>= fraction of the target speed for sv = 0, >= fraction m/s in the right direction for sv = +-1).
    The speed is d / t_max, or with `stride` gait.analyze's mean velocity over whole strides (what
    `reflexgait simulate` reports and the gait rows test). With knee_limit (deg) the peak knee angle
    of either leg after the first third of t_max must also be <= knee_limit. With winter = (curve, R_min) the
    recorded run's R against Winter's curve must be >= R_min (needs stride); with stride_max (s) its mean
    stride duration must be <= stride_max (needs stride); with gait_class its gait class must be that one
    (needs stride). timestep: of the simulation (s)."""
    obj = preset.objective
    if stride:  # one recorded run gives both the outcome and the strides
        r = simulate(params, preset.qpos_si(), preset.qvel_si(), t_max, physics=preset.physics, timestep=timestep)
        t_sim, j = float(r.t_sim), float(cost_terms(r.distance, r.t_sim, r.effort, obj)[0])
        lasted = r.status == "done"
        g = gait.analyze(r.time, r.coords, r.grf, r.com, r.body_weight, r.fell)
        v = g.mean_velocity if np.isfinite(g.mean_velocity) else 0.0
        stride_ok = stride_max is None or (np.isfinite(g.stride_duration) and abs(g.stride_duration) <= stride_max)
        class_ok = gait_class is None or g.gait_class == gait_class
        late = r.coords[r.time >= t_max / 3][:, list(KNEES)]
        knee = np.degrees(late.max()) if late.size else np.inf
        if winter is not None:
            R = summarize(r, dataclasses.replace(obj, t_max=t_max))[f"R_{winter[0]}"]
            winter_ok = R is not None and R >= winter[1]
    else:
        if winter is not None or stride_max is not None or gait_class is not None:
            raise ValueError("a Winter, stride-duration or gait-class criterion needs the recorded run: stride=True")
        stride_ok = class_ok = True
        ev = evaluate_batch(params[None, :], preset, duration=t_max, nthread=1, timestep=timestep)
        t_sim, v, j = float(ev.t_sim[0]), float(ev.distance[0]) / t_max, float(ev.cost[0])
        lasted = bool(ev.lasted[0])
        late = ev.knee_track[0, first_window_after(t_max / 3):]
        knee = np.degrees(np.nanmax(late)) if np.isfinite(late).any() else np.inf
    sign, need = (np.sign(obj.v_tgt), fraction * abs(obj.v_tgt)) if obj.sv == 0 else (obj.sv, fraction)
    knee_ok = knee_limit is None or knee <= knee_limit
    ok = lasted and sign * v >= need and knee_ok and (winter is None or winter_ok) and stride_ok and class_ok
    return bool(ok), t_sim, v, j


def search_steps(timestep: float, both_steps: bool) -> tuple[float, ...]:
    """The time steps (s) a search simulates every candidate at: its own, and with both_steps half of it too."""
    return (timestep, timestep / 2) if both_steps else (timestep,)


def good_enough_at(steps, preset, params, t_max: float, fraction: float, stride: bool = False,
                   knee_limit: float | None = None,
                   winter: tuple[str, float] | None = None,
                   stride_max: float | None = None, gait_class: str | None = None) -> tuple[bool, float, float, float]:
    """good_enough at every time step of `steps` (s): passes only if it passes at each; the outcome
    reported is the first failing step's (the first step's if all pass), so a log line shows what failed."""
    results = [good_enough(preset, params, t_max, fraction, stride, knee_limit, timestep=dt, winter=winter,
                           stride_max=stride_max, gait_class=gait_class) for dt in steps]
    return next((r for r in results if not r[0]), results[0])


def finer_step(preset, base_score, timestep: float, nthread: int, late_from: float | None = None,
               survival_only: bool = False):
    """A score(P, ev): the worse (larger) of base_score at the search's step (ev) and at half of it
    (timestep / 2, s), so a walker that survives only as a trajectory of one step size ranks as its
    worse run: on Hunt-Crossley contact a 1 ms and a 0.5 ms run of one gait can part within 0.4 s.
    survival_only: the half step's score counts only where its run falls (Evaluation.fell); where it lives
    through, the search's own step ranks the candidate (its speed is the one the rows measure)."""
    def score(P, ev):
        fine = evaluate_batch(P, preset, nthread=nthread, timestep=timestep / 2, late_from=late_from)
        own, half = np.asarray(base_score(P, ev), float), np.asarray(base_score(P, fine), float)
        worse = np.maximum(own, half)
        if not survival_only:
            return worse
        return np.where(fine.fell, worse, own)
    return score


STEADY_WINDOW = 1.0  # s: length of the windows of steady_speed_error


def steady_speed_error(track, v_tgt: float, t0: float, window: float = STEADY_WINDOW) -> np.ndarray:
    """(N,) mean over consecutive `window`-s windows from t0 (s) of |1 - v_w / v_tgt|, v_w the whole-body
    COM's mean speed over the window (Evaluation.com_track); only windows a simulation lived through
    count, NaN where there is none. A gait that speeds up from 1.0 to 1.7 m/s before it falls averages
    1.2 m/s but scores about 0.2 here; a steady 1.2 m/s scores 0."""
    track = np.atleast_2d(np.asarray(track, float))
    w = int(round(window / TRACK_DT))
    i0 = int(round(t0 / TRACK_DT))
    starts = np.arange(i0, track.shape[1] - w, w)
    if starts.size == 0:
        return np.full(track.shape[0], np.nan)
    v = (track[:, starts + w] - track[:, starts]) / window
    err = np.abs(1.0 - v / v_tgt)
    n = np.sum(np.isfinite(err), axis=1)
    total = np.nansum(err, axis=1)
    return np.where(n > 0, total / np.maximum(n, 1), np.nan)


KNEE_FROM = 1.0  # s: knee_excess ignores the start-up transient before this


def knee_excess(knee_track, limit_deg: float, t0: float = KNEE_FROM) -> np.ndarray:
    """(N,) deg: mean over the TRACK_DT windows from t0 (s) that a simulation lived through of
    max(0, peak knee angle - limit_deg) (Evaluation.knee_track; OpenSim's knee_angle, > 0 is
    hyperextension); 0 where there is none (a fall before t0 is ranked by its survival)."""
    track = np.degrees(np.atleast_2d(np.asarray(knee_track, float)))
    ex = np.maximum(track[:, first_window_after(t0):] - limit_deg, 0.0)
    n = np.sum(np.isfinite(ex), axis=1)
    return np.where(n > 0, np.nansum(ex, axis=1) / np.maximum(n, 1), 0.0)


def knee_shaped(base_score, weight: float, limit_deg: float):
    """base_score(P, ev) + weight x knee_excess(ev.knee_track, limit_deg) (score units per deg)."""
    def score(P, ev):
        return np.asarray(base_score(P, ev), float) + weight * knee_excess(ev.knee_track, limit_deg)
    return score


def recorded_shaped(preset, base_score, terms, nthread: int, steps: tuple[float, ...] = (DEFAULT_TIMESTEP,)):
    """A score(P, ev): base_score plus, for each of `terms` (summaries -> (N,) score units), its worst over the
    time steps `steps` (s), the summaries those of each candidate's recorded run of the stage's t_max
    (tunability.recorded_summaries): one more simulation per step serves every term."""
    def score(P, ev):
        runs = [recorded_summaries(preset, np.atleast_2d(P), preset.objective.t_max, timestep=dt, nthread=nthread)
                for dt in steps]
        extra = sum(np.max([term(rows) for rows in runs], axis=0) for term in terms)
        return np.asarray(base_score(P, ev), float) + extra
    return score


def winter_term(weight: float, curve: str):
    """summaries -> weight x (1 - max(R, 0)), R each run's correlation with Winter's `curve` (0 without a
    whole cycle)."""
    if curve not in CURVES:
        raise ValueError(f"curve = {curve!r} not one of {', '.join(CURVES)}")

    def term(rows):
        R = np.array([r[f"R_{curve}"] for r in rows], float)  # None (no whole cycle) -> NaN
        return weight * (1.0 - np.clip(np.nan_to_num(R, nan=0.0), 0.0, 1.0))
    return term


def stride_error(duration, target: float) -> np.ndarray:
    """min(|T - target| / target, 1) of each mean stride duration T (s; its sign ignored), 1 where NaN."""
    T = np.abs(np.asarray(duration, float))
    return np.where(np.isfinite(T), np.minimum(np.abs(T - target) / target, 1.0), 1.0)


def stride_term(weight: float, target: float):
    """summaries -> weight x stride_error(T, target), T each run's mean stride duration (s)."""
    return lambda rows: weight * stride_error([r["stride_duration"] for r in rows], target)


def class_term(weight: float, target: str):
    """summaries -> weight x gait.class_error(target) of each run's phase, flight and double support."""
    if target not in gait.CLASSES:
        raise ValueError(f"class_target = {target!r} not one of {', '.join(gait.CLASSES)}")

    def term(rows):
        col = lambda k: np.array([r[k] for r in rows], float)  # None (no whole stride) -> NaN, as winter_term
        return weight * gait.class_error(target, col("phase_lr"), col("flight"), col("double_support"))
    return term


def winter_shaped(preset, base_score, weight: float, curve: str, nthread: int,
                  steps: tuple[float, ...] = (DEFAULT_TIMESTEP,)):
    """base_score + winter_term over a recorded run per step of `steps` (s), the worse step's counting: the
    two steps' trajectories can differ."""
    return recorded_shaped(preset, base_score, [winter_term(weight, curve)], nthread, steps)


def stride_shaped(preset, base_score, weight: float, target: float, nthread: int,
                  steps: tuple[float, ...] = (DEFAULT_TIMESTEP,)):
    """base_score + stride_term over a recorded run per step of `steps` (s), the worse step's counting."""
    return recorded_shaped(preset, base_score, [stride_term(weight, target)], nthread, steps)


def scuff_rate(ev) -> np.ndarray:
    """(N,) 1/s: scuffs (Evaluation.scuffs) per second lived after simulator.SCUFF_FROM (at least 1 s)."""
    return np.asarray(ev.scuffs, float) / np.maximum(np.asarray(ev.t_sim, float) - SCUFF_FROM, 1.0)


def scuff_shaped(base_score, weight: float):
    """base_score(P, ev) + weight x scuff_rate(ev) (score units per scuff per second)."""
    def score(P, ev):
        return np.asarray(base_score(P, ev), float) + weight * scuff_rate(ev)
    return score


def speed_shaped(obj, weight: float, late_from: float | None = None, steady_from: float | None = None):
    """A score(P, evaluation) for optimize(): the sv = 0 cost with its speed term weighted by `weight`.
    With late_from (s) the speed is the COM's over [late_from, end] (ev.late_distance) for a candidate
    that lasts > late_from + 2 s, the objective's v_mean otherwise. With steady_from (s) the speed term is
    steady_speed_error from that time (for a candidate that lived through one window; the objective's
    otherwise): a walker that speeds up and falls cannot look on target by its average.

    The paper's J_vel = |1 - v_mean/v_tgt| + (1 - t_sim/t_max) ranks a slow survivor (0.36 m/s) above a
    walker at the target speed that falls in the first quarter of t_max; weight K > 1 reverses that, so stages lengthen survival at
    speed. Non-finite outcomes keep the objective's PENALTY. None when it would change nothing."""
    if obj.sv != 0 or (weight == 1.0 and late_from is None and steady_from is None):
        return None

    def score(P, ev):
        t_sim = np.asarray(ev.t_sim, float)
        survival = 1.0 - t_sim / obj.t_max
        speed = np.asarray(ev.j_vel, float) - survival
        if late_from is not None:
            late = t_sim > late_from + 2.0
            v = np.asarray(ev.late_distance, float) / np.where(late, t_sim - late_from, 1.0)
            speed = np.where(late, np.abs(1.0 - v / obj.v_tgt), speed)
        if steady_from is not None:
            steady = steady_speed_error(ev.com_track, obj.v_tgt, steady_from)
            speed = np.where(np.isfinite(steady), steady, speed)
        j = obj.w_vel * (weight * speed + survival)
        return np.where(np.isfinite(j) & (np.asarray(ev.cost) < PENALTY), j, ev.cost)
    return score


def robust(preset, base_score, n: int, noise: float, seed: int, nthread: int, aggregate: str = "mean",
           state_noise: float = 0.0, late_from: float | None = None, per_candidate: bool = False,
           timestep: float = DEFAULT_TIMESTEP):
    """A score(P, ev) combining (mean, or max = worst) base_score over the candidate and n fixed perturbations of it,
    P + noise * E_j clipped to the bounds (E_j standard normal, drawn once from `seed`), so a
    knife-edge gait that falls after a 0.001 change of one gain ranks below a robust one. With
    state_noise > 0 each variant also starts from initial velocities + state_noise * D_j (m/s and
    rad/s, D_j standard normal): a gait must then have a basin of attraction, not one trajectory.
    late_from: measure the variants' late COM travel too (for a base_score that uses it).
    per_candidate: every candidate gets its own n draws (from its parameter values, as
    stability.probe_seeds: deterministic, so a resumed search scores the same), so a search cannot
    fit a few fixed directions; its mean over n draws then estimates survival under that noise.
    timestep: of the variants' simulations (s)."""
    rng = np.random.RandomState(seed)
    E = rng.randn(n, pathway.N_PARAMS)
    D = rng.randn(n, len(COORDS)) * state_noise
    variants = [stability.perturbed_start(preset, dj) for dj in D]

    def fixed(P, ev):
        scores = [base_score(P, ev)]
        for e, vp in zip(E, variants):
            Pj = pathway.clip_vector(P + noise * e)
            scores.append(base_score(Pj, evaluate_batch(Pj, vp, nthread=nthread, late_from=late_from,
                                                        timestep=timestep)))
        return scores

    def drawn(P, ev):
        scores = [base_score(P, ev)]
        seeds = stability.probe_seeds(P)
        for j in range(n):
            Z = np.array([np.random.RandomState((int(s) + 7919 * (j + 1)) % 2**32).randn(pathway.N_PARAMS + len(COORDS))
                          for s in seeds])
            Pj = pathway.clip_vector(P + noise * Z[:, :pathway.N_PARAMS])
            V = preset.qvel_si()[None, :] + state_noise * Z[:, pathway.N_PARAMS:]
            scores.append(base_score(Pj, evaluate_batch(Pj, preset, nthread=nthread, late_from=late_from,
                                                        velocities=V, timestep=timestep)))
        return scores

    def score(P, ev):
        scores = (drawn if per_candidate else fixed)(np.atleast_2d(P), ev)
        return np.max(scores, axis=0) if aggregate == "max" else np.mean(scores, axis=0)
    return score


def stability_shaped(preset, base_score, weight: float, nthread: int, horizon: float | None = None,
                     periodicity_weight: float = 0.0, probes: int = 1, timestep: float = DEFAULT_TIMESTEP):
    """A score(P, ev): base_score + weight x the stride-to-stride growth of a tiny perturbation
    (reflexcore.stability: log|Floquet multiplier|, clipped to [-1, NO_ESTIMATE]), so that among
    candidates that survive equally long, the one nearer a stable limit cycle ranks first. A chaotic
    hop (growth ~1 per hop, fall-time spread 2.8-4.3 s under 0.001 noise) is otherwise only luck.
    The twins run to `horizon` (s, default the stage's t_max; longer, so that a stage cannot be
    passed by a gait tuned to fall just after its t_max), and the part of it after the first twin
    falls counts as NO_ESTIMATE growth: a candidate that falls at once with twins that agree must
    not beat a long survivor. Each candidate is probed along its own direction (probe_seeds), so
    the search cannot learn one direction that hides the growth. periodicity_weight adds that
    weight x the first twin's cycle_residual (capped at NO_RESIDUAL; the lost time again counts as
    NO_RESIDUAL): a drift both twins share. With probes > 1 each candidate is probed along that many
    directions and the worst (largest growth, earliest fall, largest residual) counts: one direction
    can miss the dominant multiplier (hop_fwd 0.47 and 0.59 along two, 1.05 along a third).
    timestep: of the twins (s)."""
    sims = {}
    h = float(horizon or preset.objective.t_max)

    def score(P, ev):
        n = P.shape[0]
        if n not in sims:
            sims[n] = BatchSimulator(2 * n, nthread=nthread, physics=preset.physics, timestep=timestep)
        seeds = stability.probe_seeds(P)
        tws = [stability.twin_growth(sims[n], P, preset.qpos_si(), preset.qvel_si(), h, seed=(seeds + j) % 2**32)
               for j in range(probes)]
        g = np.clip(np.max([tw.growth for tw in tws], axis=0), -1.0, stability.NO_ESTIMATE)
        r = np.minimum(np.max([tw.residual for tw in tws], axis=0), stability.NO_RESIDUAL)
        alive = np.clip(np.min([tw.survival for tw in tws], axis=0) / h, 0.0, 1.0)
        return (base_score(P, ev) + weight * (alive * g + (1.0 - alive) * stability.NO_ESTIMATE)
                + periodicity_weight * (alive * r + (1.0 - alive) * stability.NO_RESIDUAL))
    return score


def attempt_checkpoint(work: Path, k: int, attempt: int) -> Path:
    """Where attempt `attempt` of stage k keeps its optimize() checkpoint."""
    return work / f"stage{k}.{attempt}.ckpt"


def earlier_attempts(work: Path, k: int, attempt: int) -> list[tuple[int, dict]]:
    """(j, checkpoint state) of stage k's attempts j < `attempt` that left a checkpoint."""
    return [(j, load_checkpoint(c)) for j in range(attempt) if (c := attempt_checkpoint(work, k, j)).exists()]


def best_attempt(work: Path, k: int, attempt: int) -> dict | None:
    """The checkpoint state of the best (lowest J) of stage k's attempts before `attempt`, or None."""
    return min((st for _, st in earlier_attempts(work, k, attempt)), key=lambda st: st["best_cost"], default=None)


def abandoned_attempts(work: Path, history: list[dict]) -> list[dict]:
    """The attempts that restarted before each recorded one (stage k's attempts 0..attempt-1), from their
    checkpoints: provenance counts the compute they took, not only the attempts that were kept."""
    return [{"stage": r["stage"], "attempt": j, "generations": int(st["generation"]),
             "evaluations": int(st["evaluations"]), "wall_s": round(float(st["wall_s"]), 1),
             "stop": st["stop_reason"], "J": float(st["best_cost"])}
            for r in history for j, st in earlier_attempts(work, r["stage"], r["attempt"])]


def objective_cost(P, ev) -> np.ndarray:
    """The optimizer's own score: each candidate's J under the stage objective (ev.cost)."""
    return np.asarray(ev.cost, float)


def stage_score(stage_preset, a: "SearchPlan", k: int, effort: bool = False):
    """The score of stage k: for a lengthening stage speed-weighted, at both steps if asked, averaged over
    perturbed variants and plus the stability terms if asked; for the final (effort) stage the
    objective's J, the worse of both steps with both_steps. None where the optimizer's J is the score."""
    nthread = a.workers or 1
    if effort:
        return finer_step(stage_preset, objective_cost, a.timestep, nthread) if a.both_steps else None
    base = speed_shaped(stage_preset.objective, a.speed_weight, a.late_speed, a.steady_speed)
    if (a.robust_variants <= 0 and a.stability_weight <= 0 and a.knee_limit is None and a.scuff_weight == 0
            and a.winter_weight == 0 and a.stride_weight == 0 and a.class_weight == 0 and not a.both_steps):
        return base
    if base is None:
        base = objective_cost
    if a.knee_limit is not None:
        base = knee_shaped(base, a.knee_weight, a.knee_limit)
    if a.scuff_weight > 0:
        base = scuff_shaped(base, a.scuff_weight)
    if a.both_steps:
        base = finer_step(stage_preset, base, a.timestep, nthread, late_from=a.late_speed,
                          survival_only=a.fine_survival_only)
    # the recorded-run terms do not depend on ev: added after finer_step, one run per step serves them all
    terms = ([winter_term(a.winter_weight, a.winter_curve)] if a.winter_weight > 0 else []) + \
            ([stride_term(a.stride_weight, a.stride_target)] if a.stride_weight > 0 else []) + \
            ([class_term(a.class_weight, a.class_target)] if a.class_weight > 0 else [])
    if terms:
        base = recorded_shaped(stage_preset, base, terms, nthread, search_steps(a.timestep, a.both_steps))
    if a.robust_variants > 0:
        base = robust(stage_preset, base, a.robust_variants, a.robust_noise, seed=1000 + a.seed + k,
                      nthread=nthread, aggregate=a.robust_aggregate, state_noise=a.robust_state_noise,
                      per_candidate=a.robust_per_candidate,
                      late_from=a.late_speed, timestep=a.timestep)
    if a.stability_weight > 0:
        base = stability_shaped(stage_preset, base, a.stability_weight, nthread=nthread,
                                horizon=max(a.stability_horizon, stage_preset.objective.t_max),
                                periodicity_weight=a.periodicity_weight, probes=a.stability_probes,
                                timestep=a.timestep)
    return base


# allowed ranges (lo, hi, lo excluded) of the plan's numbers that no other check below covers; NaN fails each
PLAN_RANGES = {
    "hours": (0.0, 1e4, True),
    "restart_sigma": (0.0, 2.0, True),
    "min_sigma": (0.0, 2.0, False),
    "speed_fraction": (0.0, 100.0, False),
    "speed_weight": (0.0, 1e4, False),
    "stage_generations": (1, 10**7, False),
    "final_generations": (1, 10**7, False),
    "robust_variants": (0, 1000, False),
    "early_v_tgt": (-10.0, 10.0, False),
    "stride_weight": (0.0, 1e4, False),
    "stride_target": (0.0, 5.0, True),
    "stride_max": (0.0, 5.0, True),
    "class_weight": (0.0, 1e4, False),
}


@dataclass
class SearchPlan:
    """How a staged search runs (module doc); times in s, speeds in m/s, noise in parameter units."""
    seed: int = 1
    workers: int | None = None
    hours: float = 1.0                      # wall-time budget of one run_search call (h)
    sigma: float = 0.2
    popsize: int | None = None
    stages: list[float] = field(default_factory=lambda: [3.0, 6.0, 12.0, 20.0, 30.0])  # t_max of each stage
    stage_generations: int = 3000
    final_generations: int = 500
    window: int = 200                       # generations of the convergence rule per stage
    restart_sigma: float = 0.1              # initial sigma of every stage after the first, and of restarts
    min_sigma: float = 0.01                 # restart a stage attempt whose sigma fell below this
    speed_fraction: float = 0.5             # stage criterion (good_enough)
    speed_weight: float = 1.0               # K of speed_shaped for sv = 0 lengthening stages
    refine: bool = False                    # stages do not stop at their criterion
    keep_at_limit: bool = False             # a stage at stage_generations short of its criterion ends there
    robust_variants: int = 0                # perturbed copies of every candidate (robust)
    robust_aggregate: str = "mean"          # "mean" or "max" (the worst)
    robust_noise: float = 0.002
    robust_state_noise: float = 0.0
    robust_per_candidate: bool = False      # each candidate its own draws (robust(per_candidate))
    stability_weight: float = 0.0           # stability_shaped's weight
    periodicity_weight: float = 0.0
    stability_horizon: float = 0.0
    early_v_tgt: float | None = None        # sv = +-1 presets: lengthening stages with sv = 0 and this v_tgt
    stability_probes: int = 1
    late_speed: float | None = None         # T0 of speed_shaped's late speed
    steady_speed: float | None = None       # T0 of speed_shaped's steady speed (windowed speed error)
    stride_criterion: bool = False          # criteria test the velocity over whole strides
    knee_limit: float | None = None         # deg: peak knee angle the stages penalise and their criterion allows
    knee_weight: float = 1.0                # score per deg of knee_excess
    scuff_weight: float = 0.0               # score per scuff per second (scuff_shaped)
    timestep: float = DEFAULT_TIMESTEP      # s: the simulations' time step
    both_steps: bool = False                # also simulate every candidate at timestep / 2; the worse counts
    fine_survival_only: bool = False        # with both_steps: timestep / 2 counts only where it falls (finer_step)
    winter_weight: float = 0.0              # score per unit of 1 - R against Winter's winter_curve (winter_shaped)
    winter_curve: str = "grf"               # hip, knee, ankle or grf
    winter_min: float | None = None         # criterion: R >= this (needs stride_criterion)
    stride_weight: float = 0.0              # score per unit of stride_error (stride_shaped)
    stride_target: float | None = None      # s: the mean stride duration stride_weight pulls toward
    stride_max: float | None = None         # s: criterion: mean stride duration <= this (needs stride_criterion)
    class_weight: float = 0.0               # score per unit of gait.class_error toward class_target (class_term)
    class_target: str | None = None         # walk, hop or run
    class_criterion: bool = False           # criterion: the recorded run's class is class_target (needs stride_criterion)

    def winter(self) -> tuple[str, float] | None:
        """(curve, R_min) of the stage criterion, or None without winter_min."""
        return None if self.winter_min is None else (self.winter_curve, self.winter_min)

    def gait_class(self) -> str | None:
        """The gait class the stage criterion asks for, or None without class_criterion."""
        return self.class_target if self.class_criterion else None

    def validate(self, start: Preset) -> "SearchPlan":
        """ValueError naming the first field that is out of range or would be ignored; return self."""
        for name, (lo, hi, lo_open) in PLAN_RANGES.items():
            v = getattr(self, name)
            if v is not None and not (lo < v <= hi if lo_open else lo <= v <= hi):
                raise ValueError(f"{name} = {v} out of range {'(' if lo_open else '['}{lo:g}, {hi:g}]")
        # the CMA-ES settings every stage runs with (timestep included): their ranges are OptimizeSettings'
        OptimizeSettings(seed=self.seed, sigma=self.sigma, popsize=self.popsize, workers=self.workers,
                         window=self.window, timestep=self.timestep).validate()
        for f in dataclasses.fields(self):  # an infinite weight or a NaN would break the ranking, not fail
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{f.name} = {v} must be a finite number")
        for name in ("stability_weight", "periodicity_weight", "stability_horizon", "robust_noise",
                     "robust_state_noise", "scuff_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} = {getattr(self, name)} must be >= 0")
        if self.stability_weight == 0 and (self.periodicity_weight > 0 or self.stability_horizon > 0
                                           or self.stability_probes != 1):
            raise ValueError("periodicity_weight, stability_horizon and stability_probes need stability_weight > 0")
        if self.stability_probes < 1:
            raise ValueError(f"stability_probes = {self.stability_probes} must be >= 1")
        for name in ("robust_state_noise", "robust_per_candidate"):
            if self.robust_variants == 0 and getattr(self, name):
                raise ValueError(f"{name} needs robust_variants > 0")
        if self.knee_limit is not None and not -120.0 <= self.knee_limit <= 60.0:
            raise ValueError(f"knee_limit = {self.knee_limit} out of range [-120, 60] deg")
        if self.knee_limit is None and self.knee_weight != 1.0:
            raise ValueError("knee_weight needs knee_limit")
        if self.knee_weight < 0:
            raise ValueError(f"knee_weight = {self.knee_weight} must be >= 0")
        if self.winter_weight < 0:
            raise ValueError(f"winter_weight = {self.winter_weight} must be >= 0")
        if self.winter_curve not in CURVES:
            raise ValueError(f"winter_curve = {self.winter_curve!r} not one of {', '.join(CURVES)}")
        if self.winter_min is not None and not -1.0 <= self.winter_min <= 1.0:
            raise ValueError(f"winter_min = {self.winter_min} out of range [-1, 1]")
        if self.winter_min is not None and not self.stride_criterion:
            raise ValueError("winter_min needs stride_criterion (R is measured on the recorded run)")
        if self.winter_curve != "grf" and self.winter_weight == 0 and self.winter_min is None:
            raise ValueError("winter_curve needs winter_weight > 0 or winter_min")
        if (self.stride_weight > 0) != (self.stride_target is not None):
            raise ValueError("stride_weight and stride_target go together: a weight > 0 pulls toward a target duration")
        if self.stride_max is not None and not self.stride_criterion:
            raise ValueError("stride_max needs stride_criterion (the duration is measured on the recorded run)")
        if self.class_target is not None and self.class_target not in gait.CLASSES:
            raise ValueError(f"class_target = {self.class_target!r} not one of {', '.join(gait.CLASSES)}")
        if (self.class_weight > 0 or self.class_criterion) and self.class_target is None:
            raise ValueError("class_weight and class_criterion need class_target (walk, hop or run)")
        if self.class_target is not None and self.class_weight == 0 and not self.class_criterion:
            raise ValueError("class_target needs class_weight > 0 or class_criterion")
        if self.fine_survival_only and not self.both_steps:
            raise ValueError("fine_survival_only needs both_steps (it sets how the half step counts)")
        if self.class_criterion and not self.stride_criterion:
            raise ValueError("class_criterion needs stride_criterion (the class is measured on the recorded run)")
        if self.robust_aggregate not in ("mean", "max"):
            raise ValueError(f"robust_aggregate = {self.robust_aggregate!r} not in ('mean', 'max')")
        if not self.stages or not all(0 < t <= T_MAX_MAX for t in self.stages):
            raise ValueError(f"stages = {self.stages} must be one or more t_max in (0, {T_MAX_MAX:g}] s")
        if self.late_speed is not None:
            shortest = min(self.stages)
            if not 0 < self.late_speed < shortest - 2.0:
                raise ValueError(f"late_speed = {self.late_speed} must be in (0, {shortest - 2.0:g}) s: more than "
                                 f"2 s before the shortest stage's t_max ({shortest:g} s)")
        if self.steady_speed is not None:
            if self.late_speed is not None:
                raise ValueError("steady_speed and late_speed are two measures of the speed term: give one")
            shortest = min(self.stages)
            if not 0 <= self.steady_speed <= shortest - STEADY_WINDOW:
                raise ValueError(f"steady_speed = {self.steady_speed} must be in [0, {shortest - STEADY_WINDOW:g}] s: "
                                 f"one {STEADY_WINDOW:g} s window before the shortest stage's t_max ({shortest:g} s)")
        for name in ("late_speed", "steady_speed"):  # both replace the speed term of sv = 0 stages
            if getattr(self, name) is not None and start.objective.sv != 0 and self.early_v_tgt is None:
                raise ValueError(f"{name} needs target-speed stages: {start.name}'s objective maximises speed "
                                 f"(sv = {start.objective.sv:+d}), so give early_v_tgt")
        return self


def run_search(start: Preset, out: str | Path, a: SearchPlan, *, work: str | Path | None = None,
               command: str = "", log: Callable[[str], None] = lambda m: print(m, flush=True)) -> int:
    """Run (or continue) the staged search of plan `a` from `start`, writing the result preset to `out`
    after every stage (with [meta.search] provenance; `command` is recorded as the reproducing command).
    Checkpoints and stages.json live in `work` (default: OUT's folder /search-<preset>-s<seed>): the same
    call again continues where the last one stopped. Returns 0."""
    a.validate(start)
    stages = [float(x) for x in a.stages]
    out = Path(out)
    work = Path(work or out.parent / f"search-{start.name}-s{a.seed}")
    work.mkdir(parents=True, exist_ok=True)
    status_file = work / "stages.json"
    done = json.loads(status_file.read_text()) if status_file.exists() else []
    t_end = time.time() + a.hours * 3600
    steps = search_steps(a.timestep, a.both_steps)
    plan = [(t, False) for t in stages] + [(stages[-1], True)]
    params = np.array(done[-1]["params"]) if done else start.params.copy()
    for k, (t_max, effort) in enumerate(plan):
        if k < len(done):
            continue
        obj = start.objective if effort else dataclasses.replace(start.objective, w_act=0.0)
        if not effort and a.early_v_tgt is not None and start.objective.sv != 0:
            obj = dataclasses.replace(obj, sv=0, v_tgt=a.early_v_tgt)
        # continue the latest attempt of this stage if an earlier call left checkpoints
        attempt = max([int(c.suffixes[0][1:]) for c in work.glob(f"stage{k}.*.ckpt")], default=0)
        if attempt > 0:  # a restart started from the best of the earlier attempts
            params = np.asarray(best_attempt(work, k, attempt)["best_params"], float)
        while True:  # a stage that converges short of its criterion restarts from its best (new seed)
            stage_preset = dataclasses.replace(start, params=params, objective=obj)
            stage_preset = dataclasses.replace(stage_preset, objective=objective_for(stage_preset, t_max))
            settings = OptimizeSettings(generations=a.final_generations if effort else a.stage_generations,
                                        seed=a.seed + 100 * attempt + k, sigma=a.sigma if k + attempt == 0 else a.restart_sigma,
                                        popsize=a.popsize, workers=a.workers, wall_time=max(1.0, t_end - time.time()),
                                        window=a.window, late_from=None if effort else a.late_speed,
                                        timestep=a.timestep)
            stop = threading.Event()
            reached = {}
            checked = {}  # the criterion depends only on the best so far: simulate each new best once

            def progress(ev, _p=stage_preset, _t=t_max, _eff=effort):
                if ev.get("done"):
                    return
                if _eff:
                    if ev["generation"] % 5 == 0:
                        log(f"[stage {k} full objective] gen {ev['generation']} best {ev['best']:.3f} sigma {ev['sigma']:.3f}")
                    return
                if ev["sigma"] < a.min_sigma:  # collapsed without reaching the criterion: restart wider
                    log(f"[stage {k}.{attempt}] sigma {ev['sigma']:.4f} < {a.min_sigma}: restarting")
                    stop.set()
                    return
                if checked.get("best") != ev["best"]:
                    checked.update(best=ev["best"], result=good_enough_at(steps, _p, np.asarray(ev["best_params"]), _t,
                                                                          a.speed_fraction, a.stride_criterion, a.knee_limit,
                                                                          a.winter(), a.stride_max, a.gait_class()))
                elif ev["generation"] % 5:
                    return
                ok, t_sim, v, _ = checked["result"]
                log(f"[stage {k}.{attempt} t_max={_t:g}] gen {ev['generation']} best {ev['best']:.3f} "
                    f"t_sim {t_sim:.2f} v {v:.2f} sigma {ev['sigma']:.3f}")
                if ok and not a.refine:
                    reached.update(generation=ev["generation"], t_sim=t_sim, v=v)
                    stop.set()

            ckpt = attempt_checkpoint(work, k, attempt)
            res = optimize(stage_preset, settings, checkpoint=ckpt, resume=ckpt.exists(),
                           log_csv=ckpt.with_suffix(".csv"), progress=progress, stop_event=stop,
                           score=stage_score(stage_preset, a, k, effort))
            # a restart that ends worse than an earlier attempt of this stage continues from that one's best
            best_earlier = best_attempt(work, k, attempt)
            if best_earlier is not None and best_earlier["best_cost"] < res.best_cost:
                params, best_j = np.asarray(best_earlier["best_params"], float), float(best_earlier["best_cost"])
                log(f"stage {k}.{attempt}: J {res.best_cost:.3f} worse than an earlier attempt's "
                    f"{best_earlier['best_cost']:.3f}; keeping that one")
            else:
                params, best_j = res.best_params, res.best_cost
            ok, t_sim, v, _ = good_enough_at(steps, stage_preset, params, t_max, a.speed_fraction, a.stride_criterion,
                                             None if effort else a.knee_limit, None if effort else a.winter(),
                                             None if effort else a.stride_max, None if effort else a.gait_class())
            if effort and not ok:  # the full objective may prefer an early fall (no effort counted)
                log(f"stage {k} (full objective): its best falls or is slow (t_sim {t_sim:.2f} s, v {v:.2f} m/s); "
                    f"keeping the effort-free survivor")
                params = np.asarray(done[-1]["params"], float)
                ok, t_sim, v, best_j = good_enough_at(steps, stage_preset, params, t_max, a.speed_fraction,
                                                      a.stride_criterion)  # J: full objective
            record = {"stage": k, "attempt": attempt, "t_max": t_max, "effort": effort, "seed": settings.seed,
                      "J": best_j, "speed_weight": 1.0 if effort or obj.sv != 0 else a.speed_weight,
                      "generations": res.generations, "evaluations": res.evaluations,
                      "wall_s": round(res.wall_s, 1), "stop": "criterion" if reached else res.stop_reason,
                      "t_sim": t_sim, "velocity": v, "params": params.tolist()}
            history = [{kk: vv for kk, vv in r.items() if kk != "params"} for r in done + [record]]
            dropped = abandoned_attempts(work, history)
            gens, wall = sum(r["generations"] for r in history), sum(r["wall_s"] for r in history)
            meta = {**keep_earlier(start.meta, "search"), "search": {
                "command": command, "seed": a.seed, "mujoco": mujoco.__version__, "timesteps": list(steps), "stages": history, "generations": int(gens),
                "evaluations": int(sum(r["evaluations"] for r in history)), "wall_s": round(wall, 1),
                "J_final_stage": best_j, "abandoned": dropped,
                "generations_with_abandoned": int(gens + sum(r["generations"] for r in dropped)),
                "wall_s_with_abandoned": round(wall + sum(r["wall_s"] for r in dropped), 1)}}
            save_preset(dataclasses.replace(start, params=params, meta=meta), out)
            log(f"stage {k}.{attempt} ({t_max:g} s, effort {'on' if effort else 'off'}): J {best_j:.3f} "
                f"t_sim {t_sim:.2f} v {v:.2f} after {res.generations} generations ({record['stop']}); wrote {out}")
            done.append(record)
            atomic_write(status_file, json.dumps(done))
            if reached or (effort and res.stop_reason != "wall_time") or (a.keep_at_limit and res.stop_reason == "generations"):
                break
            if res.stop_reason == "wall_time" or time.time() >= t_end:  # no restart past the budget
                done.pop()
                atomic_write(status_file, json.dumps(done))
                log(f"--hours {a.hours:g} spent in stage {k}; re-run the command to continue")
                return 0  # the checkpoints continue this stage next time
            done.pop()  # not reached: the attempt is history only through its checkpoint
            atomic_write(status_file, json.dumps(done))
            attempt += 1
    return 0
