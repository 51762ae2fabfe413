"""The 3D view: the MJCF's segments (semi-transparent, so the muscles inside them show) and
contact spheres, muscle paths as tubes coloured by activation (app.ui.muscles3d; a click names the
muscle), ground-reaction-force arrows, and a ground with a mark every metre.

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

BONE_OPACITY = 0.45      # segments (group 1 geoms): see-through, so the muscle paths inside them are visible
SPHERE_OPACITY = 0.8     # contact spheres (group 2): nearly solid
SPHERE_RGB = (95, 95, 95)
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


def body_meshes(model: mujoco.MjModel) -> list[tuple[int, int, np.ndarray, np.ndarray, tuple, float]]:
    """(body id, geom group, vertices (V, 3) in the body frame, faces (F, 3), rgb 0..255, opacity)
    per visible geom group of each moving body: the segments semi-transparent (BONE_OPACITY), the
    contact spheres grey at SPHERE_OPACITY, anything else opaque."""
    from mjviser.conversions import merge_geoms

    groups: dict[tuple[int, int], list[int]] = {}
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        if b == 0 or model.geom_rgba[g, 3] == 0:
            continue
        groups.setdefault((b, int(model.geom_group[g])), []).append(g)
    out = []
    for (b, grp), ids in groups.items():
        mesh = merge_geoms(model, ids)
        # contact spheres in grey: the MJCF's blue would read as a muscle at activation 0
        rgb = SPHERE_RGB if grp == 2 else tuple(int(round(255 * float(c))) for c in model.geom_rgba[ids[0], :3])
        opacity = {1: BONE_OPACITY, 2: SPHERE_OPACITY}.get(grp, 1.0)
        out.append((b, grp, np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32), rgb, opacity))
    return out


class GaitScene:
    """Draws one pose of the model, its muscles and GRFs into a viser scene (shared by every client)."""

    def __init__(self, server: viser.ViserServer, model: mujoco.MjModel | None = None, on_pick=None):
        """on_pick(client, muscle index or None): a click on the muscles (see MuscleTubes.pick)."""
        from .muscles3d import MuscleTubes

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
        # one frame per moving body, its geoms as meshes with a real (transparent) material: a GLB
        # would carry the geoms' alpha in vertex colours, which the browser ignores
        self._bodies: dict[int, viser.FrameHandle] = {}
        self.body_handles = []
        for b, grp, v, f, rgb, opacity in body_meshes(self.model):
            name = self.model.body(b).name
            if b not in self._bodies:
                self._bodies[b] = server.scene.add_frame(f"/model/{name}", show_axes=False)
            self.body_handles.append(server.scene.add_mesh_simple(
                f"/model/{name}/group{grp}", v, f, color=rgb, opacity=None if opacity >= 1.0 else opacity,
                cast_shadow=grp != 2, receive_shadow=False))
        self._body_ids = np.array(sorted(self._bodies), np.int64)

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

        self._on_pick = on_pick
        self.muscles = MuscleTubes(server, "/overlay/muscles", self._seg_owner, on_click=self._clicked)
        self._activation = np.zeros(len(MUSCLES))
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
                for b in self._body_ids:
                    h = self._bodies[int(b)]
                    h.position = tuple(float(x) for x in d.xpos[b] + off)
                    h.wxyz = tuple(float(x) for x in d.xquat[b])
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
        m = self.muscles
        m.visible = self.show_muscles
        if not self.show_muscles:
            return
        sx = self.data.site_xpos + off
        a = np.zeros(len(MUSCLES)) if activation is None else np.asarray(activation, float)
        self._activation = a
        m.update(sx[self._seg_a], sx[self._seg_b], activation_rgb(a[self._seg_owner]), a)

    def _clicked(self, event) -> None:
        """A click on the muscle tubes: validate what the browser sent, pick the muscle, tell on_pick."""
        from .validation import InputError, check_click

        try:
            origin, direction, inst = check_click(event.ray_origin, event.ray_direction, event.instance_index)
        except InputError:
            return  # a malformed click picks nothing (the guard refuses it before it gets here)
        with self.lock:
            muscle = self.muscles.pick(inst, origin, direction)
            self.muscles.select(muscle)
        if self._on_pick is not None:
            self._on_pick(event.client, muscle)

    def selected_muscle(self) -> tuple[str, float] | None:
        """(name, activation) of the muscle last clicked, or None."""
        k = self.muscles.selected
        return None if k is None else (MUSCLES[k], float(self._activation[k]))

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
