"""The caps of the input files' values: declared once, used by the file schemas
(`cpm_model.machines.machine_schema`, `cpm_model.joint_errors.model_schema`) and by the
guards of the dataclasses they build (`cpm_model.machines.machine_file`). Standard
library only.
"""

from __future__ import annotations

__all__ = [
    "AXIS_TOLERANCE",
    "DEFAULT_POSES",
    "MAX_ALPHA_PPM_PER_K",
    "MAX_BAR_LENGTHS",
    "MAX_DENSITY_KG_M3",
    "MAX_GRAVITY_M_S2",
    "MAX_MM",
    "MAX_NAME_CHARS",
    "MAX_PAYLOAD_KG",
    "MAX_POSES",
    "MAX_YOUNGS_MODULUS_GPA",
    "QC10_ACCURACY_UM",
    "QC10_RANGE_MM",
]

AXIS_TOLERANCE = 1e-9
"""Accepted |norm − 1| of an axis in a machine file."""

MAX_MM = 1.0e5
"""Every length, position or stroke of a machine file is below this in size (100 m) [mm]."""

MAX_DENSITY_KG_M3 = 1.0e5
"""Largest material density accepted (the densest metals are ~2.3e4) [kg/m³]."""

MAX_YOUNGS_MODULUS_GPA = 1.0e4
"""Largest Young's modulus accepted (diamond ~1.2e3) [GPa]."""

MAX_PAYLOAD_KG = 1.0e4
"""Largest payload accepted in a machine file [kg]."""

MAX_GRAVITY_M_S2 = 100.0
"""Largest |gravity| accepted in a machine file [m/s²] (10 g)."""

MAX_POSES = 1_000_000
"""[ballbar] poses at most, and of ``cpm simulate --n`` (~0.2 kB a pose in memory)."""

MAX_BAR_LENGTHS = 64
"""[ballbar] lengths_mm and ``--radii``: bar lengths at most (each gets its share of the poses)."""

MAX_NAME_CHARS = 200
"""Longest name accepted in a machine or error-model file (it labels reports, drawings
and records) [characters]."""

MAX_ALPHA_PPM_PER_K = 100.0
"""|thermal expansion coefficient| below this [ppm/K] (metals 1-25, plastics up to ~100)."""

QC10_RANGE_MM = 1.0
"""Measuring range ± of a QC10/QC20-class ball bar about its length [mm]; a
machine file's ``[ballbar] range_mm`` when the key is absent."""

QC10_ACCURACY_UM = 0.5
"""Accuracy ± of a QC10-class ball bar [µm]; ``[ballbar] accuracy_um`` when absent."""

DEFAULT_POSES = 32
"""Poses of a ball-bar campaign (two hemispheres of 16); ``[ballbar] poses`` when absent."""
