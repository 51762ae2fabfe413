"""Rerun recordings of a rollout: the same signals as the CSV on a `sim_time` timeline, with a blueprint."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from reflexcore.names import COORDS, MUSCLES, TRANSLATIONAL
from reflexcore.simulator import Rollout

GROUPS = (  # (entity root, view title)
    ("activation", "Muscle activations"),
    ("excitation", "Muscle excitations"),
    ("fiber_length", "Fibre length L/l_opt"),
    ("force", "Muscle force F/F_max"),
    ("grf", "Ground reaction force (BW)"),
    ("joint_angle", "Joint angles (deg)"),
)


def blueprint() -> rrb.Blueprint:
    """A grid of time-series views, one per signal group, ready to read."""
    return rrb.Blueprint(
        rrb.Grid(*[rrb.TimeSeriesView(origin=f"/{root}", name=title) for root, title in GROUPS]),
        collapse_panels=True,
    )


def _send(rec: rr.RecordingStream, path: str, t: np.ndarray, values: np.ndarray) -> None:
    rec.send_columns(path, indexes=[rr.TimeColumn("sim_time", duration=t)],
                     columns=rr.Scalars.columns(scalars=np.asarray(values, float)))


def log_rollout(rec: rr.RecordingStream, r: Rollout) -> None:
    """Log every signal of r into rec (columnar: one call per series)."""
    t = r.time
    for root, arr in (("activation", r.activation), ("excitation", r.excitation),
                      ("fiber_length", r.fiber_length), ("force", r.force)):
        for j, m in enumerate(MUSCLES):
            _send(rec, f"{root}/{m}", t, arr[:, j])
    for leg, side in enumerate(("r", "l")):
        _send(rec, f"grf/{side}_y", t, r.grf[:, leg, 1] / r.body_weight)
        _send(rec, f"grf/{side}_x", t, r.grf[:, leg, 0] / r.body_weight)
    for j, c in enumerate(COORDS):
        if c in TRANSLATIONAL:
            _send(rec, f"pelvis_position/{c}", t, r.coords[:, j])
        else:
            _send(rec, f"joint_angle/{c}", t, np.degrees(r.coords[:, j]))
    _send(rec, "com/x", t, r.com[:, 0])
    _send(rec, "com/y", t, r.com[:, 1])


def write_rrd(r: Rollout, path: str | Path, name: str = "reflexgait") -> Path:
    """Save a Rerun .rrd file of rollout r with the default blueprint."""
    path = Path(path)
    rec = rr.RecordingStream(name)
    rec.save(str(path), default_blueprint=blueprint())
    log_rollout(rec, r)
    rec.flush()
    rec.disconnect()
    return path
