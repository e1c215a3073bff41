"""A ball-bar campaign's commanded poses (`BallbarPattern`), the record the pattern,
the pose orders and the planner pass between them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BallbarPattern"]


@dataclass(frozen=True)
class BallbarPattern:
    """Commanded ball-bar poses about a fixed-ball centre.

    p_mm: [n x 3] commanded platform points (nominal frame) [mm];
    d_mm: [n x 3] commanded readings d = p − d̄0 [mm];
    radius_mm, azimuth_deg, elevation_deg: [n] spherical coordinates about the centre.
    """

    p_mm: np.ndarray
    d_mm: np.ndarray
    radius_mm: np.ndarray
    azimuth_deg: np.ndarray
    elevation_deg: np.ndarray
