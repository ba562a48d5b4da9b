"""Public names of :mod:`ucr3core.calibration`, loaded on first use (``lazy_loader``)."""

from .checks import MIN_CALIBRATION_POSES, MIN_POSES_FOR_HOLDOUT, MeasurementCheck, check_measured_poses, split_holdout
from .compensation import compensate
from .conditioning import Identifiability, PoseSelection, identifiability, observability, select_poses
from .least_squares import calibrate
from .measurement import (
    DEFAULT_NOISE,
    AccuracyReport,
    accuracy,
    identification_jacobian,
    pose_error,
    pose_error_magnitudes,
    pose_error_matrix,
    simulate_measurements,
    structural_null_space,
)
from .method_options import LMOptions, MAPOptions, PaperOptions, method_options
from .null_space import known_null_directions
from .planning import PosePlan, plan_poses, plan_tracker_poses
from .prediction import PREDICTION_NOISE_MULTIPLE, WorkspacePrediction, predict_accuracy, predict_target_accuracy
from .reduced import ReducedSystem, reduce_rows, standard_errors, thin_svd, truncated_lstsq
from .result import CalibrationResult
from .tracker import TrackerCalibration, calibrate_tracker, held_out_errors, register_tracker
from .tracker_model import (
    DEFAULT_ORIENTATION_SIGMA,
    DEFAULT_POSITION_SIGMA,
    REGISTRATION_NAMES,
    TrackerSetup,
    orientation_residual,
    predict_target_points,
    probe_jacobian,
    probe_orientations,
    rigid_fit,
    rotation_angle_deg,
    rotation_from_vector,
    target_points,
    tracker_jacobian,
    tracker_parameter_names,
)

__all__ = [
    "MIN_CALIBRATION_POSES",
    "MIN_POSES_FOR_HOLDOUT",
    "MeasurementCheck",
    "PREDICTION_NOISE_MULTIPLE",
    "WorkspacePrediction",
    "predict_accuracy",
    "PosePlan",
    "plan_poses",
    "plan_tracker_poses",
    "predict_target_accuracy",
    "check_measured_poses",
    "split_holdout",
    "DEFAULT_NOISE",
    "DEFAULT_ORIENTATION_SIGMA",
    "DEFAULT_POSITION_SIGMA",
    "REGISTRATION_NAMES",
    "AccuracyReport",
    "CalibrationResult",
    "Identifiability",
    "LMOptions",
    "MAPOptions",
    "PaperOptions",
    "PoseSelection",
    "ReducedSystem",
    "TrackerCalibration",
    "TrackerSetup",
    "accuracy",
    "calibrate",
    "calibrate_tracker",
    "held_out_errors",
    "compensate",
    "identifiability",
    "identification_jacobian",
    "known_null_directions",
    "method_options",
    "observability",
    "orientation_residual",
    "pose_error",
    "pose_error_magnitudes",
    "pose_error_matrix",
    "predict_target_points",
    "probe_jacobian",
    "probe_orientations",
    "reduce_rows",
    "register_tracker",
    "rigid_fit",
    "rotation_angle_deg",
    "rotation_from_vector",
    "select_poses",
    "simulate_measurements",
    "standard_errors",
    "structural_null_space",
    "target_points",
    "thin_svd",
    "tracker_jacobian",
    "tracker_parameter_names",
    "truncated_lstsq",
]
