"""Library exception hierarchy.

Every error a user can cause derives from :class:`CpmError`; the CLI maps
:class:`InputError` to exit code 2 and :class:`ConvergenceError` to exit code 3.
Messages name the file, line or key, what was found and what was expected.
"""

from __future__ import annotations

__all__ = [
    "ConvergenceError",
    "CpmError",
    "GeometryError",
    "InputError",
    "ModelFileError",
]


class CpmError(Exception):
    """Base class of every error raised by cpm."""


class InputError(CpmError, ValueError):
    """Bad user input: a file, a key, a command-line value (exit code 2)."""


class ModelFileError(InputError):
    """A robot description (URDF, loop YAML, MJCF) that cannot be used."""


class GeometryError(InputError):
    """A machine geometry that is invalid or cannot be assembled."""


class ConvergenceError(CpmError, RuntimeError):
    """A numerical solver did not reach its tolerance (exit code 3)."""
