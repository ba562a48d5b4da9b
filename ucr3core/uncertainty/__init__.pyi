"""Public names of :mod:`ucr3core.uncertainty`, loaded on first use (``lazy_loader``)."""

from .distributions import resolve_tolerances
from .error_rows import ErrorRows, max_percentile_rows, statistic_rows
from .intervals import (
    LEVEL,
    POSE_GROUPS,
    SAMPLE_GROUPS,
    STATISTICS,
    Layout,
    binomial_interval,
    jackknife_interval,
    jackknife_se,
    jackknife_variances,
    paired_interval,
    pose_mean_rows,
    pose_share_rows,
    pose_sum_rows,
    proportion_interval,
    t_half_width,
    volume_rows,
)
from .montecarlo import ToleranceStudy, position_covariance, tolerance_study
from .sensitivity import EtaScan, local_sensitivity, pose_error_std, sensitivity_coefficients, sensitivity_percentages, sensitivity_vs_eta

__all__ = [
    "LEVEL",
    "POSE_GROUPS",
    "SAMPLE_GROUPS",
    "STATISTICS",
    "ErrorRows",
    "EtaScan",
    "Layout",
    "ToleranceStudy",
    "jackknife_interval",
    "jackknife_se",
    "jackknife_variances",
    "local_sensitivity",
    "max_percentile_rows",
    "paired_interval",
    "pose_error_std",
    "pose_mean_rows",
    "pose_share_rows",
    "pose_sum_rows",
    "position_covariance",
    "binomial_interval",
    "proportion_interval",
    "resolve_tolerances",
    "sensitivity_coefficients",
    "sensitivity_percentages",
    "sensitivity_vs_eta",
    "statistic_rows",
    "t_half_width",
    "tolerance_study",
    "volume_rows",
]
