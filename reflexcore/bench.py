"""Speed benchmark of the simulator (`reflexgait bench`): bare MuJoCo floor vs full muscles+controller.

All numbers come from one run on the same machine, so ratios are meaningful even on a noisy host.
Each timing repeats a fixed window of steps from the preset's initial state and keeps the fastest.
"""
from __future__ import annotations

import dataclasses
import time

import mujoco
import numpy as np

from .physics import LEGACY, PAPER, Physics
from .preset import Preset, load_preset
from .simulator import DEFAULT_TIMESTEP, BatchSimulator, default_threads

BENCH_PRESET = "walk_fwd_mujoco"  # whose parameters and start every contact runs: docs/benchmarks.md's numbers


def _perturbed(params: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """n copies of params with small in-bound perturbations (distinct but similar simulations)."""
    from . import pathway
    rng = np.random.default_rng(seed)
    P = params[None, :] + 0.01 * rng.standard_normal((n, params.size))
    return pathway.clip_vector(P)


def bare_us_per_step(preset: Preset, timestep: float, steps: int, repeats: int) -> float:
    """The floor (us/step): one MjData stepped by mj_step replaying the actuator forces, limit torques
    (and Hunt-Crossley forces) that the full simulation computed, so MuJoCo visits the same states
    with our work off (and its collision off on the Hunt-Crossley contact)."""
    sim = BatchSimulator(1, timestep=timestep, nthread=1, physics=preset.physics)
    sim.reset(preset.params, preset.qpos_si(), preset.qvel_si(), t_end=steps * timestep * 2, record_dt=None)
    model = sim.model
    start = sim.batch.get_data(0)
    qpos0, qvel0 = start.qpos.copy(), start.qvel.copy()
    ctrl, qfrc = [], []
    for _ in range(steps):
        ctrl.append(sim.ctrl[0].copy())
        qfrc.append(sim.qfrc[0].copy())
        if not sim.step(1):
            break
    best = np.inf
    for _ in range(repeats):
        d = mujoco.MjData(model)
        d.qpos[:], d.qvel[:] = qpos0, qvel0
        mujoco.mj_forward(model, d)
        t0 = time.perf_counter()
        for c, f in zip(ctrl, qfrc):
            d.ctrl[:] = c
            d.qfrc_applied[:] = f
            mujoco.mj_step(model, d)
        best = min(best, (time.perf_counter() - t0) / len(ctrl) * 1e6)
    return best


def tendon_us_per_step(preset: Preset, timestep: float, calls: int = 2000, repeats: int = 5) -> float:
    """MuJoCo's spatial-tendon stage alone (mj_tendon: 18 muscle paths, their wrapping and Jacobians),
    us per call at the preset's initial pose: the part of the bare step no contact model changes."""
    sim = BatchSimulator(1, timestep=timestep, nthread=1, physics=preset.physics)
    sim.reset(preset.params, preset.qpos_si(), preset.qvel_si(), t_end=timestep * 2, record_dt=None)
    model, d = sim.model, sim.batch.get_data(0)
    mujoco.mj_forward(model, d)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            mujoco.mj_tendon(model, d)
        best = min(best, (time.perf_counter() - t0) / calls * 1e6)
    return best


def full_us_per_step(preset: Preset, timestep: float, steps: int, repeats: int) -> float:
    """Wall time (us) per step of one simulation with muscles and controller on."""
    sim = BatchSimulator(1, timestep=timestep, nthread=1, physics=preset.physics)
    best = np.inf
    for _ in range(repeats):
        sim.reset(preset.params, preset.qpos_si(), preset.qvel_si(), t_end=steps * timestep, record_dt=None)
        t0 = time.perf_counter()
        sim.run()
        best = min(best, (time.perf_counter() - t0) / max(1, sim.kstep[0]) * 1e6)
    return best


def _batch_once(P, preset: Preset, timestep: float, steps: int, threads: int) -> float:
    """Wall time (us) per simulation-step of one population run as shards on `threads` threads."""
    from .evaluate import run_population
    from .objective import effort_window
    t_end = steps * timestep
    t0 = time.perf_counter()
    res, *_ = run_population(P, preset.qpos_si(), preset.qvel_si(), t_end=t_end, effort_window=effort_window(t_end),
                            timestep=timestep, nthread=threads, physics=preset.physics)
    wall = time.perf_counter() - t0
    return wall / float(np.sum(np.round(res.t_sim / timestep))) * 1e6


def interleaved_batch_us(presets: dict[str, Preset], P, timestep: float, steps: int, repeats: int,
                         threads: int) -> dict[str, float]:
    """Fastest us per simulation-step of each preset's population, the presets taking turns in every
    repeat, so that a slow spell of a shared machine costs all of them alike and their ratio holds."""
    for pr in presets.values():  # warm up: compile, build the shard simulators
        _batch_once(P, pr, timestep, 10, threads)
    best = dict.fromkeys(presets, np.inf)
    for _ in range(repeats):
        for name, pr in presets.items():
            best[name] = min(best[name], _batch_once(P, pr, timestep, steps, threads))
    return best


def run_bench(preset: str | Preset = BENCH_PRESET, *, timestep: float = DEFAULT_TIMESTEP, batch_size: int = 64,
              threads: int | None = None, steps: int = 400, repeats: int = 5, generation: bool = True,
              contacts=("mujoco", "hunt_crossley"), progress=None) -> dict:
    """Measure and return the benchmark dictionary (see README, 'Benchmark'): one block per contact.

    The preset's parameters and initial state run on each contact (mujoco: the old physics, mujoco +
    OpenSim activation + relaxed start; hunt_crossley: the paper's), one after the other in this call,
    so their ratios are comparable; `ratios` gives hunt_crossley against mujoco."""
    preset = load_preset(preset) if isinstance(preset, str) else preset
    out = {"preset": preset.name, "timestep": timestep, "contacts": {}}
    physics = {}
    for name in contacts:
        physics[name] = {"mujoco": LEGACY, "hunt_crossley": PAPER}.get(name)
        if physics[name] is None:
            raise ValueError(f"contact = {name!r} unknown: one of mujoco, hunt_crossley")
    presets = {name: dataclasses.replace(preset, physics=ph) for name, ph in physics.items()}
    nthread = min(threads or default_threads(), batch_size)
    if progress:
        progress(f"batch of {batch_size} on {nthread} threads, {' and '.join(presets)} taking turns")
    batch = interleaved_batch_us(presets, _perturbed(preset.params, batch_size), timestep, steps, repeats, nthread)
    for name, pr in presets.items():
        out["contacts"][name] = bench_physics(pr, timestep=timestep, batch_size=batch_size, threads=threads,
                                              steps=steps, repeats=repeats, generation=generation, progress=progress,
                                              batch_us=batch[name])
    c = out["contacts"]
    if "mujoco" in c and "hunt_crossley" in c:
        m, h = c["mujoco"], c["hunt_crossley"]
        out["ratios"] = {
            "bare_step_hunt_crossley_to_mujoco": round(h["bare_us_per_step"] / m["bare_us_per_step"], 3),
            "full_step_hunt_crossley_to_mujoco": round(h["full_us_per_step"] / m["full_us_per_step"], 3),
            "batch_rate_per_core_hunt_crossley_to_mujoco": round(m["batch_core_us_per_sim_step"]
                                                                 / h["batch_core_us_per_sim_step"], 3),
        }
    return out


def bench_physics(preset: Preset, *, timestep: float, batch_size: int, threads: int | None, steps: int,
                  repeats: int, generation: bool, batch_us: float, progress=None) -> dict:
    """The benchmark of one physics (the preset's): bare step, full step, a generation, and the batch
    rate batch_us (us per simulation-step) measured by interleaved_batch_us."""
    threads = threads or default_threads()
    say = progress or (lambda msg: None)
    tag = preset.physics.contact
    # warm up the compiled kernels
    BatchSimulator(1, timestep=timestep, nthread=1, physics=preset.physics).reset(
        preset.params, preset.qpos_si(), preset.qvel_si(), t_end=0.01, record_dt=None)
    say(f"{tag}: bare MuJoCo step")
    bare = bare_us_per_step(preset, timestep, steps, repeats)
    tendon = tendon_us_per_step(preset, timestep)
    say(f"{tag}: one simulation, muscles on")
    full = full_us_per_step(preset, timestep, steps, repeats)
    threads = min(threads, batch_size)
    core_us = batch_us * threads
    out = {
        "physics": preset.physics.to_dict(),
        "steps_per_timing": steps,
        "bare_us_per_step": round(bare, 3),
        "full_us_per_step": round(full, 3),
        "tendon_us_per_step": round(tendon, 3),
        "tendon_share_of_bare": round(tendon / bare, 3),
        "batch_size": batch_size,
        "batch_threads": threads,
        "batch_us_per_sim_step": round(batch_us, 3),
        "batch_core_us_per_sim_step": round(core_us, 3),
        "core_time_ratio_to_bare": round(core_us / bare, 3),
        "realtime_factor_per_core": round(timestep / (core_us * 1e-6), 2),
    }
    if generation:
        say(f"{tag}: one CMA-ES generation (popsize 16, 10 s simulations)")
        out.update(generation_bench(preset, timestep=timestep, threads=threads))
    return out


def generation_bench(preset: Preset, *, timestep: float, threads: int, popsize: int = 16, duration: float = 10.0) -> dict:
    """Wall time of one generation: popsize simulations of `duration` s evaluated as one batch."""
    from .evaluate import evaluate_batch
    P = _perturbed(preset.params, popsize, seed=1)
    t0 = time.perf_counter()
    res = evaluate_batch(P, preset, duration=duration, timestep=timestep, nthread=threads)
    wall = time.perf_counter() - t0
    simulated = float(np.sum(res.t_sim))
    return {
        "generation_popsize": popsize,
        "generation_duration_s": duration,
        "generation_wall_s": round(wall, 3),
        "generation_evals_per_s": round(popsize / wall, 2),
        "generation_simulated_s": round(simulated, 2),
        "generation_falls": int(np.count_nonzero(res.fell)),
    }
