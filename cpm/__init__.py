"""cpm: model and calibrate a 3-PRRR Cartesian parallel manipulator from Python.

The face of the library for a validation script: load a machine, read or simulate a
campaign, calibrate, run a circular test, export a robot description and generate
code. Every function takes the machine (`MachineSpec`) it works on; the built-in
prototype is `builtin_machine()`. Units: mm, deg, µm in names; frames named in the
docstrings (base, reduced).

>>> import cpm
>>> machine = cpm.builtin_machine()
>>> machine.strokes_mm
(400.0, 400.0, 300.0)
"""

from __future__ import annotations

from . import api
from .api import *  # noqa: F403  (the face is the names of cpm.api)

__all__ = api.__all__
