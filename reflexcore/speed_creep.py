"""Speed creep: move a gait's speed toward a target in small random steps that keep it walking at every step size.

A gait found by the staged search can sit on a narrow sliver of parameter space at half the time step
while its own step's run is robust: a straight step along its speed gradient then falls at 0.5 ms. The
creep takes the speed's gradient at the search's step once (central differences of the COM's late speed
over the 71 parameters), then in each round draws candidates x + U(0, 1) step u + sigma N(0, I) with u the
gradient's direction toward the target, keeps those that last the whole run at half, a quarter of and
the search's own step, and moves to the survivor whose speed at the own step is nearest the target: a
continuation in speed that never leaves the set of gaits that survive all three steps.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from . import pathway
from .evaluate import evaluate_batch
from .preset import Preset
from .simulator import DEFAULT_TIMESTEP


MIN_WINDOW = 1.0  # s: the shortest speed window, speed_from to duration


@dataclass(frozen=True)
class CreepSettings:
    """target (m/s): the COM speed sought; step: the largest move along the gradient's direction per
    candidate (parameter units; each candidate takes U(0, 1) of it); sigma: the random part per parameter;
    candidates: draws per round; seed: of the one random stream all rounds draw from; h: the gradient's
    central-difference half width; duration and speed_from (s): the run, and the start of its speed window;
    tolerance (m/s): stop once the speed is this near the target; timestep (s): the search's own step."""

    target: float = -1.225
    step: float = 0.003
    sigma: float = 0.0002
    candidates: int = 64
    seed: int = 0
    h: float = 0.001
    duration: float = 30.0
    speed_from: float = 10.0
    tolerance: float = 0.003
    timestep: float = DEFAULT_TIMESTEP

    def __post_init__(self):
        for name, lo, hi in (("target", -10.0, 10.0), ("step", 0.0, 1.0), ("sigma", 0.0, 1.0),
                             ("candidates", 1, 10000), ("h", 1e-6, 0.1), ("duration", 1.0, 120.0),
                             ("tolerance", 0.0, 1.0), ("timestep", 1e-5, 0.01)):
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise ValueError(f"{name} = {v} out of range [{lo:g}, {hi:g}]")
        if not 0 < self.speed_from <= self.duration - MIN_WINDOW:
            raise ValueError(f"speed_from = {self.speed_from} out of range (0, duration - {MIN_WINDOW:g} = "
                             f"{self.duration - MIN_WINDOW:g}] s")
        if self.step == 0 and self.sigma == 0:
            raise ValueError("step and sigma are both 0: the creep would not move")

    def steps(self) -> tuple[float, float, float]:
        """The steps every kept candidate survives, cheapest to fail first: half, a quarter, then the own step (s)."""
        return self.timestep / 2, self.timestep / 4, self.timestep

    def to_dict(self) -> dict:
        return asdict(self)


def late_speed(preset: Preset, X: np.ndarray, s: CreepSettings, timestep: float, nthread: int | None = None):
    """(speed m/s of the COM from speed_from to duration, the same late speed as tunability and the search
    measure; alive (N,) bool: lasted the run) of every row of X from the preset's start."""
    ev = evaluate_batch(np.atleast_2d(X), preset, duration=s.duration, timestep=timestep, nthread=nthread,
                        late_from=s.speed_from)
    return ev.late_distance / (s.duration - s.speed_from), ev.lasted


def speed_gradient(preset: Preset, x: np.ndarray, s: CreepSettings, nthread: int | None = None,
                   index=None) -> tuple[float, np.ndarray]:
    """(late speed of x, d speed / d parameter (71,), m/s per parameter unit) by central differences of
    half width h at the own step; a parameter at a bound takes the one-sided difference, one whose
    perturbed runs fall (or whose both sides clip to the same value) gets 0. index: only these parameters."""
    idx = np.arange(pathway.N_PARAMS) if index is None else np.asarray(index, int)
    rows = [x]
    for i in idx:
        for sign in (1.0, -1.0):
            y = x.copy()
            y[i] += sign * s.h
            rows.append(pathway.clip_vector(y))
    P = np.array(rows)
    v, alive = late_speed(preset, P, s, s.timestep, nthread)
    ar = np.arange(len(idx))
    dx = P[1::2][ar, idx] - P[2::2][ar, idx]
    ok = (dx != 0) & alive[1::2] & alive[2::2]
    g = np.zeros(pathway.N_PARAMS)
    g[idx] = np.where(ok, (v[1::2] - v[2::2]) / np.where(ok, dx, 1.0), 0.0)
    return float(v[0]), g


def creep_round(preset: Preset, x: np.ndarray, v: float, g: np.ndarray, rng: np.random.Generator,
                s: CreepSettings, nthread: int | None = None):
    """One round from x (late speed v at the own step): returns (x', v', survivors of all steps). x' is x
    when no candidate survives every step. Draws exactly candidates x (1 + 71) numbers from rng."""
    u = np.sign(s.target - v) * g / np.linalg.norm(g)
    C = np.array([pathway.clip_vector(x + s.step * rng.uniform() * u + s.sigma * rng.standard_normal(x.size))
                  for _ in range(s.candidates)])
    half, quarter, own = s.steps()
    for dt in (half, quarter):
        _, alive = late_speed(preset, C, s, dt, nthread)
        C = C[alive]
        if not len(C):
            return x, v, 0
    v1, alive = late_speed(preset, C, s, own, nthread)
    if not alive.any():
        return x, v, 0
    k = np.flatnonzero(alive)[np.argmin(np.abs(v1[alive] - s.target))]
    return C[k].copy(), float(v1[k]), int(alive.sum())

