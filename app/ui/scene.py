"""The 3D view: the MJCF's segments and contact spheres (mjviser), muscle paths coloured by
activation, ground-reaction-force arrows, and a ground with a mark every metre.

The pose always comes from the simulated record: qpos is set from the recorded coordinates and
mj_kinematics gives the body frames and the muscle path points. Camera follow moves the world
(ground and model together) so that the pelvis stays at x = 0; the browser's camera is left alone.
"""
from __future__ import annotations

import threading

import mujoco
import numpy as np
import viser

from reflexcore.model import CONTACT_SPHERES, coords_to_qpos, ground_corrected, layout, load_model
from reflexcore.names import MUSCLES

GRF_SCALE = 0.35         # m of arrow per body weight (a running peak of ~3 BW stays in view)
GRF_MIN_BW = 0.01        # arrows shorter than this (in BW) are hidden
MARK_RANGE = 12          # distance labels drawn from pelvis - 12 m to pelvis + 12 m
GROUND_EXTENT = (-150.0, 250.0)  # m: ground grid and metre ticks along x
LEG_COLORS = {0: (30, 160, 60), 1: (230, 120, 20)}  # right, left GRF arrows


def activation_rgb(a: np.ndarray) -> np.ndarray:
    """(…,) activation 0..1 -> (…, 3) uint8: blue (0) to red (1)."""
    a = np.clip(np.nan_to_num(np.asarray(a, float)), 0.0, 1.0)[..., None]
    blue = np.array([40.0, 80.0, 255.0])
    red = np.array([255.0, 30.0, 30.0])
    return (blue + (red - blue) * a).astype(np.uint8)


def muscle_site_paths(model: mujoco.MjModel) -> list[np.ndarray]:
    """Per muscle (MUSCLES order) the site ids of its path points, origin to insertion."""
    out = []
    for name in MUSCLES:
        t = model.tendon(name).id
        adr, num = model.tendon_adr[t], model.tendon_num[t]
        ids = [int(model.wrap_objid[k]) for k in range(adr, adr + num)
               if model.wrap_type[k] == mujoco.mjtWrap.mjWRAP_SITE]
        out.append(np.array(ids, dtype=np.int64))
    return out


class GaitScene:
    """Draws one pose of the model, its muscles and GRFs into a viser scene (shared by every client)."""

    def __init__(self, server: viser.ViserServer, model: mujoco.MjModel | None = None):
        from mjviser import ViserMujocoScene
        from mjviser.conversions import get_body_name

        self.server = server
        self.model = model if model is not None else load_model()
        self.data = mujoco.MjData(self.model)
        self.lay = layout(self.model)
        self.lock = threading.Lock()
        self.follow = True
        self.show_muscles = True
        self.show_grf = True
        self.body_weight = self.lay.body_weight

        server.scene.set_up_direction("+z")
        self.mj = ViserMujocoScene(server, self.model, num_envs=1)
        self.mj.camera_tracking_enabled = False  # we shift the world ourselves (x only)
        # Replace the MJCF floor (an infinite grid that cannot follow the pelvis) by our own ground.
        server.scene.add_grid(f"/fixed_bodies/{get_body_name(self.model, 0)}/floor", visible=False)

        # muscle segments: index pairs into a (n_points, 3) array of site positions
        paths = muscle_site_paths(self.model)
        a_idx, b_idx, owner = [], [], []
        for m, ids in enumerate(paths):
            for k in range(len(ids) - 1):
                a_idx.append(ids[k])
                b_idx.append(ids[k + 1])
                owner.append(m)
        self._seg_a, self._seg_b = np.array(a_idx), np.array(b_idx)
        self._seg_owner = np.array(owner)
        self._spheres = [self.model.geom(n).id for n in CONTACT_SPHERES]
        self._radius = float(self.model.geom_size[self._spheres[0], 0])

        self.ground = server.scene.add_frame("/ground", show_axes=False)
        lo, hi = GROUND_EXTENT
        server.scene.add_grid("/ground/grid", width=hi - lo, height=3.0, cell_size=0.25, section_size=1.0,
                              position=((lo + hi) / 2, 0.0, 0.0), plane_color=(235, 235, 235),
                              plane_opacity=0.5, cell_color=(200, 200, 200), section_color=(120, 120, 120),
                              section_thickness=1.4, shadow_opacity=0.15)
        xs = np.arange(np.ceil(lo), np.floor(hi) + 1)
        ticks = np.zeros((len(xs), 2, 3), np.float32)
        ticks[:, 0, 0] = ticks[:, 1, 0] = xs
        ticks[:, 0, 1], ticks[:, 1, 1] = -0.7, 0.7
        ticks[:, :, 2] = 0.001
        server.scene.add_line_segments("/ground/ticks", ticks, (90, 90, 90), thickness=0.012)
        self._marks = [server.scene.add_label(f"/ground/mark{k}", "", position=(0.0, -0.75, 0.0),
                                              anchor="top-center", font_screen_scale=0.9)
                       for k in range(2 * MARK_RANGE + 1)]
        self._mark_center: int | None = None

        self._muscles = server.scene.add_line_segments(
            "/overlay/muscles", np.zeros((len(self._seg_a), 2, 3), np.float32),
            np.zeros((len(self._seg_a), 2, 3), np.uint8), thickness=0.015)
        self._arrows = [server.scene.add_arrows(f"/overlay/grf_{s}", np.zeros((1, 2, 3), np.float32),
                                                LEG_COLORS[i], shaft_radius=0.012, head_radius=0.03,
                                                head_length=0.06, visible=False)
                        for i, s in enumerate(("r", "l"))]

    # -- drawing --
    def initial_qpos(self, coords: np.ndarray) -> np.ndarray:
        """qpos of an initial state as the simulator starts it (raised out of the floor if needed)."""
        return ground_corrected(self.model, coords_to_qpos(self.model, coords, self.lay))

    def show(self, qpos: np.ndarray, activation: np.ndarray | None = None, grf: np.ndarray | None = None) -> None:
        """Draw pose qpos (nq,), muscle activations (18,) and GRF (2, 2) N [right/left][x, vertical]."""
        with self.lock:
            d = self.data
            d.qpos[:] = qpos
            mujoco.mj_kinematics(self.model, d)
            px = float(d.xpos[self.lay.root_body, 0])
            off = np.array([-px if self.follow else 0.0, 0.0, 0.0])
            with self.server.atomic():
                self.mj.update_from_arrays((d.xpos + off)[None], d.xmat.reshape(-1, 3, 3)[None])
                self.ground.position = off
                self._update_marks(px)
                self._draw_muscles(off, activation)
                self._draw_grf(off, grf)
            self.server.flush()

    def _update_marks(self, px: float) -> None:
        c = int(np.floor(px))
        if c == self._mark_center:
            return
        self._mark_center = c
        for k, h in enumerate(self._marks):
            x = c - MARK_RANGE + k
            h.position = (float(x), -0.75, 0.0)
            h.text = f"{x} m"

    def _draw_muscles(self, off: np.ndarray, activation: np.ndarray | None) -> None:
        h = self._muscles
        h.visible = self.show_muscles
        if not self.show_muscles:
            return
        sx = self.data.site_xpos + off
        pts = np.stack([sx[self._seg_a], sx[self._seg_b]], axis=1).astype(np.float32)
        a = np.zeros(len(MUSCLES)) if activation is None else np.asarray(activation, float)
        rgb = activation_rgb(a[self._seg_owner])
        h.points = pts
        h.colors = np.repeat(rgb[:, None, :], 2, axis=1)

    def contact_origin(self, leg: int) -> np.ndarray:
        """Ground point under a foot (world frame), weighted towards the sphere(s) nearest the floor."""
        ids = self._spheres[2 * leg:2 * leg + 2]
        p = self.data.geom_xpos[ids]
        depth = self._radius + 0.01 - p[:, 2]
        w = np.clip(depth, 0.0, None)
        o = (w / w.sum()) @ p if w.sum() > 0 else p[int(np.argmin(p[:, 2]))].copy()
        o[2] = 0.0
        return o

    def _draw_grf(self, off: np.ndarray, grf: np.ndarray | None) -> None:
        for leg, h in enumerate(self._arrows):
            if grf is None or not self.show_grf:
                h.visible = False
                continue
            f = np.nan_to_num(np.asarray(grf[leg], float))  # [x, vertical] N
            mag = float(np.hypot(f[0], f[1])) / self.body_weight
            if mag < GRF_MIN_BW:
                h.visible = False
                continue
            o = self.contact_origin(leg) + off
            tip = o + GRF_SCALE / self.body_weight * np.array([f[0], 0.0, f[1]])
            h.points = np.array([[o, tip]], np.float32)
            h.visible = True
