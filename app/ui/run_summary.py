"""What a simulated run did, for the page: reflexcore.summary's numbers and a line in words."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from reflexcore.gait import TOO_SHORT
from reflexcore.preset import Objective
from reflexcore.summary import too_short_line

VERBS = {"walk": "walks", "run": "runs", "hop": "hops"}


@dataclass(frozen=True)
class RunSummary:
    """One run's summary (horizon: simulated seconds asked for; data: reflexcore.summary.summarize)."""
    horizon: float
    data: Mapping[str, Any]
    push_result: Mapping[str, Any] | None = None  # app.ui.push.recovery of a run with a push

    @property
    def status(self) -> str:
        return self.data["status"]

    @property
    def t_end(self) -> float:
        return float(self.data["t_sim"])

    @property
    def J(self) -> float:
        return float(self.data["cost"])

    @property
    def gait_class(self) -> str:
        if self.status in ("fell", "diverged"):
            return "fall"
        if too_short(self.data):
            return TOO_SHORT
        return self.data.get("gait") or "?"

    def get(self, key: str) -> Any:
        return self.data.get(key)

    @property
    def text(self) -> str:
        return describe(self.status, self.t_end, self.data, self.J)


def too_short(data: Mapping) -> bool:
    """Whether the run was too short to classify (reflexcore.gait.too_short: it moves, but the
    analysis, which skips the first third, saw fewer strides than it needs)."""
    return data.get("gait") == TOO_SHORT


def describe(status: str, t_end: float, data: Mapping | None, J: float | None = None) -> str:
    """One line in words: 'falls at t = 3.20 s', 'walks at 1.18 m/s · walk', then J."""
    if status == "fell":
        s = f"falls at t = {t_end:.2f} s"
    elif status == "diverged":
        s = f"simulation diverged at t = {t_end:.2f} s"
    else:
        d = data or {}
        cls = d.get("gait") or "?"
        v = d.get("velocity")
        vs = f"{v:.2f} m/s" if isinstance(v, (int, float)) and math.isfinite(v) else "? m/s"
        if too_short(d):
            s = too_short_line(d)  # the words `reflexgait simulate` prints
            cls = ""
        elif cls in VERBS:
            s = f"{VERBS[cls]} at {vs}"
        elif cls == "stand":
            s = f"stands ({vs})"
        elif cls == "irregular":
            s = f"moves irregularly at {vs}"
        else:
            s = f"survives {t_end:.1f} s ({vs})"
        s += f" · {cls}" if cls else ""
    if J is not None and math.isfinite(J):
        s += f" · J = {J:.4g}"
    return s


def summarise(rollout, objective: Objective, horizon: float) -> RunSummary:
    """RunSummary of a finished rollout scored with `objective` (its t_max should equal the horizon
    simulated, so that the effort window matches the kernel's)."""
    from reflexcore.objective import cost_terms
    from reflexcore.summary import summarize

    try:
        return RunSummary(horizon=horizon, data=summarize(rollout, objective))
    except Exception as e:  # noqa: BLE001 - a gait analysis gap must not hide the run's outcome
        j, jv, ja = cost_terms(rollout.distance, rollout.t_sim, rollout.effort, objective)
        return RunSummary(horizon=horizon, data=dict(
            status=rollout.status, t_sim=float(rollout.t_sim), cost=float(j), j_vel=float(jv), j_act=float(ja),
            distance=float(rollout.distance), gait="?", error=f"{type(e).__name__}: {e}"))
