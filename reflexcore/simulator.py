"""Batch simulation of the full model on `mujoco.batch`: N independent runs, muscles + reflexes compiled.

N = 1 is the interactive case; N = popsize is one CMA-ES generation. Per step, MuJoCo advances every
running simulation on its thread pool, then one compiled kernel (reflexcore.kernel) updates muscles
and controller for all of them; Python only loops over time steps.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from . import kernel, pathway
from .contact import csr_table, work_array
from .model import (Layout, contact_params, coords_to_qpos, ground_corrected, layout, load_model, muscle_params,
                    sphere_chains)
from .muscle import A_MIN, activation_code, curves_tendon, equilibrate_batch
from .physics import LEGACY, Physics
from .names import N_MUSCLES
from .objective import FALL_HEIGHT, distance
from .objective import effort_window as effort_window_of

# Chosen from the convergence study in README ("Time step"): see reflexgait bench / tests/test_convergence.py.
DEFAULT_TIMESTEP = 0.001  # s
DEFAULT_RECORD_DT = 0.01  # s: one recorded sample per 10 ms (CSV, plots, playback)
# SCONE's start (scone-core Model: initial_equilibration_activation): fibres are equilibrated at this
# activation before the controller's first output sets the activations.
INITIAL_EQUILIBRATION_ACTIVATION = 0.05
# A foot contact shorter than this is a scuff (a swing foot brushing the ground; stance lasts >= 0.15 s in
# every gait here), counted from SCUFF_FROM on, after the start-up transient (BatchResult.scuffs).
SCUFF_MAX = 0.05  # s
SCUFF_FROM = 1.0  # s


def default_threads() -> int:
    import os
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


@dataclass
class Rollout:
    """One simulation's record (sampled every record_dt) and its outcome; arrays in COORDS/MUSCLES order."""

    time: np.ndarray          # (T,) s
    coords: np.ndarray        # (T, 9) rad / m
    velocities: np.ndarray    # (T, 9) rad/s / m/s
    com: np.ndarray           # (T, 2) whole-body COM x (forward), y (up), m
    grf: np.ndarray           # (T, 2, 2) N, [right/left][x forward, y vertical]
    excitation: np.ndarray    # (T, 18)
    activation: np.ndarray    # (T, 18)
    fiber_length: np.ndarray  # (T, 18) L / l_opt
    force: np.ndarray         # (T, 18) F / F_max
    mtu_length: np.ndarray    # (T, 18) m
    status: str               # 'done' | 'fell' | 'diverged' | 'running'
    t_sim: float              # s
    distance: float           # m, the objective's d
    effort: float             # integral of sum a^3 over the effort window
    body_weight: float        # N
    timestep: float           # s
    physics: Physics = LEGACY # what it ran on

    @property
    def fell(self) -> bool:
        return self.status in ("fell", "diverged")

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"


@dataclass
class BatchResult:
    """Outcome of every simulation of a batch (no records)."""

    status: np.ndarray    # (N,) int codes, kernel.STATUS_NAMES
    t_sim: np.ndarray     # (N,) s
    distance: np.ndarray  # (N,) m
    effort: np.ndarray    # (N,)
    messages: list = field(default_factory=list)
    scuffs: np.ndarray | None = None  # (N,) foot contacts shorter than SCUFF_MAX s begun from SCUFF_FROM s on

    @property
    def fell(self) -> np.ndarray:
        return (self.status == kernel.FELL) | (self.status == kernel.DIVERGED)


def hunt_crossley_disable_flags(model: mujoco.MjModel) -> int:
    """MuJoCo stages the Hunt-Crossley contact leaves without work: collision (the kernel applies the
    sphere forces), the constraint solver (no contact, equality or MuJoCo limit is left), sensors (the
    contact sensors), and springs and dampers where the model has none (so the result is unchanged)."""
    D = mujoco.mjtDisableBit
    if model.neq or np.any(model.jnt_limited) or np.any(model.tendon_limited):
        flags = int(D.mjDSBL_CONTACT)
    else:
        flags = int(D.mjDSBL_CONTACT | D.mjDSBL_CONSTRAINT)
    if model.nsensor and np.all(model.sensor_type == mujoco.mjtSensor.mjSENS_CONTACT):
        flags |= int(D.mjDSBL_SENSOR)
    if not (np.any(model.jnt_stiffness) or np.any(model.tendon_stiffness)):
        flags |= int(D.mjDSBL_SPRING)
    if not (np.any(model.dof_damping) or np.any(model.tendon_damping)):
        flags |= int(D.mjDSBL_DAMPER)
    return flags


class BatchSimulator:
    """N simulations of H0918v3 with our muscles and the reflex controller, stepped together."""

    def __init__(self, nsim: int, *, timestep: float = DEFAULT_TIMESTEP, nthread: int | None = None,
                 model: mujoco.MjModel | None = None, physics: Physics = LEGACY):
        """model: a variant of load_model() (e.g. without gravity, for tests); default the shipped MJCF.
        physics: contact, activation dynamics and start (reflexcore.physics); Hunt-Crossley turns
        MuJoCo's collision off (the kernel applies the sphere forces); a pitch assist becomes pelvis_tilt's
        joint damping (on a copy of a model given)."""
        if nsim < 1:
            raise ValueError(f"nsim = {nsim} must be >= 1")
        if not isinstance(physics, Physics):
            raise TypeError("physics must be a reflexcore.physics.Physics")
        self.physics = physics
        self.model = model if model is not None else load_model(timestep)
        if physics.pitch_assist:  # MuJoCo's Euler step integrates joint damping implicitly: stable at any value
            if model is not None:
                self.model = copy.copy(model)
            self.model.dof_damping[self.model.joint("pelvis_tilt").dofadr[0]] += physics.pitch_assist
        self._modes = np.array([kernel.CONTACT_CODES[physics.contact], activation_code(physics.activation),
                                kernel.LIMIT_CODES[physics.limits]], np.int64)
        if physics.contact == "hunt_crossley":
            self.model.opt.disableflags |= hunt_crossley_disable_flags(self.model)
        self.dt = float(self.model.opt.timestep)
        self.lay: Layout = layout(self.model)
        if not (np.array_equal(self.lay.tendon_id, np.arange(N_MUSCLES))
                and np.array_equal(self.lay.actuator_id, np.arange(N_MUSCLES))):
            raise RuntimeError("model tendons/actuators must be in reflexcore.names.MUSCLES order")
        self.mp = muscle_params(self.model)
        self.width = np.ascontiguousarray(self.mp.width)
        self.nsim = nsim
        self.nthread = min(nthread or default_threads(), nsim)
        self.batch = mjbatch.Batch(self.model, nsim=nsim, nthread=self.nthread, persistent=True)
        b = self.batch
        self.qpos, self.qvel, self.ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self.qfrc, self.time = b.bind("qfrc_applied"), b.bind("time")
        self.lmt, self.com = b.bind("ten_length"), b.bind("subtree_com")
        # the contact sensors give the GRF only on MuJoCo's contact (an unbound output costs nothing)
        self.xipos = b.bind("xipos")
        self.sens = b.bind("sensordata") if physics.contact == "mujoco" else np.zeros((nsim, self.model.nsensordata))
        self.dsteps = pathway.delay_steps(self.dt)
        self.D = int(self.dsteps.max()) + 1
        lay = self.lay
        # constant tables of the kernel (see kernel.step_kernel)
        self._mus = np.ascontiguousarray(np.stack([self.mp.fmax, self.mp.lopt, self.mp.lslack, self.width]))
        self._net = np.ascontiguousarray(np.stack([pathway.TARGET_INDEX, pathway.SOURCE_INDEX, pathway.KL_INDEX,
                                                    pathway.KF_INDEX]))
        self._lim_idx = np.ascontiguousarray(np.stack([lay.limit_qpos, lay.limit_dof]))
        if len(lay.segment_body) != kernel.N_SEG:
            raise RuntimeError("kernel.N_SEG must equal len(model.SEGMENTS)")
        self._idx = np.concatenate([[lay.root_body], lay.grf_adr, lay.segment_body, lay.qpos_adr]).astype(np.int64)
        # Hunt-Crossley tables. The kernel has one signature, so MuJoCo's contact gets zero arrays of the
        # same shapes instead of bound outputs (each bound output is copied out after every step).
        m = self.model
        self.contact = contact_params(m)
        self._ctab = np.append(self.contact.table(), self.contact.radius)
        self._chain, self._hinge = sphere_chains(m)
        self._m_csr = csr_table(m)
        shapes = {"geom_xpos": (m.ngeom, 3), "xanchor": (m.njnt, 3), "xaxis": (m.njnt, 3), "qLD": (m.nC,),
                  "qLDiagInv": (m.nv,), "qacc": (m.nv,)}
        out = {k: b.bind(k) if physics.contact == "hunt_crossley" else np.zeros((nsim, *v)) for k, v in shapes.items()}
        self.geom_xpos, self.xanchor, self.xaxis = out["geom_xpos"], out["xanchor"], out["xaxis"]
        self.qLD, self.qLDiagInv, self.qacc = out["qLD"], out["qLDiagInv"], out["qacc"]
        self.cforce = np.zeros((nsim, len(lay.sphere_geom), 2))
        self.qfrc_contact = np.zeros((nsim, m.nv))
        self._work = work_array(m.nv)

        self._kin = mujoco.MjData(self.model)  # scratch of ground_corrected
        self._allocated = False

    # --- setup ---------------------------------------------------------------------------------
    def reset(self, params, coords, velocities, *, t_end: float, effort_window: tuple[float, float] | None = None,
              record_dt: float | None = DEFAULT_RECORD_DT) -> None:
        """Start every simulation from its initial state (COORDS order, rad/m and rad/s, m/s).

        params (N, 71) or (71,); coords/velocities (N, 9) or (9,); t_end: simulated time (s);
        effort_window: [t0, t1) of the effort integral (default objective.effort_window(t_end));
        record_dt: sample interval of the record (s) or None for no record (optimisation).
        """
        n = self.nsim
        P = np.ascontiguousarray(np.broadcast_to(np.asarray(params, float), (n, pathway.N_PARAMS)))
        pathway.validate_rows(P)
        C = np.broadcast_to(np.asarray(coords, float), (n, 9))
        V = np.broadcast_to(np.asarray(velocities, float), (n, 9))
        if not (np.all(np.isfinite(C)) and np.all(np.isfinite(V))):
            raise ValueError("initial state: coordinates and velocities must be finite")
        if not (0 < t_end <= 3600):
            raise ValueError(f"t_end = {t_end} out of range (0, 3600] s")
        self.params = P
        self.t_end = float(t_end)
        self.effort_window = effort_window or effort_window_of(t_end)
        b = self.batch
        b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        for i in range(n):
            self.qpos[i] = ground_corrected(self.model, coords_to_qpos(self.model, C[i], self.lay), data=self._kin)
        self.qvel[:] = 0.0
        self.qvel[:, self.lay.dof_adr] = V
        self.ctrl[:] = 0.0
        self.qfrc[:] = 0.0
        self.time[:] = 0.0
        b.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)

        shape = (n, N_MUSCLES)
        self.L, self.act = np.zeros(shape), np.full(shape, 0.01)
        self.vel = np.zeros(shape)  # normalised fibre velocity (Newton's starting guess)
        self.force, self.u = np.zeros(shape), np.zeros(shape)
        self.histL = np.zeros((n, self.D, N_MUSCLES))
        self.histF = np.zeros((n, self.D, N_MUSCLES))
        self.status = np.zeros(n, np.int64)
        self.kstep = np.zeros(n, np.int64)
        self.t_sim = np.zeros(n)
        self.effort = np.zeros(n)
        self.touch = np.full((n, 2), -1, np.int64)
        self.scuffs = np.zeros(n, np.int64)
        self.seg_ids = np.ascontiguousarray(self.lay.segment_body)
        self.seg_x0 = self.xipos[:, self.seg_ids, 0].copy()
        self.seg_x_end = self.seg_x0.copy()
        self.cforce[:] = 0.0
        self.qfrc_contact[:] = 0.0
        self._initial_activation()

        nsteps = int(round(self.t_end / self.dt))
        if record_dt:
            self.rec_every = max(1, int(round(record_dt / self.dt)))
            R = nsteps // self.rec_every + 1
        else:
            self.rec_every, R = 0, 0
        self.rec_i = np.zeros(n, np.int64)
        self.rec = np.zeros((n, R, kernel.REC_WIDTH))
        self._times = np.array([self.dt, self.t_end, self.effort_window[0], self.effort_window[1], FALL_HEIGHT,
                                SCUFF_MAX, SCUFF_FROM])
        self.messages: list[str] = []
        self._kernel(True)

    def _tendon_force(self, L: np.ndarray) -> np.ndarray:
        lt = self.lmt - np.sqrt(np.maximum(L * L - self.width ** 2, 0.0))
        return self.mp.fmax * curves_tendon((lt - self.mp.lslack) / self.mp.lslack)

    def _initial_activation(self) -> None:
        """Muscle state at t = 0: fibres in static equilibrium at the start's activations.

        'relaxed': every muscle at the minimum activation 0.01. 'controller' (SCONE's
        initialize_activations_from_controller): fibres equilibrated at 0.05, the controller's output
        from those fibres (delay lines filled with them) becomes the activations (blended with 0.01 by
        physics.start_mix), fibres equilibrated again.
        """
        lmt = np.ascontiguousarray(self.lmt)
        mp = self.mp
        if self.physics.start == "controller":
            self.act[:] = INITIAL_EQUILIBRATION_ACTIVATION
            equilibrate_batch(lmt, self.act, mp.fmax, mp.lopt, mp.lslack, self.width, self.L)
            self.force[:] = self._tendon_force(self.L)
            self.histL[:] = (self.L / mp.lopt)[:, None, :]
            self.histF[:] = (self.force / mp.fmax)[:, None, :]
            tgt, src, kl, kf = self._net
            for i in range(self.nsim):
                kernel.excite(self.params[i], self.histL[i], self.histF[i], pathway.C_INDEX, kl, kf, tgt, src,
                              self.dsteps, self.D, 0, self.u[i])
            self.act[:] = A_MIN + self.physics.start_mix * (np.clip(self.u, A_MIN, 1.0) - A_MIN)
            self.u[:] = 0.0
        else:
            self.act[:] = A_MIN
        equilibrate_batch(lmt, self.act, mp.fmax, mp.lopt, mp.lslack, self.width, self.L)
        self.force[:] = self._tendon_force(self.L)

    # --- stepping ------------------------------------------------------------------------------
    def _kernel(self, first: bool) -> int:
        return kernel.step_kernel(
            first, self.status, self.kstep, self.t_sim, self.effort, self._times, self.time,
            self.lmt, self.com, self.qpos, self.qvel, self.ctrl, self.qfrc, self.xipos, self.sens, self.seg_x_end,
            self.L, self.vel, self.act, self.force, self.u, self._mus, self.params, self.histL, self.histF,
            self._net, pathway.C_INDEX, self.dsteps, self._lim_idx, self.lay.limit_table, self._idx,
            self.rec_every, self.rec_i, self.rec,
            self._modes, self.geom_xpos, self.xanchor, self.xaxis, self.qacc, self.qLD, self.qLDiagInv, self.lay.sphere_geom, self._chain,
            self._hinge, self._m_csr, self._ctab, self.cforce, self.qfrc_contact, self._work, self.touch, self.scuffs)

    def step(self, nstep: int = 1) -> int:
        """Advance every running simulation by up to nstep steps; returns how many still run."""
        running = int(np.count_nonzero(self.status == kernel.RUNNING))
        vel = mujoco.mjtStage.mjSTAGE_VEL
        ids = None
        for _ in range(nstep):
            if running == 0:
                break
            if running < self.nsim and (ids is None or ids.size != running):
                ids = np.flatnonzero(self.status == kernel.RUNNING)
            try:
                self.batch.step(ids, stage=vel)
            except mjbatch.SimulationError as err:
                for i in err.ids:
                    self.status[i] = kernel.DIVERGED
                    self.t_sim[i] = self.kstep[i] * self.dt
                    self.seg_x_end[i] = np.nan_to_num(self.xipos[i, self.seg_ids, 0])
                    self.messages.append(f"simulation {i}: {self.batch.error(int(i))}")
            running = self._kernel(False)
        return running

    def run(self, progress=None, chunk: int = 500) -> BatchResult:
        """Step until every simulation has ended; progress(fraction) is called every `chunk` steps."""
        total = max(1, int(round(self.t_end / self.dt)))
        while self.step(chunk):
            if progress is not None:
                progress(min(1.0, float(self.kstep.max()) / total))
        if progress is not None:
            progress(1.0)
        return self.result()

    # --- results -------------------------------------------------------------------------------
    def distances(self) -> np.ndarray:
        """The objective's d (m) of every simulation (objective.distance is vectorised over them)."""
        return np.atleast_1d(distance(self.seg_x0, self.seg_x_end))

    def result(self) -> BatchResult:
        return BatchResult(self.status.copy(), self.t_sim.copy(), self.distances(), self.effort.copy(),
                           list(self.messages), self.scuffs.copy())

    def rollout(self, i: int = 0) -> Rollout:
        """The record and outcome of simulation i."""
        r = int(self.rec_i[i])
        rec_t = np.arange(r) * self.rec_every * self.dt

        def col(start: int, width: int) -> np.ndarray:
            return self.rec[i, :r, start:start + width].copy()

        d = distance(self.seg_x0[i], self.seg_x_end[i])
        return Rollout(
            time=rec_t, coords=col(kernel.REC_Q, 9), velocities=col(kernel.REC_QD, 9),
            com=col(kernel.REC_COM, 2), grf=col(kernel.REC_GRF, 4).reshape(r, 2, 2),
            excitation=col(kernel.REC_U, N_MUSCLES), activation=col(kernel.REC_A, N_MUSCLES),
            fiber_length=col(kernel.REC_L, N_MUSCLES), force=col(kernel.REC_F, N_MUSCLES),
            mtu_length=col(kernel.REC_LMT, N_MUSCLES),
            status=kernel.STATUS_NAMES[int(self.status[i])], t_sim=float(self.t_sim[i]) if self.status[i] else float(self.kstep[i] * self.dt),
            distance=float(d), effort=float(self.effort[i]), body_weight=self.lay.body_weight, timestep=self.dt,
            physics=self.physics)


def simulate(params, coords, velocities, t_end: float, *, timestep: float = DEFAULT_TIMESTEP,
             record_dt: float | None = DEFAULT_RECORD_DT, effort_window=None, physics: Physics = LEGACY) -> Rollout:
    """Run one simulation to the end (t_end or a fall) on `physics` and return its record."""
    sim = BatchSimulator(1, timestep=timestep, nthread=1, physics=physics)
    sim.reset(params, coords, velocities, t_end=t_end, effort_window=effort_window, record_dt=record_dt)
    sim.run()
    return sim.rollout(0)


__all__ = ["BatchSimulator", "BatchResult", "Rollout", "simulate", "DEFAULT_TIMESTEP"]
