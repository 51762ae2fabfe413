"""The browser tuner (`reflexgait serve`): viser GUI and 3D view over the reflexcore simulation."""

DEFAULT_PRESET = "walk_fwd"  # loaded at start: the walker on the paper's physics that survives most slider nudges (docs/results.md)
