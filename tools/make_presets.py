"""Design the initial states of the five gait presets (Table S2 of the paper is not available).

- walk_fwd: SCONE's InitStateH0918Gait10 walking state (the start of every walk_fwd* preset).
- walk_bkw: the same pose with every velocity reversed: a forward stride played backwards is a
  backward stride (time reversal), so the start already moves the way the gait should.
- hop_fwd / hop_bkw: both legs in the same pose (in phase) at the apex of a flight phase (see
  hop()), horizontal velocity +-1.2 m/s (hop_fwd_mujoco and hop_bkw_mujoco keep this start; the shipped hop_bkw, found
  later from a backward walker, starts from walk_bkw's, and the shipped hop_fwd from a standing start, both feet on
  the ground, recorded in its meta.search).
- run: a mid-stance running pose (stance leg slightly flexed, swing leg knee flexed ~90 deg),
  trunk forward, 3.0 m/s.
All start from the same initial mean of the 71 parameters (presets/initial_mean.toml, the paper's
protocol); optimisation
(tools/staged_search.py) then replaces `params` and records its provenance in `meta`.
Run: python tools/make_presets.py  (writes presets/{walk_bkw,hop_fwd,hop_bkw,run}.toml if missing).
"""
from __future__ import annotations

import dataclasses
import sys

from reflexcore.objective import TABLE3
from reflexcore.preset import load_preset, preset_path, save_preset




def hop(direction: int) -> tuple[dict, dict]:
    """Both legs together at the apex of a flight phase: legs nearly straight, feet plantarflexed
    for a forefoot landing, pelvis 0.98 m, moving +-1.2 m/s: random parameter sets around the
    initial mean survive about twice as long from here as from a crouch on the ground
    (docs/search-log.md)."""
    lean = -5.0 if direction > 0 else 0.0
    leg = {"hip_flexion": 15.0, "knee_angle": -10.0, "ankle_angle": -10.0}
    pos = {"pelvis_tilt": lean, "pelvis_tx": 0.0, "pelvis_ty": 0.98}
    vel = {"pelvis_tilt": 0.0, "pelvis_tx": 1.2 * direction, "pelvis_ty": 0.0}
    for s in "rl":
        for j, v in leg.items():
            pos[f"{j}_{s}"] = v
            vel[f"{j}_{s}"] = 0.0
    return pos, vel


def run_state() -> tuple[dict, dict]:
    pos = {"pelvis_tilt": -10.0, "pelvis_tx": 0.0, "pelvis_ty": 0.92,
           "hip_flexion_r": 20.0, "knee_angle_r": -20.0, "ankle_angle_r": 5.0,
           "hip_flexion_l": 0.0, "knee_angle_l": -90.0, "ankle_angle_l": -10.0}
    vel = {"pelvis_tilt": 0.0, "pelvis_tx": 3.0, "pelvis_ty": 0.3,
           "hip_flexion_r": -300.0, "knee_angle_r": 0.0, "ankle_angle_r": 0.0,
           "hip_flexion_l": 400.0, "knee_angle_l": 0.0, "ankle_angle_l": 100.0}
    return pos, vel


def main() -> int:
    walk = load_preset("walk_fwd_mujoco")  # Gait10; its physics (MuJoCo's) is the designed presets'
    mean = load_preset("initial_mean").params
    designs = {
        "walk_bkw": (dict(walk.init_positions), {k: -v for k, v in walk.init_velocities.items()},
                     "Walk Bkw objective; SCONE's walking pose with all velocities reversed (time reversal)."),
        "hop_fwd": (*hop(+1), "Hop Fwd objective (maximise forward speed); both legs in phase at the apex of a flight, 1.2 m/s."),
        "hop_bkw": (*hop(-1), "Hop Bkw objective (maximise backward speed); both legs in phase at the apex of a flight, -1.2 m/s."),
        "run": (*run_state(), "Run objective (maximise forward speed, as Hop Fwd); mid-stance running pose at 3 m/s."),
    }
    for name, (pos, vel, text) in designs.items():
        if preset_path(name).exists():
            print(f"{name}: exists, kept")
            continue
        p = dataclasses.replace(walk, name=name, params=mean.copy(),
                                description=text + " Parameters: the shared initial mean, not optimised yet.",
                                init_positions=pos, init_velocities=vel, objective=TABLE3[name],
                                meta={"initial_state": "tools/make_presets.py"})
        save_preset(p)
        print(f"{name}: written")
    return 0


if __name__ == "__main__":
    sys.exit(main())
