"""reflexcore.step_size.sweep_steps: the time steps of a sweep, evenly from the default step to half of it."""
from __future__ import annotations

import numpy as np
import pytest

from reflexcore.step_size import sweep_steps


def test_sweep_steps_run_evenly_from_the_default_step_to_half_of_it():
    assert np.allclose(sweep_steps(11), np.arange(1.0, 0.499, -0.05) * 1e-3, rtol=0, atol=1e-15)
    assert sweep_steps(2).tolist() == [0.001, 0.0005]
    for bad in (1, 102):
        with pytest.raises(ValueError, match=rf"n = {bad} out of range \[2, 101\]"):
            sweep_steps(bad)
