"""Names shared by every module: OpenSim coordinates and the 18 musculotendon units, in array order."""
from __future__ import annotations

# Generalised coordinates in OpenSim order (rad for rotations, m for pelvis_tx/ty).
COORDS: tuple[str, ...] = (
    "pelvis_tilt", "pelvis_tx", "pelvis_ty",
    "hip_flexion_r", "knee_angle_r", "ankle_angle_r",
    "hip_flexion_l", "knee_angle_l", "ankle_angle_l",
)
TRANSLATIONAL: frozenset[str] = frozenset({"pelvis_tx", "pelvis_ty"})
KNEES: tuple[int, ...] = (COORDS.index("knee_angle_r"), COORDS.index("knee_angle_l"))  # COORDS index, right then left

# Muscle base names (OpenSim), one leg; array order of every (…, 18) muscle array is right leg then left leg.
MUSCLE_BASES: tuple[str, ...] = (
    "hamstrings", "bifemsh", "glut_max", "iliopsoas", "rect_fem",
    "vasti", "gastroc", "soleus", "tib_ant",
)
SIDES: tuple[str, ...] = ("r", "l")
MUSCLES: tuple[str, ...] = tuple(f"{b}_{s}" for s in SIDES for b in MUSCLE_BASES)
N_MUSCLES = len(MUSCLES)  # 18
N_PER_LEG = len(MUSCLE_BASES)  # 9
