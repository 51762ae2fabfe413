"""One summary of a simulated run: outcome, objective J, gait analysis and similarity to human curves."""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from . import gait
from .objective import cost_terms
from .preset import Objective
from .simulator import Rollout

CURVES = ("hip", "knee", "ankle", "grf")


def reference_kind(gait_class: str) -> str:
    """Human reference for the R values: running data for runs, walking data otherwise."""
    return "run" if gait_class == "run" else "walk"


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def summarize(r: Rollout, objective: Objective) -> dict:
    """JSON-ready dict: fell, diverged, t_sim, distance, velocity, stride length/duration, gait, cost, R/shift."""
    j, j_vel, j_act = cost_terms(r.distance, r.t_sim, r.effort, objective)
    g = gait.analyze(r.time, r.coords, r.grf, r.com, r.body_weight, r.fell)
    out = {
        "physics": r.physics.to_dict(),
        "status": r.status,
        "fell": bool(r.fell),
        "diverged": bool(r.diverged),
        "t_sim": round(r.t_sim, 6),
        "t_max": objective.t_max,
        "distance": r.distance,
        "velocity": g.mean_velocity,
        "v_mean_objective": r.distance / max(r.t_sim, 2.0),
        "stride_length": g.stride_length,
        "stride_duration": g.stride_duration,
        "gait": g.gait_class,
        "duty_factor_r": g.duty_factor_r,
        "duty_factor_l": g.duty_factor_l,
        "double_support": g.double_support,
        "flight": g.flight,
        "phase_lr": g.phase,
        "n_strides": g.n_strides_r,
        "strides_analysed": g.n_strides,
        "strides_needed": gait.MIN_STRIDES,
        "gait_note": gait_note(g),
        "knee_stance_peak": gait.stance_knee_peak(r.time, r.coords, r.grf, r.body_weight, g.t_start),
        "cost": j,
        "j_vel": j_vel,
        "j_act": j_act,
        "effort": r.effort,
        "timestep": r.timestep,
    }
    kind = reference_kind(g.gait_class)
    out["reference"] = kind
    curves = gait.cycle_curves(r.time, r.coords, r.grf[:, 0, 1], g.analysed_strikes_r, body_weight=r.body_weight)
    ref = gait.load_reference(kind)
    for name, key in zip(CURVES, gait.CURVE_KEYS):
        R, shift = (float("nan"), float("nan"))
        if curves["n_cycles"] > 0 and np.all(np.isfinite(curves[key])):
            R, shift = gait.max_xcorr(curves[key], ref[key])
        out[f"R_{name}"] = R
        out[f"shift_{name}"] = shift
    return {k: _clean(float(v)) if isinstance(v, (float, np.floating)) else v for k, v in out.items()}


def gait_note(g: gait.GaitSummary) -> str | None:
    """What a run too short to classify needs (reflexcore.gait.too_short_text), else None."""
    return gait.too_short_text(g.n_strides, g.stride_duration) if g.gait_class == gait.TOO_SHORT else None


def too_short_line(s: Mapping) -> str | None:
    """'moves at 1.12 m/s, too short to classify (needs 2 strides ...)' for a summary whose run was
    too short to classify (reflexcore.gait.too_short), else None: the CLI and the page both say it so."""
    if s.get("gait") != gait.TOO_SHORT:
        return None
    v = s.get("velocity")
    vs = f"{v:.2f} m/s" if isinstance(v, (int, float)) and math.isfinite(v) else "? m/s"
    return f"moves at {vs}, {s.get('gait_note') or gait.TOO_SHORT}"


def headline(s: dict) -> str:
    """One line for people: 'falls at t = 3.20 s' or 'walk at 1.18 m/s', with J."""
    if s["diverged"]:
        what = f"diverged at t = {s['t_sim']:.2f} s"
    elif s["fell"]:
        what = f"falls at t = {s['t_sim']:.2f} s"
    elif too_short_line(s):
        what = too_short_line(s)
    else:
        v = s["velocity"]
        what = f"{s['gait']} at {v:.2f} m/s" if v is not None else s["gait"]
    return f"{what}  (J = {s['cost']:.2f})"


def no_cycle_text(s: Mapping, t_start: float, n_strikes: int) -> str:
    """Why a run has no gait cycle to average (cycle curves need two right heel strikes after the
    skipped first third, t >= t_start s; n_strikes is how many there were), from its summary s."""
    need = f"no complete gait cycle after the first third (t >= {t_start:.2f} s, {n_strikes} right heel strike" \
           f"{'s' if n_strikes != 1 else ''})"
    if s.get("diverged"):
        why = f"the simulation diverged at t = {s['t_sim']:.2f} s"
    elif s.get("fell"):
        why = f"it falls at t = {s['t_sim']:.2f} s"
    elif s.get("gait") == gait.TOO_SHORT:
        why = s.get("gait_note") or gait.TOO_SHORT
    elif s.get("gait") == "stand":
        why = "it stands"
    else:
        why = f"it moves without a regular right-leg stride in {s['t_sim']:.2f} s"
    return f"{need}: {why}"


def no_cycle_reason(r: Rollout, g: gait.GaitSummary | None = None) -> str | None:
    """no_cycle_text for rollout r when it has fewer than two analysed right heel strikes, else None:
    the line the report's figure note and the page's gait-cycle chart show. g: r's gait analysis."""
    g = g or gait.analyze(r.time, r.coords, r.grf, r.com, r.body_weight, r.fell)
    strikes = g.analysed_strikes_r
    if len(strikes) >= 2:
        return None
    s = {"fell": bool(r.fell), "diverged": bool(r.diverged), "t_sim": r.t_sim, "gait": g.gait_class,
         "gait_note": gait_note(g)}
    return no_cycle_text(s, g.t_start, len(strikes))
