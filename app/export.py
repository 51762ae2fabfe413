"""Write a rollout as CSV (one row per recorded sample, 10 ms by default)."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from reflexcore.model import BODY_WEIGHT_G
from reflexcore.names import COORDS, MUSCLES, TRANSLATIONAL
from reflexcore.simulator import Rollout


def csv_columns() -> list[str]:
    cols = ["time", *COORDS, "grf_r_x", "grf_r_y", "grf_l_x", "grf_l_y"]
    for m in MUSCLES:
        cols += [f"{m}.excitation", f"{m}.activation", f"{m}.length", f"{m}.force"]
    return cols


def rollout_table(r: Rollout) -> np.ndarray:
    """(T, n_columns) array in csv_columns() order: degrees and m, GRF in body weights."""
    coords = r.coords.copy()
    for j, c in enumerate(COORDS):
        if c not in TRANSLATIONAL:
            coords[:, j] = np.degrees(coords[:, j])
    grf = r.grf.reshape(len(r.time), 4) / r.body_weight  # r_x, r_y, l_x, l_y
    musc = np.stack([r.excitation, r.activation, r.fiber_length, r.force], axis=2).reshape(len(r.time), -1)
    return np.column_stack([r.time, coords, grf, musc])


def write_csv(r: Rollout, path: str | Path) -> Path:
    path = Path(path)
    table = rollout_table(r)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(csv_columns())
        for row in table:
            w.writerow([f"{x:.6g}" for x in row])
    return path


__all__ = ["write_csv", "csv_columns", "rollout_table", "BODY_WEIGHT_G"]
