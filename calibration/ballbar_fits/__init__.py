"""calibration.ballbar_fits: Ball-bar calibration: the identification problem, the IPOPT and
Gauss–Newton solvers, the batched fast path, fits with the bar's length, the machine's
weight or the scales' expansion, the gravity-signature check.
"""

from __future__ import annotations

__all__: list[str] = []
