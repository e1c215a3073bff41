"""cpm_model: geometry, parameters and kinematic models of the 3-PRRR CPM.

The names below load their submodule on first use (PEP 562), so importing
one submodule, e.g. cpm_model.core.exceptions, does not load Pinocchio, CasADi or lxml.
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
    "ClosedLoopModel": "descriptions.loading",
    "ClosedLoopSolution": "descriptions.closed_loop",
    "ClosedLoopSolver": "descriptions.closed_loop",
    "ConvergenceError": "core.exceptions",
    "CpmError": "core.exceptions",
    "FullGeometry": "kinematics.geometry",
    "GeometryError": "core.exceptions",
    "InputError": "core.exceptions",
    "LimbDesign": "kinematics.geometry",
    "LimbGeometry": "kinematics.geometry",
    "ModelFileError": "core.exceptions",
    "NominalModel": "kinematics.nominal_model",
    "NominalParams": "kinematics.params",
    "PlaneModel": "kinematics.plane_model",
    "PlaneParams": "kinematics.params",
    "ReducedFrame": "kinematics.plane_to_reduced",
    "ReducedModel": "kinematics.reduced_model",
    "ReducedParams": "kinematics.params",
    "UrdfChain": "descriptions.urdf_chain",
    "VerifyReport": "verification.plane_vs_closed_loop",
    "assemble": "kinematics.geometry",
    "generate_loop_yaml": "descriptions.generation",
    "generate_mjcf": "descriptions.generation",
    "generate_urdf": "descriptions.generation",
    "load_closed_loop_model": "descriptions.loading",
    "load_params": "machines.param_files",
    "params_from_dict": "machines.param_files",
    "params_to_dict": "machines.param_files",
    "perturb_design": "kinematics.geometry",
    "reduce_plane": "kinematics.plane_to_reduced",
    "save_params": "machines.param_files",
    "validate_robot_files": "descriptions.loading",
    "verify": "verification.plane_vs_closed_loop",
    "write_robot_files": "descriptions.generation",
}
"""Public name → the submodule that defines it."""


__getattr__, __dir__ = lazy_exports(__name__, _SOURCES)
