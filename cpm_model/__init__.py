"""cpm_model: geometry, parameters and kinematic models of the 3-PRRR CPM.

The names below load their submodule on first use (PEP 562), so importing
one submodule, e.g. cpm_model.errors, does not load Pinocchio, CasADi or lxml.
"""

from __future__ import annotations

from cpm_model._lazy import lazy_exports

__all__ = [
    "ClosedLoopModel",
    "ClosedLoopSolution",
    "ClosedLoopSolver",
    "ConvergenceError",
    "CpmError",
    "FullGeometry",
    "GeometryError",
    "InputError",
    "LimbDesign",
    "LimbGeometry",
    "ModelFileError",
    "NominalModel",
    "NominalParams",
    "PlaneModel",
    "PlaneParams",
    "ReducedFrame",
    "ReducedModel",
    "ReducedParams",
    "UrdfChain",
    "VerifyReport",
    "assemble",
    "generate_loop_yaml",
    "generate_mjcf",
    "generate_urdf",
    "load_closed_loop_model",
    "load_params",
    "params_from_dict",
    "params_to_dict",
    "perturb_design",
    "reduce_plane",
    "save_params",
    "validate_robot_files",
    "verify",
    "write_robot_files",
]

_SOURCES = {
    "ClosedLoopModel": "robot_files",
    "ClosedLoopSolution": "closed_loop",
    "ClosedLoopSolver": "closed_loop",
    "ConvergenceError": "errors",
    "CpmError": "errors",
    "FullGeometry": "geometry",
    "GeometryError": "errors",
    "InputError": "errors",
    "LimbDesign": "geometry",
    "LimbGeometry": "geometry",
    "ModelFileError": "errors",
    "NominalModel": "nominal",
    "NominalParams": "params",
    "PlaneModel": "plane",
    "PlaneParams": "params",
    "ReducedFrame": "reduction",
    "ReducedModel": "reduced",
    "ReducedParams": "params",
    "UrdfChain": "chain",
    "VerifyReport": "verify",
    "assemble": "geometry",
    "generate_loop_yaml": "urdf_gen",
    "generate_mjcf": "urdf_gen",
    "generate_urdf": "urdf_gen",
    "load_closed_loop_model": "robot_files",
    "load_params": "param_files",
    "params_from_dict": "param_files",
    "params_to_dict": "param_files",
    "perturb_design": "geometry",
    "reduce_plane": "reduction",
    "save_params": "param_files",
    "validate_robot_files": "robot_files",
    "verify": "verify",
    "write_robot_files": "urdf_gen",
}
"""Public name → the submodule that defines it."""


__getattr__, __dir__ = lazy_exports(__name__, _SOURCES)
