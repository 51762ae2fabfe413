"""The browser tuner (`reflexgait serve`): viser GUI and 3D view over the reflexcore simulation."""

DEFAULT_PRESET = "walk_fwd_tunable"  # loaded at start: the walker that survives most slider nudges (docs/results.md)
