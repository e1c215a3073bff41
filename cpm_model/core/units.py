"""Unit conversions at the Pinocchio boundary (the only place metres appear).

cpm works in millimetres and radians inside, millimetres and degrees at its
interfaces; Pinocchio, URDF and MJCF files work in metres.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MM_PER_M", "M_PER_MM", "m_to_mm", "mm_to_m"]

MM_PER_M = 1000.0
M_PER_MM = 1.0 / MM_PER_M


def mm_to_m(x_mm):
    """Millimetres → metres (float or array)."""
    return np.asarray(x_mm, dtype=float) * M_PER_MM


def m_to_mm(x_m):
    """Metres → millimetres (float or array)."""
    return np.asarray(x_m, dtype=float) * MM_PER_M
