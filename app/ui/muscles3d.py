"""Muscle paths in the 3D view as tubes: one cylinder per path segment (site to site), coloured by
the muscle's activation, drawn as one batched mesh so that a click can name the muscle.

Segments are instances of a unit cylinder (radius 1, height 1 along z, centred): instance k sits at
its segment's midpoint, turned so that z runs along the segment, scaled to (radius, radius,
length). viser reports which instance a click hit; that (or, failing it, the segment nearest the
click's ray) picks the muscle, whose name is then shown on a label beside it and in the page.
"""
from __future__ import annotations

import numpy as np

from reflexcore.names import MUSCLES

TUBE_RADIUS = 0.011  # m: thick enough to see beside the bones from 3 m, thin enough to tell muscles apart
SIDES = 10           # facets around a tube

TITLES = {"hamstrings": "hamstrings", "bifemsh": "biceps femoris short head", "glut_max": "gluteus maximus",
          "iliopsoas": "iliopsoas", "rect_fem": "rectus femoris", "vasti": "vasti", "gastroc": "gastrocnemius",
          "soleus": "soleus", "tib_ant": "tibialis anterior"}


def muscle_title(name: str) -> str:
    """'soleus_r' -> 'soleus (right)'."""
    base, side = name.rsplit("_", 1)
    return f"{TITLES.get(base, base)} ({'right' if side == 'r' else 'left'})"


def unit_cylinder(sides: int = SIDES) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (2 sides + 2, 3), faces (4 sides, 3)) of a closed cylinder: radius 1, z from -0.5 to 0.5."""
    ang = 2 * np.pi * np.arange(sides) / sides
    ring = np.column_stack([np.cos(ang), np.sin(ang)])
    v = np.vstack([np.column_stack([ring, np.full(sides, -0.5)]), np.column_stack([ring, np.full(sides, 0.5)]),
                   [[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]]]).astype(np.float32)
    f = []
    for i in range(sides):
        j = (i + 1) % sides
        f += [[i, j, sides + i], [j, sides + j, sides + i],      # side wall (outward)
              [2 * sides, j, i], [2 * sides + 1, sides + i, sides + j]]  # bottom and top caps
    return v, np.array(f, np.uint32)


def segment_transforms(a: np.ndarray, b: np.ndarray, radius: float = TUBE_RADIUS
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Instance poses of the unit cylinder spanning segments a[k] -> b[k] ((N, 3) m): positions
    (N, 3), wxyz quaternions (N, 4) turning +z onto b - a, and scales (N, 3)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    d = b - a
    length = np.linalg.norm(d, axis=1)
    u = d / np.maximum(length, 1e-12)[:, None]
    # the rotation from z to u: half-way vector h = (z + u)/|z + u|, q = (z.h, z x h)
    h = u + np.array([0.0, 0.0, 1.0])
    hn = np.linalg.norm(h, axis=1)
    q = np.zeros((len(a), 4))
    ok = hn > 1e-9
    h[ok] /= hn[ok, None]
    q[ok, 0] = h[ok, 2]
    q[ok, 1] = -h[ok, 1]
    q[ok, 2] = h[ok, 0]
    q[~ok] = (0.0, 1.0, 0.0, 0.0)  # u = -z: half a turn about x
    scales = np.column_stack([np.full(len(a), radius), np.full(len(a), radius), np.maximum(length, 1e-6)])
    return ((a + b) / 2).astype(np.float32), q.astype(np.float32), scales.astype(np.float32)


def nearest_segment(origin, direction, a: np.ndarray, b: np.ndarray) -> tuple[int, float]:
    """(index, distance in m) of the segment a[k] -> b[k] nearest the ray origin + t direction (t >= 0)."""
    o = np.asarray(origin, float)
    r = np.asarray(direction, float)
    r = r / np.linalg.norm(r)
    best, best_d = -1, np.inf
    for k in range(len(a)):
        p, s = np.asarray(a[k], float), np.asarray(b[k], float) - np.asarray(a[k], float)
        # closest points of the ray and the segment: the unclamped solution, clamped, refined once
        w0 = o - p
        A, B, C = r @ r, r @ s, s @ s
        D, E = r @ w0, s @ w0
        den = A * C - B * B
        v = np.clip((A * E - B * D) / den, 0.0, 1.0) if den > 1e-12 else 0.0
        t = max((B * v - D) / A, 0.0)
        v = np.clip((t * B + E) / C, 0.0, 1.0) if C > 1e-12 else 0.0
        dist = float(np.linalg.norm(o + t * r - (p + v * s)))
        if dist < best_d:
            best, best_d = k, dist
    return best, best_d


class MuscleTubes:
    """The tubes of every muscle segment in one viser scene, and which muscle was picked.

    seg_owner[k] is the MUSCLES index of segment k. update(a, b, rgb) moves and colours them;
    pick(instance, origin, direction) returns the muscle a click hit (or None)."""

    PICK_TOLERANCE = 0.05  # m: a click ray passing further than this from every tube picks nothing

    def __init__(self, server, name: str, seg_owner: np.ndarray, on_click=None):
        self.server = server
        self.seg_owner = np.asarray(seg_owner, np.int64)
        n = len(self.seg_owner)
        v, f = unit_cylinder()
        self._a = np.zeros((n, 3))
        self._b = np.zeros((n, 3))
        self.handle = server.scene.add_batched_meshes_simple(
            name, v, f, batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), batched_positions=np.zeros((n, 3)),
            batched_scales=np.full((n, 3), 1e-6), batched_colors=np.zeros((n, 3), np.uint8), lod="off",
            cast_shadow=False, receive_shadow=False)
        self.label = server.scene.add_label(f"{name}_label", "", position=(0.0, 0.0, 0.0), visible=False,
                                            anchor="bottom-left", font_screen_scale=1.1)
        self.selected: int | None = None  # MUSCLES index of the picked muscle
        if on_click is not None:
            self.handle.on_click(on_click)

    @property
    def visible(self) -> bool:
        return self.handle.visible

    @visible.setter
    def visible(self, v: bool) -> None:
        self.handle.visible = v
        self.label.visible = v and self.selected is not None

    def update(self, a: np.ndarray, b: np.ndarray, rgb: np.ndarray, activation: np.ndarray) -> None:
        """Segments a -> b ((N, 3), m, world frame) with colours rgb (N, 3) uint8; the label follows
        the picked muscle and shows its activation (18,)."""
        self._a, self._b = np.asarray(a, float), np.asarray(b, float)
        pos, q, sc = segment_transforms(a, b)
        h = self.handle
        h.batched_positions = pos
        h.batched_wxyzs = q
        h.batched_scales = sc
        h.batched_colors = np.asarray(rgb, np.uint8)
        if self.selected is not None:
            ks = np.flatnonzero(self.seg_owner == self.selected)
            mid = (self._a[ks[len(ks) // 2]] + self._b[ks[len(ks) // 2]]) / 2
            self.label.position = tuple(float(x) for x in mid + np.array([0.0, -0.05, 0.0]))
            self.label.text = f"{MUSCLES[self.selected]} · a = {float(activation[self.selected]):.2f}"
            self.label.visible = self.handle.visible

    def pick(self, instance: int | None, origin, direction) -> int | None:
        """The MUSCLES index a click hit: the tube instance viser names, else the tube nearest the
        ray within PICK_TOLERANCE; None if none."""
        if instance is not None and 0 <= instance < len(self.seg_owner):
            return int(self.seg_owner[instance])
        k, d = nearest_segment(origin, direction, self._a, self._b)
        return int(self.seg_owner[k]) if k >= 0 and d <= self.PICK_TOLERANCE else None

    def select(self, muscle: int | None) -> None:
        self.selected = muscle
        if muscle is None:
            self.label.visible = False


__all__ = ["MuscleTubes", "segment_transforms", "nearest_segment", "unit_cylinder", "muscle_title", "TUBE_RADIUS"]
