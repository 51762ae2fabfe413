"""Tunability: how often a gait survives small random changes of its 71 parameters, and a search that
raises that rate.

A slider user moves a parameter a little; a gait that falls after such a nudge is not tunable. The
measure is the survival rate of noise draws x + sigma * N(0, I) over t_end seconds. The search climbs
the Gaussian-smoothed score E[f(x + sigma eps)] with an antithetic estimate of its gradient (an
evolution strategy on the mean, Salimans et al. 2017): every candidate shares the noise scale
the user's nudges have, so the mean moves toward the middle of the surviving region instead of
to its luckiest point.
"""
from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass

import numpy as np

from . import pathway
from .evaluate import evaluate_batch
from .preset import Preset
from .simulator import DEFAULT_TIMESTEP, BatchSimulator, default_threads
from .stability import neighbour_fall_times
from .step_size import sweep_steps
from .summary import CURVES, summarize


@dataclass(frozen=True)
class AscentSettings:
    """sigma: noise per parameter (parameter units); pairs: antithetic pairs per step; lr: step in units
    of sigma times the gradient estimate; t_end (s); late_from (s): speed is measured from then on;
    v_target, v_tol (m/s) and speed_weight: a survivor whose late speed is off target by more than
    v_tol loses speed_weight x the excess from its score; seed: the noise of step k is RandomState(seed + k);
    fine_pairs: the last this many pairs run at half the default time step, so the climb cannot fit the
    trajectories of one step size (a gait that only survives at 1 ms is not a gait);
    both_steps: every draw runs at the default step and at half of it and scores the worse of the two
    (alive only if it survives both), so the climb looks for a gait of the physics, not of one step
    (fine_pairs must then be 0);
    spread_steps: 0, or n >= 2 time steps evenly from the default step down to half of it (1, 0.9, ... 0.5
    ms for n = 6); pair i's two draws run at the (i mod n)-th, so the climb seeks a gait at every step
    size in between, not only at the two that both_steps checks (with both_steps a draw also runs at
    half of its own step; fine_pairs must be 0);
    winter_weight, winter_curve: a survivor also scores winter_weight x (its R against Winter's curve of
    that name, minus the mean R of the step's survivors), so among the draws that survive the climb leans
    toward the human curve; 0 (the default) leaves the score as survival and speed alone."""

    sigma: float = 0.001
    pairs: int = 24
    lr: float = 0.5
    t_end: float = 30.0
    late_from: float = 5.0
    v_target: float = 1.2
    v_tol: float = 0.04
    speed_weight: float = 2.0
    seed: int = 10000
    fine_pairs: int = 0
    both_steps: bool = False
    spread_steps: int = 0
    winter_weight: float = 0.0
    winter_curve: str = "hip"

    def __post_init__(self) -> None:
        checks = {"sigma": (1e-6, 0.1), "pairs": (2, 512), "lr": (1e-3, 10.0), "t_end": (1.0, 3600.0),
                  "v_target": (-10.0, 10.0), "v_tol": (0.0, 5.0), "speed_weight": (0.0, 100.0), "seed": (0, 2**31 - 1),
                  "winter_weight": (0.0, 1000.0)}
        for name, (lo, hi) in checks.items():
            v = getattr(self, name)
            if not (lo <= v <= hi):
                raise ValueError(f"{name} = {v} out of range [{lo:g}, {hi:g}]")
        if not 0 <= self.fine_pairs <= self.pairs:
            raise ValueError(f"fine_pairs = {self.fine_pairs} out of range [0, pairs = {self.pairs}]")
        if not 0.0 < self.late_from < self.t_end:
            raise ValueError(f"late_from = {self.late_from} out of range (0, t_end = {self.t_end:g}) s")
        if self.both_steps and self.fine_pairs:
            raise ValueError(f"fine_pairs = {self.fine_pairs} must be 0 with both_steps (every draw runs at both steps)")
        if self.spread_steps and not 2 <= self.spread_steps <= self.pairs:
            raise ValueError(f"spread_steps = {self.spread_steps} out of range: 0 or [2, pairs = {self.pairs}]")
        if self.spread_steps and self.fine_pairs:
            raise ValueError(f"fine_pairs = {self.fine_pairs} must be 0 with spread_steps (the pairs' steps are spread)")
        if self.winter_curve not in CURVES:
            raise ValueError(f"winter_curve = {self.winter_curve!r} not one of {', '.join(CURVES)}")

    def to_dict(self) -> dict:
        """The settings; without the Winter term's, both_steps' and spread_steps' fields while they are off, as
        climbs before them recorded."""
        d = asdict(self)
        if self.winter_weight == 0.0:
            del d["winter_weight"], d["winter_curve"]
        if not self.both_steps:
            del d["both_steps"]
        if not self.spread_steps:
            del d["spread_steps"]
        return d


def survival_score(preset: Preset, X: np.ndarray, s: AscentSettings, nthread: int | None = None,
                   timestep: float = DEFAULT_TIMESTEP):
    """(f, alive, v) of each row of X (N, 71) from the preset's start: f = t_sim / t_end minus the speed
    penalty of a survivor, alive = walked t_end, v = the COM's speed from late_from on (m/s)."""
    ev = evaluate_batch(pathway.clip_vector(X), preset, duration=s.t_end, nthread=nthread, late_from=s.late_from,
                        timestep=timestep)
    v = ev.late_distance / (s.t_end - s.late_from)
    alive = ev.lasted
    penalty = np.where(alive, np.maximum(0.0, np.abs(v - s.v_target) - s.v_tol), 0.0)
    return ev.t_sim / s.t_end - s.speed_weight * penalty, alive, v


def recorded_summaries(preset: Preset, X: np.ndarray, t_end: float, *, timestep: float = DEFAULT_TIMESTEP,
                       nthread: int | None = None) -> list[dict]:
    """reflexcore.summary's summary of each row of X (N, 71) run t_end seconds from the preset's start."""
    obj = dataclasses.replace(preset.objective, t_max=t_end)
    sim = BatchSimulator(len(X), timestep=timestep, nthread=nthread or default_threads(), physics=preset.physics)
    sim.reset(pathway.clip_vector(X), preset.qpos_si(), preset.qvel_si(), t_end=t_end)
    sim.run()
    return [summarize(sim.rollout(i), obj) for i in range(len(X))]


def winter_r(preset: Preset, X: np.ndarray, curve: str, t_end: float, *, timestep: float = DEFAULT_TIMESTEP,
             nthread: int | None = None) -> np.ndarray:
    """R of each row of X (N, 71) against Winter's curve (hip, knee, ankle or grf) over t_end seconds from
    the preset's start (reflexcore.summary's measure; NaN where no whole cycle was analysed)."""
    if curve not in CURVES:
        raise ValueError(f"curve = {curve!r} not one of {', '.join(CURVES)}")
    rows = recorded_summaries(preset, X, t_end, timestep=timestep, nthread=nthread)
    return np.array([s[f"R_{curve}"] for s in rows], float)


def antithetic_gradient(f: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Ascent direction of E[f(x + sigma eps)] from scores f (2P,) of x + sigma eps_i (first P) and
    x - sigma eps_i (last P), eps (P, n): the standardised scores' antithetic differences times eps,
    averaged; proportional to sigma times the smoothed gradient, so scale-free in f."""
    P = eps.shape[0]
    z = (f - f.mean()) / (f.std() + 1e-9)
    return (z[:P] - z[P:]) @ eps / (2 * P)


def draw_steps(s: AscentSettings) -> np.ndarray:
    """(2 pairs,) the time step (s) of each draw of a step, in ascent_step's order (x + sigma eps_i, then
    x - sigma eps_i): a pair's two draws share one, so the antithetic difference sees no step-size change."""
    i = np.arange(s.pairs)
    if s.spread_steps:
        dt = sweep_steps(s.spread_steps)[i % s.spread_steps]
    else:
        dt = np.where(i >= s.pairs - s.fine_pairs, DEFAULT_TIMESTEP / 2, DEFAULT_TIMESTEP)
    return np.tile(dt, 2)


def ascent_step(preset: Preset, x: np.ndarray, k: int, s: AscentSettings, nthread: int | None = None):
    """Step k (0-based) from x: the new mean and the step's (f, alive) of its 2 x pairs draws (x + sigma eps_i,
    then x - sigma eps_i), each run at its draw_steps step (with both_steps also at half of it, keeping the
    worse). With the Winter term on, f of a survivor includes it."""
    eps = np.random.RandomState(s.seed + k).randn(s.pairs, pathway.N_PARAMS)
    X = np.concatenate([x + s.sigma * eps, x - s.sigma * eps])
    steps = draw_steps(s)
    f, alive = np.empty(len(X)), np.empty(len(X), bool)
    for dt in np.unique(steps):
        rows = steps == dt
        f[rows], alive[rows], _ = survival_score(preset, X[rows], s, nthread, timestep=float(dt))
        if s.both_steps:
            f2, alive2, _ = survival_score(preset, X[rows], s, nthread, timestep=float(dt) / 2)
            f[rows], alive[rows] = np.minimum(f[rows], f2), alive[rows] & alive2
    if s.winter_weight > 0 and alive.any():
        R = np.full(len(X), np.nan)
        for dt in np.unique(steps[alive]):
            rows = alive & (steps == dt)
            R[rows] = winter_r(preset, X[rows], s.winter_curve, s.t_end, timestep=float(dt), nthread=nthread)
        measured = alive & np.isfinite(R)
        if measured.any():  # a survivor without a whole cycle counts as the step's lowest R
            R = np.where(alive & ~measured, R[measured].min(), R)
            f = np.where(alive, f + s.winter_weight * (R - R[alive].mean()), f)
    return pathway.clip_vector(x + s.lr * s.sigma * antithetic_gradient(f, eps)), f, alive


def noise_survival(preset: Preset, params, sigma: float, seeds, *, t_end: float = 30.0,
                   nthread: int | None = None) -> np.ndarray:
    """(len(seeds), 8) bool: which of the 8 draws params + sigma * RandomState(seed).randn(8, 71)
    (clipped to the bounds) walk t_end seconds from the preset's start; seed 0 is the gait test's."""
    return np.array([neighbour_fall_times(preset, params, sigma, n=8, t_end=t_end, seed=int(seed), nthread=nthread)
                     >= t_end - 1e-6 for seed in seeds])
