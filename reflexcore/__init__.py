"""reflexcore: MuJoCo H0918v3 model, Millard muscles, 71-parameter reflex controller, objective, gait analysis, CMA-ES."""
