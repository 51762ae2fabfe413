"""Compiled per-step work for a batch of simulations: reflex controller, muscles, joint limits, termination.

One call per physics step does, for every running simulation, after MuJoCo advanced it to step k:
activation and backward-Euler fibre update at k, sensory signals into the delay lines, the delayed
reflex excitation for k, the actuator forces and joint-limit torques for the next MuJoCo step,
the effort integral, fall and divergence checks, and (optionally) a decimated record.
"""
from __future__ import annotations

from numba import njit

from .contact import implicit_forces
from .limit import past_limit
from .muscle import activation_update, fiber_step

# Simulation status codes.
RUNNING, DONE, FELL, DIVERGED = 0, 1, 2, 3
STATUS_NAMES = {RUNNING: "running", DONE: "done", FELL: "fell", DIVERGED: "diverged"}

# Column layout of the decimated record (one float array per simulation: (R, REC_WIDTH)).
REC_Q, REC_QD, REC_COM, REC_U, REC_A, REC_L, REC_F, REC_LMT, REC_GRF = 0, 9, 18, 20, 38, 56, 74, 92, 110
REC_WIDTH = 114  # coords 9, velocities 9, COM x/y, excitation, activation, L/l_opt, F/F_max, l_mt (18 each), GRF r/l x/y

N_SEG = 8  # segments whose COM x enters the objective's distance (model.SEGMENTS)

# Contact codes of the kernel (reflexcore.physics names).
CONTACT_MUJOCO, CONTACT_HUNT_CROSSLEY = 0, 1
CONTACT_CODES = {"mujoco": CONTACT_MUJOCO, "hunt_crossley": CONTACT_HUNT_CROSSLEY}
LIMIT_CODES = {"explicit": 0, "implicit": 1}  # joint limits applied explicitly, or solved with the contact

# Divergence guards: a state beyond these is not a gait but a numerical blow-up.
MAX_QVEL = 200.0   # rad/s or m/s
MAX_ABS_X = 1e3    # m


@njit(cache=True)
def excite(params, histL, histF, c_idx, kl_idx, kf_idx, tgt, src, dsteps, D, k, u_out):
    """Reflex excitation u (18,) of one simulation at step k from its delay lines.

    u_i = clip(c_i + sum_j kL_ij (L_j(t - d_i)/l_opt - 0.5) + kF_ij F_j(t - d_i)/F_max, 0, 1) per leg;
    delays d_i are whole steps of the target muscle i; lines hold the last D steps.
    """
    n_leg = 9
    for leg in range(2):
        off = leg * n_leg
        for t in range(n_leg):
            u_out[off + t] = params[c_idx[t]]
        for p in range(tgt.shape[0]):
            t = tgt[p]
            s = src[p]
            slot = (k - dsteps[t]) % D
            u_out[off + t] += params[kl_idx[p]] * (histL[slot, off + s] - 0.5) + params[kf_idx[p]] * histF[slot, off + s]
        for t in range(n_leg):
            x = u_out[off + t]
            u_out[off + t] = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@njit(cache=True)
def limit_torques(qpos, qvel, lim_q, lim_v, lim_tab, qfrc):
    """One-sided spring-damper torques (Nm) of the joint limits, added to qfrc (nv,)."""
    for j in range(lim_q.shape[0]):
        q = qpos[lim_q[j]]
        qd = qvel[lim_v[j]]
        d = past_limit(q, lim_tab[j, 0], lim_tab[j, 1])
        if d != 0.0:
            qfrc[lim_v[j]] += -lim_tab[j, 2] * d - lim_tab[j, 3] * qd


@njit(cache=True, nogil=True)
def step_kernel(first, status, kstep, t_sim, effort, times, clock,
                lmt, com, qpos, qvel, ctrl, qfrc, xipos, sens, seg_x_end,
                L, vel, act, force, u, mus, params, histL, histF, net, c_idx, dsteps,
                lim_idx, lim_tab, idx, rec_every, rec_i, rec,
                modes, geom_xpos, xanchor, xaxis, qacc, qLD, qLDiagInv, sphere_geom, chain, dof_hinge, m_csr, ctab, cforce,
                qfrc_contact, work, touch, scuffs):
    """Advance muscles/controller of every running simulation by one step, one simulation after the other.

    Releases the GIL, so that shards of a population can run on their own threads (reflexcore.evaluate).

    first=True: initialise at k=0 (no muscle integration; fills the delay lines with the initial signals).
    times: (dt, t_end, effort window start, end, fall height); clock: MuJoCo's time per simulation (s);
    mus: (4, 18) fmax, lopt, lslack, width; net: (4, 31) pathway target, source, kL and kF param index;
    lim_idx: (2, n_limits) qpos and dof address; idx: root body, GRF sensor addresses r/l, the segment
    bodies, then the qpos address of each COORD. Returns the number of simulations still running.
    modes: (contact code, activation code, limits code: 1 solves the joint limits with the Hunt-Crossley
    contact). Hunt-Crossley contact (reflexcore.contact.implicit_forces) reads geom_xpos, xanchor, xaxis and MuJoCo's factor of the mass matrix (qLD, qLDiagInv) of each simulation; sphere_geom, chain and
    dof_hinge index the spheres and their dofs, m_csr (3, ...) MuJoCo's M_rowadr, M_rownnz, M_colind
    (padded), ctab the six constants then the radius; cforce (N, 4, 2) receives each sphere's (x, z) force,
    qfrc_contact (N, nv) the contact's generalised force (kept for the next step), qacc MuJoCo's last qacc.
    touch (N, 2): the step each foot's current ground contact began (-1 in the air); scuffs (N,) counts the
    contacts shorter than times[5] s that began at or after times[6] s (a swing foot brushing the ground).
    """
    dt, t_end, eff_t0, eff_t1, fall_h = times[0], times[1], times[2], times[3], times[4]
    scuff_max, scuff_from = times[5], times[6]
    fmax, lopt, lslack, width = mus[0], mus[1], mus[2], mus[3]
    tgt, src, kl_idx, kf_idx = net[0], net[1], net[2], net[3]
    lim_q, lim_v = lim_idx[0], lim_idx[1]
    root, grf_adr, seg_ids, rec_ix = idx[0], idx[1:3], idx[3:3 + N_SEG], idx[3 + N_SEG:]
    nm = L.shape[1]
    D = histL.shape[1]
    contact_mode, act_mode = modes[0], modes[1]
    implicit_limits = modes[2] == 1 and contact_mode == CONTACT_HUNT_CROSSLEY
    nv = qvel.shape[1]
    radius = ctab[6]
    running = 0
    for i in range(status.shape[0]):
        if status[i] != RUNNING:
            continue
        if not first:
            kstep[i] += 1
            for m in range(nm):
                act[i, m] = activation_update(act[i, m], u[i, m], dt, act_mode)
                Ln, vn, F = fiber_step(L[i, m], lmt[i, m], act[i, m], fmax[m], lopt[m], lslack[m], width[m], dt, vel[i, m])
                L[i, m] = Ln
                vel[i, m] = vn
                force[i, m] = F
        k = kstep[i]
        t = k * dt
        # termination checks on the state at step k; MuJoCo resets an unstable simulation (clock jumps back)
        bad = (not first) and clock[i] < (k - 0.5) * dt
        for j in range(qvel.shape[1]):
            if not (abs(qvel[i, j]) < MAX_QVEL):
                bad = True
        for j in range(qpos.shape[1]):
            if not (abs(qpos[i, j]) < MAX_ABS_X):
                bad = True
        for m in range(nm):
            if not (force[i, m] == force[i, m]) or not (L[i, m] == L[i, m]):
                bad = True
        if bad:
            status[i] = DIVERGED
            t_sim[i] = t
            for b in range(seg_ids.shape[0]):
                x = xipos[i, seg_ids[b], 0]
                seg_x_end[i, b] = x if x == x else 0.0
            continue
        if com[i, root, 2] < fall_h:
            status[i] = FELL
            t_sim[i] = t
            for b in range(seg_ids.shape[0]):
                seg_x_end[i, b] = xipos[i, seg_ids[b], 0]
            continue
        # generalised forces for the next physics step: contact first (its GRF enters the record)
        for j in range(nv):
            qfrc[i, j] = 0.0
        if contact_mode == CONTACT_HUNT_CROSSLEY:
            implicit_forces(geom_xpos[i], xanchor[i], xaxis[i], qvel[i], qacc[i], qLD[i], qLDiagInv[i], sphere_geom, chain,
                            dof_hinge, m_csr[0], m_csr[1], m_csr[2], radius, ctab, dt, 0 if first else 1,
                            qfrc_contact[i], qfrc[i], cforce[i], work, qpos[i], lim_q, lim_v, lim_tab,
                            1 if implicit_limits else 0)
        # foot contacts at k: a contact that ends within scuff_max of its start is a scuff
        for leg in range(2):
            if contact_mode == CONTACT_HUNT_CROSSLEY:
                fz = cforce[i, 2 * leg, 1] + cforce[i, 2 * leg + 1, 1]
            else:
                fz = -sens[i, grf_adr[leg] + 2]
            if fz > 0.0:
                if touch[i, leg] < 0:
                    touch[i, leg] = k
            elif touch[i, leg] >= 0:
                if (k - touch[i, leg]) * dt < scuff_max and touch[i, leg] * dt >= scuff_from:
                    scuffs[i] += 1
                touch[i, leg] = -1
        # sensory signals at k into the delay lines
        slot = k % D
        for m in range(nm):
            histL[i, slot, m] = L[i, m] / lopt[m]
            histF[i, slot, m] = force[i, m] / fmax[m]
        if first:
            for s in range(D):
                for m in range(nm):
                    histL[i, s, m] = histL[i, slot, m]
                    histF[i, s, m] = histF[i, slot, m]
        excite(params[i], histL[i], histF[i], c_idx, kl_idx, kf_idx, tgt, src, dsteps, D, k, u[i])
        if t >= eff_t0 and t < eff_t1:
            e = 0.0
            for m in range(nm):
                e += act[i, m] * act[i, m] * act[i, m]
            effort[i] += e * dt
        if rec_every > 0 and k % rec_every == 0:
            r = rec_i[i]
            if r < rec.shape[1]:
                row = rec[i, r]
                for j in range(rec_ix.shape[0]):
                    row[REC_Q + j] = qpos[i, rec_ix[j]]
                    row[REC_QD + j] = qvel[i, rec_ix[j]]
                row[REC_COM] = com[i, root, 0]
                row[REC_COM + 1] = com[i, root, 2]
                for m in range(nm):
                    row[REC_U + m] = u[i, m]
                    row[REC_A + m] = act[i, m]
                    row[REC_L + m] = L[i, m] / lopt[m]
                    row[REC_F + m] = force[i, m] / fmax[m]
                    row[REC_LMT + m] = lmt[i, m]
                for leg in range(2):
                    if contact_mode == CONTACT_HUNT_CROSSLEY:  # spheres heel, toe of the right, then the left foot
                        row[REC_GRF + 2 * leg] = cforce[i, 2 * leg, 0] + cforce[i, 2 * leg + 1, 0]
                        row[REC_GRF + 2 * leg + 1] = cforce[i, 2 * leg, 1] + cforce[i, 2 * leg + 1, 1]
                    else:
                        # contact sensor (netforce, world frame) is the force on the floor: negate for the GRF
                        row[REC_GRF + 2 * leg] = -sens[i, grf_adr[leg]]
                        row[REC_GRF + 2 * leg + 1] = -sens[i, grf_adr[leg] + 2]
                rec_i[i] = r + 1
        if t + 0.5 * dt >= t_end:
            status[i] = DONE
            t_sim[i] = t
            for b in range(seg_ids.shape[0]):
                seg_x_end[i, b] = xipos[i, seg_ids[b], 0]
            continue
        # actuator forces and limit torques (added to the contact's) for the next physics step
        for m in range(nm):
            ctrl[i, m] = -force[i, m]
        if not implicit_limits:
            limit_torques(qpos[i], qvel[i], lim_q, lim_v, lim_tab, qfrc[i])
        running += 1
    return running
