"""Rerun recordings of a rollout: the same signals as the CSV on a `sim_time` timeline, the 3D model
(segments, muscle paths coloured by activation, GRF arrows) at every recorded sample, and a blueprint
with the 3D view beside the time series.

Entities: each muscle's four signals under one entity, `muscles/<name>/{excitation, activation,
fiber_length, force}` (so one muscle opens with all four; excitation and activation 0..1, fibre
length L/l_opt, force F/F_max), then `grf/{r,l}_{x,y}` (BW), `joint_angle/<coord>` (deg),
`pelvis_position/<coord>` (m), `com/{x,y}` (m) and `model/...` (the 3D model)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from reflexcore.names import COORDS, MUSCLES, TRANSLATIONAL
from reflexcore.simulator import Rollout

MUSCLE_SIGNALS = (  # (entity under muscles/<name>/, Rollout field, view title of that signal for all muscles)
    ("excitation", "excitation", "Muscle excitations"),
    ("activation", "activation", "Muscle activations"),
    ("fiber_length", "fiber_length", "Fibre length L/l_opt"),
    ("force", "force", "Muscle force F/F_max"),
)
OTHER_GROUPS = (("grf", "Ground reaction force (BW)"), ("joint_angle", "Joint angles (deg)"))


def muscle_entity(muscle: str, signal: str) -> str:
    """Entity path of one muscle signal: 'muscles/soleus_r/activation'."""
    return f"muscles/{muscle}/{signal}"


def blueprint() -> rrb.Blueprint:
    """The 3D model beside a grid of time-series views (one signal of all 18 muscles each, GRF,
    joint angles) and a tab per muscle with its four signals together."""
    signal_views = [rrb.TimeSeriesView(origin="/muscles", name=title,
                                       contents=[f"+ /{muscle_entity(m, key)}" for m in MUSCLES])
                    for key, _, title in MUSCLE_SIGNALS]
    other_views = [rrb.TimeSeriesView(origin=f"/{root}", name=title) for root, title in OTHER_GROUPS]
    per_muscle = [rrb.TimeSeriesView(origin=f"/muscles/{m}", name=m) for m in MUSCLES]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/model", name="Model"),
            rrb.Vertical(rrb.Grid(*signal_views, *other_views), rrb.Tabs(*per_muscle, name="One muscle"),
                         row_shares=[3, 2]),
            column_shares=[2, 3]),
        collapse_panels=True,
    )


GRF_M_PER_BW = 0.35  # m of arrow per body weight (as the page draws them)
CHAINS = (("pelvis", "femur_r", "tibia_r", "calcn_r"), ("pelvis", "femur_l", "tibia_l", "calcn_l"),
          ("pelvis", "torso"))


def log_model(rec: rr.RecordingStream, r: Rollout) -> None:
    """The model's pose at every recorded sample: segment chains (body origins), muscle paths coloured
    by activation (blue 0 to red 1), and each foot's GRF arrow; x forward, z up (the MJCF's frame)."""
    import mujoco

    from app.ui.scene import activation_rgb, muscle_site_paths
    from reflexcore.model import coords_to_qpos, load_model

    model = load_model()
    data = mujoco.MjData(model)
    chains = [[model.body(b).id for b in chain] for chain in CHAINS]
    paths = muscle_site_paths(model)
    qpos = coords_to_qpos(model, r.coords)
    feet = [[model.geom(n).id for n in pair] for pair in (("heel_r", "toe_r"), ("heel_l", "toe_l"))]
    rec.log("model", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    T = len(r.time)
    seg, mus, grf_o = [], [], np.zeros((T, 2, 3))
    for k in range(T):
        data.qpos[:] = qpos[k]
        mujoco.mj_kinematics(model, data)
        seg.extend(data.xpos[c].copy() for c in chains)
        mus.extend(data.site_xpos[p].copy() for p in paths)
        for leg in range(2):
            grf_o[k, leg] = data.geom_xpos[feet[leg]].mean(axis=0)
    grf_o[:, :, 2] = 0.0
    f = r.grf / r.body_weight  # (T, 2, [x, vertical])
    grf_v = GRF_M_PER_BW * np.stack([f[..., 0], np.zeros_like(f[..., 0]), f[..., 1]], axis=-1)
    times = [rr.TimeColumn("sim_time", duration=r.time)]
    rec.send_columns("model/segments", indexes=times, columns=[
        *rr.LineStrips3D.columns(strips=seg).partition([len(chains)] * T),
        *rr.LineStrips3D.columns(colors=np.tile([[200, 190, 170]], (T * len(chains), 1)),
                                 radii=np.full(T * len(chains), 0.02)).partition([len(chains)] * T)])
    n = len(paths)
    rec.send_columns("model/muscles", indexes=times, columns=[
        *rr.LineStrips3D.columns(strips=mus).partition([n] * T),
        *rr.LineStrips3D.columns(colors=activation_rgb(r.activation.reshape(-1)),
                                 radii=np.full(T * n, 0.008)).partition([n] * T)])
    rec.log("model/muscles", rr.LineStrips3D.from_fields(labels=list(MUSCLES)), static=True)
    rec.send_columns("model/grf", indexes=times, columns=[
        *rr.Arrows3D.columns(origins=grf_o.reshape(-1, 3), vectors=grf_v.reshape(-1, 3),
                             colors=np.tile([[30, 160, 60], [230, 120, 20]], (T, 1))).partition([2] * T)])


def _send(rec: rr.RecordingStream, path: str, t: np.ndarray, values: np.ndarray) -> None:
    rec.send_columns(path, indexes=[rr.TimeColumn("sim_time", duration=t)],
                     columns=rr.Scalars.columns(scalars=np.asarray(values, float)))


def log_rollout(rec: rr.RecordingStream, r: Rollout) -> None:
    """Log every signal of r into rec (columnar: one call per series)."""
    t = r.time
    for j, m in enumerate(MUSCLES):
        for key, field, _ in MUSCLE_SIGNALS:
            _send(rec, muscle_entity(m, key), t, getattr(r, field)[:, j])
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


def rrd_bytes(r: Rollout, name: str = "reflexgait") -> bytes:
    """The .rrd recording of rollout r (signals, 3D model, default blueprint), built in memory.

    Rerun's own file sink blocks forever when its write fails (a full disk); built here, a failed
    write is the caller's ordinary OSError."""
    rec = rr.RecordingStream(name)
    stream = rec.binary_stream()
    rec.send_blueprint(blueprint())
    log_rollout(rec, r)
    log_model(rec, r)
    rec.flush()
    data = stream.read(flush=True)
    rec.disconnect()
    return data or b""


def write_rrd(r: Rollout, path: str | Path, name: str = "reflexgait") -> Path:
    """Save a Rerun .rrd file of rollout r atomically (temporary file, then rename)."""
    from reflexcore.atomic import atomic_write

    path = Path(path)
    atomic_write(path, rrd_bytes(r, name))
    return path
