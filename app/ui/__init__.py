"""The browser tuner (`reflexgait serve`): viser GUI and 3D view over the reflexcore simulation."""
