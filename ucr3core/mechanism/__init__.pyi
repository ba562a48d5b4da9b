"""Public names of :mod:`ucr3core.mechanism`, loaded on first use (``lazy_loader``)."""

from .constants import END_EFFECTOR_LENGTH, N_PARAMS, PAPER_ETA, PARAM_NAMES, PLATFORM_RADIUS, TOLERANCES, parameter_limb, parameter_part
from .error_model import error_jacobian
from .fk_constants import FK_STATUS
from .forward import FKInfo, forward_kinematics, home_guess, home_pose
from .geometry import Geometry, vector_from_names
from .kinematics import LoopState, constraint_residuals, inverse_kinematics, loop_state, pose_from_tilt, tilt_from_pose
from .perturbed import PerturbedPoses, StudyGrid, solve_perturbed
from .quaternions import (
    UNIT_ATOL,
    angle_from_quaternion_error,
    canonical_quaternion,
    matrix_from_quaternion,
    quaternion_error_from_angle,
    quaternion_from_matrix,
    quaternion_from_rotation_vector,
    quaternion_inverse,
    quaternion_product,
    quaternion_xyzw_from_wxyz,
    rotation_angle,
    rotation_vector_from_quaternion,
)
from .reach import ReachMap, reach_map
from .workspace import Workspace, WorkspaceSample

__all__ = [
    "END_EFFECTOR_LENGTH",
    "FK_STATUS",
    "N_PARAMS",
    "PAPER_ETA",
    "PARAM_NAMES",
    "PLATFORM_RADIUS",
    "TOLERANCES",
    "UNIT_ATOL",
    "FKInfo",
    "Geometry",
    "LoopState",
    "PerturbedPoses",
    "StudyGrid",
    "ReachMap",
    "Workspace",
    "WorkspaceSample",
    "reach_map",
    "angle_from_quaternion_error",
    "canonical_quaternion",
    "constraint_residuals",
    "error_jacobian",
    "forward_kinematics",
    "home_guess",
    "home_pose",
    "inverse_kinematics",
    "loop_state",
    "matrix_from_quaternion",
    "parameter_limb",
    "parameter_part",
    "pose_from_tilt",
    "quaternion_error_from_angle",
    "quaternion_from_matrix",
    "quaternion_from_rotation_vector",
    "quaternion_inverse",
    "quaternion_product",
    "quaternion_xyzw_from_wxyz",
    "rotation_angle",
    "rotation_vector_from_quaternion",
    "solve_perturbed",
    "tilt_from_pose",
    "vector_from_names",
]
