"""Public names of :mod:`ucr3core`, loaded on first use (``lazy_loader``)."""


from .allocation import ToleranceAllocation, allocate_tolerances
from .calibration import (
    AccuracyReport,
    CalibrationResult,
    accuracy,
    calibrate,
    identification_jacobian,
    pose_error,
    pose_error_matrix,
    simulate_measurements,
)
from .compensation import compensate
from .constants import N_PARAMS, PARAM_NAMES, TOLERANCES
from .error_model import error_jacobian
from .geometry import Geometry, vector_from_names
from .identifiability import Identifiability, PoseSelection, identifiability, observability, select_poses
from .fk_constants import FK_STATUS
from .forward import FKInfo, forward_kinematics, home_guess, home_pose
from .kinematics import LoopState, constraint_residuals, inverse_kinematics, loop_state, pose_from_tilt, tilt_from_pose
from .montecarlo import ToleranceStudy, position_covariance, tolerance_study
from .perturbed import PerturbedPoses, StudyGrid, solve_perturbed
from .paper_tables import PAPER_ERRORS
from .quaternions import (
    angle_from_quaternion_error,
    matrix_from_quaternion,
    quaternion_error_from_angle,
    quaternion_from_matrix,
    quaternion_from_rotation_vector,
    quaternion_inverse,
    quaternion_product,
    rotation_angle,
    rotation_vector_from_quaternion,
)
from .sensitivity import (
    EtaScan,
    local_sensitivity,
    pose_error_std,
    sensitivity_coefficients,
    sensitivity_percentages,
    sensitivity_vs_eta,
)
from .workspace import Workspace, WorkspaceSample

__all__ = [
    "FK_STATUS",
    "N_PARAMS",
    "PAPER_ERRORS",
    "PARAM_NAMES",
    "TOLERANCES",
    "AccuracyReport",
    "CalibrationResult",
    "EtaScan",
    "FKInfo",
    "Geometry",
    "Identifiability",
    "LoopState",
    "PerturbedPoses",
    "PoseSelection",
    "StudyGrid",
    "ToleranceAllocation",
    "ToleranceStudy",
    "Workspace",
    "WorkspaceSample",
    "accuracy",
    "allocate_tolerances",
    "angle_from_quaternion_error",
    "calibrate",
    "compensate",
    "constraint_residuals",
    "error_jacobian",
    "forward_kinematics",
    "home_guess",
    "home_pose",
    "identifiability",
    "identification_jacobian",
    "inverse_kinematics",
    "local_sensitivity",
    "loop_state",
    "matrix_from_quaternion",
    "observability",
    "pose_error",
    "pose_error_matrix",
    "pose_error_std",
    "pose_from_tilt",
    "position_covariance",
    "quaternion_error_from_angle",
    "quaternion_from_matrix",
    "quaternion_from_rotation_vector",
    "quaternion_inverse",
    "quaternion_product",
    "rotation_angle",
    "rotation_vector_from_quaternion",
    "select_poses",
    "sensitivity_coefficients",
    "sensitivity_percentages",
    "sensitivity_vs_eta",
    "simulate_measurements",
    "solve_perturbed",
    "tilt_from_pose",
    "tolerance_study",
    "vector_from_names",
]
