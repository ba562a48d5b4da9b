"""The metrics a calibration run reports, one row each (:class:`~pipeline.io.units.MetricRow`;
:mod:`.metrics` holds the rows other kinds report too): the calibration kind's ``metrics``."""

from ..io.units import CI, COUNT, DEG, MM, RATIO, TEXT, MetricRow
from .metrics import N_POSES, NOTES

METRICS = (
    MetricRow(
        "fit_rms_position, fit_max_position",
        r"fit_(?:rms|max)_position",
        MM,
        "position error of the calibrated model at the fitted poses (tracker: RMS distance of the fitted target points)",
    ),
    MetricRow(
        "before_rms_position, after_rms_position, before_max_position, after_max_position",
        r"(?:before|after)_(?:rms|max)_position",
        MM,
        "position error at the held-out poses of the nominal model and of the calibrated one (tracker: distance of the held-out target points)",
        no_interval="one robot's error at its own held-out poses, with their measurement noise: not yet a prediction over the workspace with an interval",
    ),
    MetricRow(
        "fit_rms_orientation, before_rms_orientation, after_rms_orientation, ..._max_orientation",
        r"(?:fit|before|after)_(?:rms|max)_orientation",
        DEG,
        "orientation error at the fitted and held-out poses (tracker: of the 6-DOF probes' readings, RMS)",
    ),
    MetricRow(
        "fit_n_failed, before_n_failed, after_n_failed",
        r"(?:fit|before|after)_n_failed",
        COUNT,
        "fitted and held-out poses at which the model does not assemble (left out of the errors)",
    ),
    MetricRow(
        "error_rms_before, error_rms_after",
        r"error_rms_(?:before|after)",
        MM,
        "RMS of the identifiable part of the true parameter errors, before and after (simulated measurements)",
        no_interval="known exactly for a simulated robot (its true errors), one robot",
    ),
    MetricRow(
        "iterations, converged",
        r"iterations|converged",
        COUNT,
        "iterations taken; whether the method converged",
        no_interval="what the solver did, not an estimate",
    ),
    MetricRow(
        "rank",
        r"rank",
        COUNT,
        "rank of the identification Jacobian (column-normalised)",
        no_interval="a property of the poses, not an estimate",
    ),
    MetricRow(
        "rank_deficit, trustworthy",
        r"rank_deficit|trustworthy",
        COUNT,
        "how far the rank falls short of what the measurements can identify at best (21 from end-effector poses); "
        "converged, no deficit, and the predicted workspace error within the limit and below the correction (else `ucr3 calibrate` exits 1)",
    ),
    MetricRow(
        "predicted_rms_position, predicted_p95_position",
        rf"predicted_rms_position{CI}|predicted_p95_position",
        MM,
        "the calibrated robot's position error over a sample of the configured [workspace] predicted from the covariance of the "
        "identified parameters (RMS, with the 95 % interval of the RMS this calibration has there, `_ci_low`, `_ci_high`; p95: the worst 5 % of poses)",
        no_interval="p95: one calibration's prediction, its spread in the RMS's interval",
    ),
    MetricRow(
        "predicted_rms_orientation",
        r"predicted_rms_orientation",
        DEG,
        "the same for the orientation's rotation angle (base frame; a tracker run predicts the target points only: absent there)",
        no_interval="one calibration's prediction, its spread in the position RMS's interval",
    ),
    MetricRow(
        "correction_rms_position, prediction_limit",
        r"correction_rms_position|prediction_limit",
        MM,
        "RMS over the workspace of the change the calibration makes; the largest predicted RMS a trustworthy calibration may have "
        "(the fit's RMS position residual, PREDICTION_NOISE_MULTIPLE times)",
        no_interval="the verdict's inputs, of one calibration",
    ),
    MetricRow(
        "workspace_coverage",
        r"workspace_coverage",
        RATIO,
        "the share of the workspace sample near a measured pose (within COVERAGE_RADIUS_SD standard deviations per coordinate)",
        no_interval="a property of the poses, not an estimate",
    ),
    MetricRow(
        "n_outliers, n_prediction_poses",
        r"n_outliers|n_prediction_poses",
        COUNT,
        "rows dropped by calibration.outlier_threshold before the fit was repeated (poses in the base frame, target observations in the "
        "tracker frame; their file rows in the notes and outliers.csv); the workspace poses predicted over",
    ),
    MetricRow("method, message", r"method|message", TEXT, "the method that ran; what it said when it stopped"),
    MetricRow("n_validation", r"n_validation", COUNT, "held-out poses"),
    MetricRow("registration_distance_mm", r"registration_distance_mm", MM, "distance from the tracker to the identified base origin"),
    MetricRow("registration_angle_deg", r"registration_angle_deg", DEG, "rotation angle of the identified tracker-to-base registration"),
    MetricRow(
        "n_targets, n_probes, n_observations",
        r"n_targets|n_probes|n_observations",
        COUNT,
        "targets on the platform; those of them that are 6-DOF probes; target observations fitted",
    ),
    N_POSES,
    NOTES,
)
