"""Checkpoints: the run state as JSON, written atomically after every generation, checked against the
run that resumes it; the CMA-ES state is rebuilt from the told costs (`restore_es`)."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from pathlib import Path

import cma
import mujoco
import numpy as np

from ..atomic import atomic_write
from ..pathway import LOWER, N_PARAMS, UPPER
from ..preset import Preset, objective_for
from .settings import CheckpointError, OptimizeSettings, _is_int, _is_real

CHECKPOINT_FORMAT = "reflexgait-optimize-checkpoint"
CHECKPOINT_VERSION = 2  # 2: JSON with the told costs (1 was a pickle, never read)


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def fingerprint(preset: Preset, settings: OptimizeSettings) -> dict:
    """What a checkpoint must share with a run to be resumed by it (besides seed, sigma, popsize)."""
    obj = objective_for(preset, settings.duration)
    init = repr((sorted(preset.init_positions.items()), sorted(preset.init_velocities.items())))
    return {
        "preset": preset.name,
        "params": _sha(np.ascontiguousarray(preset.params, dtype=float).tobytes()),
        "init": _sha(init.encode()),
        "duration": None if settings.duration is None else float(settings.duration),
        "timestep": float(settings.timestep),
        "objective": {k: float(v) for k, v in obj.to_dict().items()},
        "physics": preset.physics.to_dict(),
        # only when set, so checkpoints written before the field existed still match
        **({} if settings.late_from is None else {"late_from": float(settings.late_from)}),
    }


_FP_WORDS = {"preset": "preset name", "params": "preset parameters (starting mean)",
             "init": "preset initial state", "objective": "objective", "timestep": "timestep (s)",
             "duration": "duration (s)", "late_from": "late_from (s)",
             "physics": "physics (contact, activation, start)"}


def _cma_identity(settings: OptimizeSettings) -> dict:
    return {"seed": int(settings.seed), "sigma": float(settings.sigma), "popsize": settings.resolved_popsize}


def _short(v, n: int = 60) -> str:
    """repr(v) (a string as itself), cut to n characters: messages about a file's contents stay one
    short line."""
    r = v if isinstance(v, str) and v.isprintable() else repr(v)
    return r if len(r) <= n else r[:n - 3] + "..."


def check_checkpoint(state: dict, preset: Preset, settings: OptimizeSettings, path="checkpoint") -> None:
    """CheckpointError naming the first difference between `state` and this preset/settings.

    Must match: preset name, params, initial state, objective (t_max = duration), timestep, duration,
    late_from, seed, sigma, popsize, and the MuJoCo build it was written under. May differ: generations, wall_time,
    min_progress, window, workers, scheduler."""
    fp = fingerprint(preset, settings)
    for k in [*fp, *(k for k in state["fingerprint"] if k not in fp)]:
        if state["fingerprint"].get(k) != fp.get(k):
            raise CheckpointError(f"{path}: checkpoint does not match this run: {_FP_WORDS.get(k, _short(k))} "
                                  f"differs (checkpoint {_short(state['fingerprint'].get(k), 90)}, this run {_short(fp.get(k), 90)})")
    built = state["versions"].get("mujoco")
    if built != mujoco.__version__:
        raise CheckpointError(f"{path}: checkpoint was written under MuJoCo {_short(built)}, this is MuJoCo "
                              f"{mujoco.__version__}: the same parameters give other trajectories, so resuming "
                              f"would splice two searches (install mujoco=={_short(built)}, or start afresh)")
    built = state["versions"].get("cma")
    if built != cma.__version__:
        raise CheckpointError(f"{path}: checkpoint was written with cma {_short(built)}, this is cma "
                              f"{cma.__version__}: its CMA-ES state is rebuilt by replaying the run, which needs "
                              f"the same cma (install cma=={_short(built)}, or start afresh)")
    ident = _cma_identity(settings)
    for k, v in ident.items():
        if state["cma"].get(k) != v:
            raise CheckpointError(f"{path}: checkpoint was made with {k} {state['cma'].get(k)!r:.60}, this run has "
                                  f"{k} {v!r} (seed, sigma and popsize must match to resume)")


def _remove_stale_temps(path) -> None:
    """Delete temp files a killed writer of `path` left behind (one run per checkpoint at a time)."""
    p = Path(path)
    for t in p.parent.glob(f".{p.name}.*.tmp"):
        try:
            t.unlink()
        except OSError:
            pass


_STATE_KEYS = ("format", "version", "fingerprint", "cma", "settings", "generation", "evaluations", "wall_s",
               "best_params", "best_cost", "history", "costs", "stop_reason", "versions")
_HISTORY_KEYS = ("generation", "best", "gen_best", "median", "sigma", "evals", "wall_s")
MAX_CHECKPOINT_BYTES = 1 << 30  # 1 GiB: ~40 million generations of 16 costs; anything larger is not ours


def save_checkpoint(path: str | os.PathLike, state: dict) -> None:
    """Write the run state atomically as JSON (nothing in it can run code when read).

    Keys: format, version, fingerprint, cma (seed, sigma, popsize), settings, generation, evaluations,
    wall_s, best_params (71 floats or None), best_cost, history (one row per generation), costs (the J
    told to CMA-ES per generation, popsize floats each: the CMA-ES state is rebuilt from them, see
    `restore_es`), stop_reason, versions (cma, numpy, mujoco). Floats are written by repr, so they
    read back bit for bit."""
    doc = {k: state[k] for k in _STATE_KEYS}
    bp = doc["best_params"]
    doc["best_params"] = None if bp is None else [float(x) for x in bp]
    doc["costs"] = [[float(c) for c in row] for row in doc["costs"]]
    atomic_write(path, json.dumps(doc, separators=(",", ":")).encode())


def _bad(path, what: str) -> CheckpointError:
    return CheckpointError(f"{path}: corrupt checkpoint ({what})")


def _check_types(path, state: dict) -> None:
    """CheckpointError unless every field of a loaded checkpoint has the type and shape it must have."""
    def real(v, inf_ok=False):
        return _is_real(v) or (inf_ok and isinstance(v, float) and v == math.inf)
    for k in ("fingerprint", "cma", "settings", "versions"):
        if not isinstance(state[k], dict):
            raise _bad(path, f"{k} is not a table")
    for k in ("generation", "evaluations"):
        if not _is_int(state[k]) or state[k] < 0:
            raise _bad(path, f"{k} is not a count")
    if not real(state["wall_s"]) or not real(state["best_cost"], inf_ok=True):
        raise _bad(path, "wall_s or best_cost is not a number")
    if state["stop_reason"] is not None and not isinstance(state["stop_reason"], str):
        raise _bad(path, "stop_reason is not text")
    bp = state["best_params"]
    if bp is not None and (not isinstance(bp, list) or len(bp) != N_PARAMS or not all(map(real, bp))):
        raise _bad(path, f"best_params is not {N_PARAMS} numbers")
    g = state["generation"]
    hist, costs = state["history"], state["costs"]
    if not isinstance(hist, list) or len(hist) != g or not all(
            isinstance(r, dict) and all(real(r.get(c), inf_ok=True) for c in _HISTORY_KEYS) for r in hist):
        raise _bad(path, "history does not match the generation count")
    pop = state["cma"].get("popsize")
    if not isinstance(costs, list) or len(costs) != g or not all(
            isinstance(row, list) and len(row) == pop and all(real(c, inf_ok=True) for c in row) for row in costs):
        raise _bad(path, "costs do not match the generation count and popsize")


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The state dict of a checkpoint; CheckpointError if it is missing, unreadable, corrupt, or a
    pickle (the format of older versions: never unpickled, since a pickle can run code)."""
    p = Path(path)
    try:
        if not p.is_file():
            raise CheckpointError(f"{path}: no such checkpoint")
        if p.stat().st_size > MAX_CHECKPOINT_BYTES:
            raise CheckpointError(f"{path}: not a reflexgait checkpoint (larger than "
                                  f"{MAX_CHECKPOINT_BYTES >> 20} MiB)")
        data = p.read_bytes()
    except OSError as e:
        raise CheckpointError(f"{path}: cannot read checkpoint: {e.strerror or e}") from None
    if data[:1] == b"\x80":
        raise CheckpointError(f"{path}: a pickle checkpoint (the format of older reflexgait versions); it is "
                              f"not read because a pickle can run code: remove it and start the run afresh")
    try:
        state = json.loads(data.decode("utf-8"))
    except (ValueError, RecursionError):  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        raise CheckpointError(f"{path}: corrupt or not a reflexgait checkpoint (not JSON)") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a reflexgait optimisation checkpoint")
    if state.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: checkpoint version {str(state.get('version'))[:20]!r} not supported "
                              f"(this reflexgait reads version {CHECKPOINT_VERSION})")
    missing = [k for k in _STATE_KEYS if k not in state]
    if missing:
        raise CheckpointError(f"{path}: corrupt checkpoint (missing {', '.join(missing)})")
    _check_types(path, state)
    if state["best_params"] is not None:
        state["best_params"] = np.array(state["best_params"], dtype=float)
    return state


def _new_es(preset: Preset, settings: OptimizeSettings) -> cma.CMAEvolutionStrategy:
    """A fresh CMA-ES from the preset's params, sampling from its own RandomState(seed)."""
    rs = np.random.RandomState(int(settings.seed))
    opts = {
        "popsize": settings.resolved_popsize,
        "bounds": [LOWER.tolist(), UPPER.tolist()],
        "BoundaryHandler": cma.BoundTransform,
        "randn": rs.randn,          # dedicated sampler RNG
        "seed": float("nan"),       # keep cma away from np.random.seed
        "verbose": -9, "verb_disp": 0, "verb_log": 0, "verb_time": False,
        # convergence is the paper's rule: cma's fitness-based stops off, its numerical ones kept
        "tolfun": 0, "tolfunhist": 0, "tolfunrel": 0, "tolstagnation": 0, "tolflatfitness": 10**9,
    }
    return cma.CMAEvolutionStrategy(np.array(preset.params, dtype=float), float(settings.sigma), opts)


def _ask(es: cma.CMAEvolutionStrategy, generation: int) -> list:
    """One generation's candidates; in generation 0 the starting mean itself is candidate 0."""
    if generation == 0:
        es.inject([es.mean.copy()], force=True)
    return es.ask()


def restore_es(preset: Preset, settings: OptimizeSettings, costs) -> cma.CMAEvolutionStrategy:
    """The CMA-ES state after the generations whose told costs are `costs`, rebuilt by replaying them.

    CMA-ES is deterministic given its seed and the costs it is told, so asking and telling again
    (without simulating) repeats the run's exact operations, its stop checks between generations
    included: the state equals the uninterrupted run's bit for bit (same cma build, checked on resume).
    """
    es = _new_es(preset, settings)
    for g, row in enumerate(costs):
        if g > 0:
            es.stop()  # the loop checks cma's stop criteria before every generation after the first
        X = _ask(es, g)
        es.tell(X, [float(c) for c in row])
    return es


def _new_state(preset: Preset, settings: OptimizeSettings) -> dict:
    return {
        "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
        "fingerprint": fingerprint(preset, settings), "cma": _cma_identity(settings),
        "settings": dataclasses.asdict(settings),
        "generation": 0, "evaluations": 0, "wall_s": 0.0,
        "best_params": None, "best_cost": math.inf, "history": [], "costs": [], "stop_reason": None,
        "versions": {"cma": cma.__version__, "numpy": np.__version__, "mujoco": mujoco.__version__},
    }
