"""Unit conversions at the Pinocchio boundary (the only place metres appear).

cpm works in millimetres and radians inside, millimetres and degrees at its
interfaces; Pinocchio, URDF and MJCF files work in metres.
"""

from __future__ import annotations

from typing import overload

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["MM_PER_M", "M_PER_MM", "m_to_mm", "mm_to_m"]

MM_PER_M = 1000.0
M_PER_MM = 1.0 / MM_PER_M


@overload
def mm_to_m(x_mm: float) -> float: ...
@overload
def mm_to_m(x_mm: ArrayLike) -> np.ndarray: ...
def mm_to_m(x_mm: ArrayLike) -> float | np.ndarray:
    """Millimetres → metres (float or array)."""
    return np.asarray(x_mm, dtype=float) * M_PER_MM


@overload
def m_to_mm(x_m: float) -> float: ...
@overload
def m_to_mm(x_m: ArrayLike) -> np.ndarray: ...
def m_to_mm(x_m: ArrayLike) -> float | np.ndarray:
    """Metres → millimetres (float or array)."""
    return np.asarray(x_m, dtype=float) * MM_PER_M
