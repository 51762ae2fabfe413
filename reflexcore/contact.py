"""Hunt-Crossley sphere-on-plane contact with Simbody/OpenSim friction (OpenSim's HuntCrossleyForce).

Per sphere of radius R at depth d (m) into the floor, penetrating at d_dot (m/s), slipping at v (m/s):

    F_n = (4/3) k sqrt(R) d^1.5 (1 + 1.5 c d_dot),   clipped at 0            (N, upward on the foot)
    mu(v) = min(v/v_t, 1) (mu_d + 2 (mu_s - mu_d) / (1 + (v/v_t)^2)) + mu_v v
    F_t = -sign(v) mu(|v|) F_n                                                  (N, against the slip)

k is the combined stiffness. OpenSim stores each material's stiffness as s^(2/3) and weights two
equal materials by 1/2, so k = s / 2^1.5 for s = 5e6 on both sides (1.768e6). The constants are read
from the MJCF's `contact:hunt_crossley` numeric (written by models/build_model.py from the .osim):
k, c (s/m), mu_s, mu_d, mu_v (s/m), v_t (m/s).

The kernel applies these forces as generalised forces J^T F (with MuJoCo's collision off). Their
damping and friction are stiff (d F_t / d v = 8.6 F_n per m/s near zero slip), so the kernel treats
their dissipative part (normal damping and friction) as dampers F_d = -S v with the coefficients
S = diag(mu(|v|) F_n / |v|, 1.5 c F_elastic) frozen over the step and the velocity taken at the end of
the step, v + dt A F_d, where A = J M^-1 J^T is the inverse effective mass at the contact points
(M^-1 from MuJoCo's own sparse factor of M, qLD):
(I + dt S A) F_d = -S v. With S >= 0 and A positive semi-definite this is stable for any step and
cannot reverse a slip within one step; the elastic part (4/3) k sqrt(R) d^1.5 stays explicit, so a
body at rest gets exactly F(v = 0) (see `implicit_forces`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .limit import past_limit

# Index of each constant in the MJCF numeric and in the kernel's table.
K, C, MU_S, MU_D, MU_V, V_T = range(6)
FIELDS = ("stiffness", "dissipation", "static_friction", "dynamic_friction", "viscous_friction",
          "transition_velocity")
# Allowed ranges of the constants (SI); checked when a model is loaded.
RANGES = {"stiffness": (1e3, 1e10), "dissipation": (0.0, 100.0), "static_friction": (0.0, 10.0),
          "dynamic_friction": (0.0, 10.0), "viscous_friction": (0.0, 100.0), "transition_velocity": (1e-4, 10.0)}
NUMERIC = "contact:hunt_crossley"


class ContactError(ValueError):
    """Contact constants out of range; the message names the field and the range."""


@dataclass(frozen=True)
class ContactParams:
    """Hunt-Crossley constants of the feet (SI): combined stiffness k (N/m^2), dissipation c (s/m),
    friction coefficients, viscous friction mu_v (s/m) and transition velocity v_t (m/s); radius (m)."""

    stiffness: float = 5e6 / 2 ** 1.5
    dissipation: float = 1.0
    static_friction: float = 0.9
    dynamic_friction: float = 0.6
    viscous_friction: float = 0.6
    transition_velocity: float = 0.15
    radius: float = 0.03

    def __post_init__(self) -> None:
        for name in FIELDS:
            v = getattr(self, name)
            lo, hi = RANGES[name]
            if not (isinstance(v, (int, float)) and np.isfinite(v) and lo <= v <= hi):
                raise ContactError(f"{NUMERIC} {name} = {v!r} out of range [{lo:g}, {hi:g}]")
        if not (0.001 <= self.radius <= 0.2):
            raise ContactError(f"contact sphere radius = {self.radius!r} out of range [0.001, 0.2] m")

    def table(self) -> np.ndarray:
        """The six constants in kernel order (K, C, MU_S, MU_D, MU_V, V_T)."""
        return np.array([getattr(self, n) for n in FIELDS], float)


def params_from_values(values, radius: float) -> ContactParams:
    """ContactParams from the numeric's six values (kernel order) and the sphere radius (m)."""
    values = np.asarray(values, float).ravel()
    if values.size != len(FIELDS):
        raise ContactError(f"{NUMERIC} must hold {len(FIELDS)} values ({', '.join(FIELDS)}), has {values.size}")
    return ContactParams(**{n: float(v) for n, v in zip(FIELDS, values)}, radius=float(radius))


@njit(cache=True, nogil=True)
def normal_force(depth, rate, radius, tab):
    """Hunt-Crossley normal force (N, >= 0), its elastic part (N) and its derivative by the penetration
    rate (N s/m); all zero out of contact or where the damping pulls harder than the spring pushes."""
    if depth <= 0.0:
        return 0.0, 0.0, 0.0
    fh = (4.0 / 3.0) * tab[K] * np.sqrt(radius) * depth * np.sqrt(depth)
    f = fh * (1.0 + 1.5 * tab[C] * rate)
    if f <= 0.0:
        return 0.0, 0.0, 0.0
    return f, fh, 1.5 * tab[C] * fh


@njit(cache=True, nogil=True)
def friction_coefficient(v, tab):
    """mu(v) for a slip speed v >= 0 (m/s), and mu(v) / v (s/m), finite at v = 0 (the slope there)."""
    vt = tab[V_T]
    x = v / vt
    mud, mus = tab[MU_D], tab[MU_S]
    g = mud + 2.0 * (mus - mud) / (1.0 + x * x)
    if x < 1.0:
        return x * g + tab[MU_V] * v, g / vt + tab[MU_V]
    mu = g + tab[MU_V] * v
    return mu, mu / v


@njit(cache=True, nogil=True)
def sphere_force_scalar(depth, rate, slip, radius, tab):
    """(normal, friction) in N of one sphere: friction along +x on the foot for a slip velocity `slip`."""
    fn, _, _ = normal_force(depth, rate, radius, tab)
    mu, _ = friction_coefficient(abs(slip), tab)
    ft = -mu * fn if slip > 0.0 else (mu * fn if slip < 0.0 else 0.0)
    return fn, ft


@njit(cache=True)
def _sphere_force_arrays(d, r, s, radius, tab, fn, ft):
    for i in range(d.shape[0]):
        fn[i], ft[i] = sphere_force_scalar(d[i], r[i], s[i], radius, tab)


def sphere_force(depth_m, penetration_rate_mps, slip_speed_mps, params: ContactParams | None = None):
    """Normal (N, >= 0, upward) and friction (N, along +x on the foot) of one sphere on the floor.

    Vectorised: the three inputs broadcast; depth (m) > 0 inside the floor, penetration rate (m/s) > 0
    going deeper, slip speed (m/s) of the contact point along +x (friction opposes it).
    """
    p = params or ContactParams()
    d, r, s = np.broadcast_arrays(np.asarray(depth_m, float), np.asarray(penetration_rate_mps, float),
                                  np.asarray(slip_speed_mps, float))
    shape = d.shape
    fn, ft = np.empty(d.size), np.empty(d.size)
    _sphere_force_arrays(np.ascontiguousarray(d).ravel(), np.ascontiguousarray(r).ravel(),
                         np.ascontiguousarray(s).ravel(), p.radius, p.table(), fn, ft)
    return fn.reshape(shape), ft.reshape(shape)


# --- the kernel's part: forces of every sphere of one simulation, linearly implicit ----------------
N_SPHERES = 4
N_LIMITS = 6  # joint limits the solve can hold (hip, knee and ankle of each leg: model.LIMITED_COORDS)
NROW = 2 * N_SPHERES + N_LIMITS  # rows: (x, z) of each touching sphere, then one per joint past its limit


@njit(cache=True, nogil=True)
def _lt_solve(qLD, rowadr, rownnz, colind, nv, B, ncol):
    """B <- L^-T B in place (nv, ncol), for MuJoCo's factor M = L' D L (qLD: L's rows in M's CSR layout,
    D on the diagonal; no fill-in along the kinematic tree). Then B1' M^-1 B2 = (L^-T B1)' D^-1 (L^-T B2)."""
    for c in range(ncol):
        for i in range(nv - 1, -1, -1):
            xi = B[i, c]
            if xi != 0.0:
                for k in range(rownnz[i] - 1):
                    B[colind[rowadr[i] + k], c] -= qLD[rowadr[i] + k] * xi


@njit(cache=True, nogil=True)
def _gauss_solve(A, b, n):
    """Solve A x = b in place of b by Gaussian elimination with partial pivoting (A overwritten)."""
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if p != c:
            for k in range(n):
                A[c, k], A[p, k] = A[p, k], A[c, k]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            if f != 0.0:
                for k in range(c, n):
                    A[r, k] -= f * A[c, k]
                b[r] -= f * b[c]
    for r in range(n - 1, -1, -1):
        s = b[r]
        for k in range(r + 1, n):
            s -= A[r, k] * b[k]
        b[r] = s / A[r, r]


# Weight of the end-of-step position in the elastic force, F_el(q + THETA dt v_new): 0 is explicit
# (unstable once dt sqrt(k_contact / m_eff) > 2, met at heel strike at 2 ms), 1 is implicit Euler.
THETA = 1.0


def work_array(nv: int) -> np.ndarray:
    """Scratch of implicit_forces for a model with nv dofs."""
    return np.zeros((max(nv, NROW), NROW + 1 + 3 * NROW + 4))


@njit(cache=True, nogil=True)
def implicit_forces(geom_xpos, xanchor, xaxis, qvel, qacc, qLD, qLDiagInv, sphere_geom, chain, dof_hinge,
                    rowadr, rownnz, colind, radius, tab, dt, use_acc, qfrc_prev, qfrc, cforce, work,
                    qpos, lim_q, lim_v, lim_tab, with_limits):
    """Contact forces of the four spheres of one simulation, added to qfrc (nv,) as J^T F; returns how many touch.

    Linearly implicit: each force is taken at the end of the step, F = F_el + theta dt K v_new - S v_new
    (K: the Hertz stiffness -1.5 F_el / d on the normal, S: the dampers of the module docstring), with the
    contact points' velocity v_new = v + dt (A F + b), A = J M^-1 J^T over the touching spheres. b is the
    points' acceleration by every other force, taken from the last step (J (qacc - M^-1 qfrc_prev),
    use_acc = 1; 0 on the first step): so a body at rest keeps exactly F(v = 0) and a steady creep is
    the friction law's.
    geom_xpos (ngeom, 3), xanchor/xaxis (njnt, 3) (one dof per joint), qvel, qacc (nv,), qLD, qLDiagInv: MuJoCo's factor of M;
    sphere_geom (4,); chain (4, nv): 1 where the dof moves the sphere; dof_hinge (nv,): 1 hinge, 0 slide.
    qfrc_prev (nv,): this contact's generalised force of the last step. cforce (4, 2): the force (x, z) on
    each sphere's foot (N). work: work_array(nv) scratch.
    Each contact point is the middle of the overlap, (x, y, -d/2) for a sphere centre at height R - d.
    with_limits = 1: each joint past its limit (qpos[lim_q] outside lim_tab's lower, upper; lim_v its dof) joins
    the same solve as a row with J = e_dof, F_el = -k (q - limit) and E = -(b + theta dt k) (lim_tab's stiffness
    Nm/rad, damping Nm s/rad): the one-sided spring-damper of kernel.limit_torques, taken at the end of the step
    together with the contact it pushes against; qfrc_prev then holds the limits' torques too.
    """
    nv = qvel.shape[0]
    c0 = NROW + 1
    X = work[:nv, :c0]                 # L^-T [J^T, qfrc_prev]
    JT = work[:nv, c0:c0 + NROW]       # J^T of the touching spheres' rows
    A = work[:NROW, c0 + NROW:c0 + 2 * NROW]
    S = work[:NROW, c0 + 2 * NROW:c0 + 3 * NROW]
    rhs = work[:NROW, c0 + 3 * NROW]
    vel = work[:NROW, c0 + 3 * NROW + 1]
    E = work[:NROW, c0 + 3 * NROW + 2]  # diagonal of theta dt K - S (N s/m, <= 0)
    who = work[:NROW, c0 + 3 * NROW + 3]  # sphere of each touching pair of rows
    na = 0
    for s in range(N_SPHERES):
        cforce[s, 0] = 0.0
        cforce[s, 1] = 0.0
        g = sphere_geom[s]
        cx, cy, cz = geom_xpos[g, 0], geom_xpos[g, 1], geom_xpos[g, 2]
        depth = radius - cz
        if depth <= 0.0:
            continue
        pz = -0.5 * depth
        vx = 0.0
        vz = 0.0
        rx_, rz_ = 2 * na, 2 * na + 1
        for j in range(nv):
            jx = 0.0
            jz = 0.0
            if chain[s, j] != 0:
                if dof_hinge[j]:
                    rx, ry, rz = cx - xanchor[j, 0], cy - xanchor[j, 1], pz - xanchor[j, 2]
                    ax, ay, az = xaxis[j, 0], xaxis[j, 1], xaxis[j, 2]
                    jx = ay * rz - az * ry
                    jz = ax * ry - ay * rx
                else:
                    jx, jz = xaxis[j, 0], xaxis[j, 2]
            JT[j, rx_] = jx
            JT[j, rz_] = jz
            vx += jx * qvel[j]
            vz += jz * qvel[j]
        fn, fh, dfn = normal_force(depth, -vz, radius, tab)
        if fn <= 0.0:
            continue
        mu, mu_per_v = friction_coefficient(abs(vx), tab)
        vel[rx_] = vx
        vel[rz_] = vz
        rhs[rx_] = 0.0
        rhs[rz_] = fh
        E[rx_] = -mu_per_v * fn                                  # friction's secant coefficient
        E[rz_] = -dfn - THETA * dt * 1.5 * fh / depth            # normal damping and Hertz stiffness
        who[na] = s
        na += 1
    nr = 2 * na
    if with_limits:
        for lim in range(lim_q.shape[0]):
            d = past_limit(qpos[lim_q[lim]], lim_tab[lim, 0], lim_tab[lim, 1])
            if d == 0.0:
                continue
            kl, bl = lim_tab[lim, 2], lim_tab[lim, 3]
            dof = lim_v[lim]
            for j in range(nv):
                JT[j, nr] = 0.0
            JT[dof, nr] = 1.0
            vel[nr] = qvel[dof]
            rhs[nr] = -kl * d
            E[nr] = -bl - THETA * dt * kl                        # limit damping and stiffness
            nr += 1
    if nr == 0:
        for j in range(nv):
            qfrc_prev[j] = 0.0
        return 0
    # A = J M^-1 J^T = Z' D^-1 Z and J M^-1 qfrc_prev = Z' D^-1 w, with [Z, w] = L^-T [J^T, qfrc_prev]
    for i in range(nv):
        for r in range(nr):
            X[i, r] = JT[i, r]
        X[i, nr] = qfrc_prev[i]
    _lt_solve(qLD, rowadr, rownnz, colind, nv, X, nr + 1)
    for r in range(nr):
        for c in range(r, nr):
            s_ = 0.0
            for k in range(nv):
                s_ += X[k, r] * qLDiagInv[k] * X[k, c]
            A[r, c] = s_
            A[c, r] = s_
    # (I - dt E A) F = F_el + E (v + dt b)
    for r in range(nr):
        b = 0.0
        if use_acc:
            for k in range(nv):
                b += JT[k, r] * qacc[k] - X[k, r] * qLDiagInv[k] * X[k, nr]
        rhs[r] += E[r] * (vel[r] + dt * b)
        for c in range(nr):
            S[r, c] = (1.0 if r == c else 0.0) - dt * E[r] * A[r, c]
    _gauss_solve(S, rhs, nr)
    for j in range(nv):
        qfrc_prev[j] = 0.0
    for a in range(na):
        s = int(who[a])
        fx = rhs[2 * a]
        fz = rhs[2 * a + 1]
        if fz < 0.0:
            fz = 0.0
        cforce[s, 0] = fx
        cforce[s, 1] = fz
        for j in range(nv):
            g_ = JT[j, 2 * a] * fx + JT[j, 2 * a + 1] * fz
            qfrc[j] += g_
            qfrc_prev[j] += g_
    for r in range(2 * na, nr):
        for j in range(nv):
            g_ = JT[j, r] * rhs[r]
            qfrc[j] += g_
            qfrc_prev[j] += g_
    return na


def csr_table(model) -> np.ndarray:
    """(3, max(nM, nv)) int: MuJoCo's M_rowadr, M_rownnz, M_colind, zero-padded (the kernel's m_csr)."""
    csr = np.zeros((3, max(model.nM, model.nv)), np.int64)
    csr[0, :model.nv], csr[1, :model.nv], csr[2, :model.nM] = model.M_rowadr, model.M_rownnz, model.M_colind
    return csr


def add_forces(model, data, sphere_geom, chain, hinge, params: ContactParams, qfrc_prev: np.ndarray,
               first: bool = False, limits=None) -> np.ndarray:
    """Add the four spheres' forces at data's state to data.qfrc_applied (plain MjData, e.g. in tests).

    Needs data's kinematics and mass matrix current and data.qacc from the last mj_step (first=True
    before the first step). qfrc_prev (nv,): the contact's generalised force of the last call, updated
    in place. limits: None, or (qpos address (n,), dof address (n,), table (n, 4) lower, upper, stiffness, damping)
    of joint limits solved with the contact (implicit_forces' with_limits). Returns (4, 2): each sphere's (x, z)
    force on the foot (N)."""
    cforce = np.zeros((N_SPHERES, 2))
    work = work_array(model.nv)
    implicit_forces(data.geom_xpos, data.xanchor, data.xaxis, data.qvel, data.qacc, data.qLD, data.qLDiagInv,
                    np.asarray(sphere_geom, np.int64), np.asarray(chain, np.int64), np.asarray(hinge, np.int64),
                    *csr_table(model), params.radius, params.table(), float(model.opt.timestep), int(not first),
                    qfrc_prev, data.qfrc_applied, cforce, work, data.qpos,
                    *((np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4)), 0) if limits is None else
                      (np.asarray(limits[0], np.int64), np.asarray(limits[1], np.int64),
                       np.asarray(limits[2], float), 1)))
    return cforce
