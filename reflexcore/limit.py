"""The joint limits' one law, shared by their explicit torques (kernel.limit_torques) and their rows in the
contact's implicit solve (contact.implicit_forces): a one-sided spring-damper outside [lower, upper]."""
from __future__ import annotations

from numba import njit


@njit(cache=True, nogil=True)
def past_limit(q, lower, upper):
    """How far (rad) q is past its range: q - upper above it, q - lower below it, 0 inside."""
    if q > upper:
        return q - upper
    if q < lower:
        return q - lower
    return 0.0
