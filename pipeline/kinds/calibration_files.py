"""A calibration from a measurement file: reading it once per process (:func:`tracker_data`,
:func:`unusable_measurements`), and in words: the refusals and notes of the checks of the
measured poses (:func:`check_measurements`, the findings of :func:`ucr3core.check_measured_poses`
named by the file's rows) and what ``ucr3 calibrate`` prints of the result (:func:`file_report`,
:func:`usable`). The calibration kind (:mod:`.calibration`) runs them.
"""

import functools
from typing import TYPE_CHECKING, Any

import numpy as np

from ucr3core import (
    MIN_CALIBRATION_POSES,
    MIN_POSES_FOR_HOLDOUT,
    PARAM_NAMES,
    check_measured_poses,
)

from ..io.measurements import MeasurementError, read_measurements, read_tracker_measurements
from .build import build_geometry

if TYPE_CHECKING:
    from .calibration import CalibrationConfig


def _rows(indices: np.ndarray, limit: int = 8) -> str:
    """``rows 3, 17 and 40`` (data rows of the file, counted from 1 as read_measurements does)."""
    rows = [str(int(i) + 1) for i in indices]
    shown = ", ".join(rows[:limit]) + (f" and {len(rows) - limit} more" if len(rows) > limit else "")
    return f"row{'s' if len(rows) > 1 else ''} {shown}"


def check_measurements(
    path: Any, start: Any, lengths: np.ndarray, poses: np.ndarray, fit: np.ndarray | None = None, held: np.ndarray | None = None
) -> list[str]:
    """Refuse (MeasurementError) what cannot calibrate and return notes on what looks wrong,
    every row named by its row in the file ``path`` (the findings of
    :func:`ucr3core.check_measured_poses`):

    * fewer than MIN_CALIBRATION_POSES distinct poses;
    * rows where the start geometry does not assemble at the commanded lengths (from the
      measured pose as the guess), with a hint when the positions look like metres or the
      quaternions scalar-last;
    * notes: identical rows; held-out rows equal to fitted rows (``fit``, ``held``: the
      split); a systematic offset (the mean position error of the start model in one axis
      above 1 mm and 3 standard deviations).
    """
    found = check_measured_poses(start, lengths, poses, fit, held)
    n, distinct = found.n_poses, found.n_distinct
    if found.too_few:
        of = f" rows of {distinct} distinct pose{'s' if distinct != 1 else ''} (r1, r2, r3)" if distinct < n else f" pose{'s' if n != 1 else ''}"
        raise MeasurementError(
            f"{path}: {n} measured{of}; a calibration needs at least {MIN_CALIBRATION_POSES} distinct poses "
            "(6 equations each for the 21 identifiable parameters)"
        )
    if len(found.not_assembled):
        hints = ["the positions look like metres: x_E, y_E, z_E are mm"] if found.looks_like_metres else []
        hints += ["the quaternions look scalar-last: q0 is the scalar part"] if found.looks_scalar_last else []
        hint = "; ".join(hints) or "check r1..r3 (mm, commanded lengths) and the poses (mm; unit quaternion, scalar first; base frame)"
        raise MeasurementError(f"{path}: the start geometry does not assemble at {_rows(found.not_assembled)} ({hint})")
    if found.wrong_scale:
        raise MeasurementError(
            f"{path}: the measured positions are {found.scale:.3g} times as far from the base origin as the start model's (median): "
            "wrong units? x_E, y_E, z_E are mm, in the base frame"
        )
    notes = []
    if len(found.repeated):
        notes.append(f"{path}: {_rows(found.repeated)} repeat other rows exactly ({found.n_duplicates} duplicates): they add no information")
    if len(found.held_equal_fitted):
        notes.append(f"{path}: held-out {_rows(found.held_equal_fitted)} equal fitted rows: the held-out error is not independent of the fit")
    for axis, m, sd in found.offsets:
        notes.append(
            f"{path}: the measured {axis} is {m:+.3g} mm from the start model on average (spread {sd:.3g} mm): a systematic "
            "offset (a tracker frame or target offset?) that the calibration would absorb into the joint positions"
        )
    return notes


def file_report(metrics: dict, dE: np.ndarray, standard_errors: np.ndarray, unidentifiable: tuple, null_combinations: list) -> list[str]:
    """What ``ucr3 calibrate`` prints of a calibration from a measurement file: the verdict
    (``NOT TRUSTWORTHY`` first when the rank falls short of what the poses can identify), the
    notes, the fit and held-out errors, each parameter's identified error and standard error
    (mm), and the combinations of the parameters that cannot be identified."""
    m = metrics
    deficit = m.get("rank_deficit", 0)
    lines = [
        ("NOT TRUSTWORTHY: " if deficit > 0 or not m.get("trustworthy", True) else "")
        + f"method {m['method']}: {'converged' if m['converged'] else 'NOT converged'} ({m['message']}), "
        f"{m['iterations']} iterations, rank {m['rank']} of 23"
        + (f" ({deficit} below the {m['rank'] + deficit} that poses can identify)" if deficit > 0 else "")
        + f", {m['n_poses']} poses fitted"
    ]
    lines += [f"note: {note}" for note in (m.get("notes") or "").splitlines()]
    lines.append(f"fit: RMS position {m['fit_rms_position']:.4g} mm, RMS orientation {m['fit_rms_orientation']:.4g} deg")
    lines += _prediction_lines(m)
    if "after_rms_position" in m:
        lines.append(
            f"held-out ({m['n_validation']} poses): RMS position {m['before_rms_position']:.4g} -> {m['after_rms_position']:.4g} mm, "
            f"max {m['before_max_position']:.4g} -> {m['after_max_position']:.4g} mm; RMS orientation {m['before_rms_orientation']:.4g} -> "
            f"{m['after_rms_orientation']:.4g} deg"
        )
    else:
        lines.append(f"held-out: none (fewer than {MIN_POSES_FOR_HOLDOUT} poses, or --holdout 0)")
    lines.append(f"{'parameter':>9} {'identified/mm':>14} {'std err/mm':>17}")
    for name, v, se in zip(PARAM_NAMES, dE, standard_errors):
        lines.append(f"{name:>9} {v:+14.5f} {se:17.5f}" if se < float("inf") else f"{name:>9} {v:+14.5f} {'not identifiable':>17}")
    if unidentifiable:
        lines.append(
            f"not identifiable from end-effector poses ({', '.join(unidentifiable)}): these combinations change no pose, "
            "so the fit cannot tell their parameters apart (docs/calibration.md):"
        )
        lines += ["  " + " ".join(f"{c:+.3f} {n}" for n, c in combo.items()) for combo in null_combinations]
    return lines


def usable(metrics: dict) -> bool:
    """Whether a calibration from a file can be used: its verdict (converged, with the rank its
    poses can identify and a predicted workspace accuracy within the limit)."""
    return bool(metrics.get("trustworthy", metrics["converged"])) and metrics.get("rank_deficit", 0) <= 0


def _prediction_lines(m: dict) -> list[str]:
    """The predicted workspace accuracy of a calibration's metrics ``m``, one line (none without it)."""
    if "predicted_rms_position" not in m:
        return []
    return [
        f"predicted over the workspace ({m['n_prediction_poses']} poses): RMS position {m['predicted_rms_position']:.3g} mm "
        f"[{m['predicted_rms_position_ci_low']:.3g}, {m['predicted_rms_position_ci_high']:.3g}], worst 5 % {m['predicted_p95_position']:.3g} mm "
        f"(trusted up to {m['prediction_limit']:.3g} mm); the calibration corrects {m['correction_rms_position']:.3g} mm RMS there; "
        f"the measured poses cover {m['workspace_coverage']:.0%} of it"
    ]


def tracker_file_report(metrics: dict, run_dir: Any) -> list[str]:
    """What ``ucr3 calibrate`` prints of a calibration from a tracker file: the verdict first
    (``NOT TRUSTWORTHY`` unless :func:`usable`), the notes, the fit, the predicted workspace
    accuracy, the held-out target points before and after, and the identified parameters with
    the registration (:func:`~pipeline.kinds.calibration_export.report`)."""
    from .calibration_export import report

    m = metrics
    identifiable = m["rank"] + m.get("rank_deficit", 0)
    lines = [
        ("" if usable(m) else "NOT TRUSTWORTHY: ")
        + f"tracker calibration: {'converged' if m['converged'] else 'NOT converged'}, {m['iterations']} iterations, rank {m['rank']} of the "
        f"{identifiable} identifiable, {m['n_poses']} poses x {m['n_targets']} targets fitted ({m['n_observations']} observations"
        + (f", {m['n_outliers']} dropped as outliers" if m.get("n_outliers") else "")
        + ")"
    ]
    lines += [f"note: {note}" for note in (m.get("notes") or "").splitlines()]
    lines.append(f"fit: RMS distance of the target points {m['fit_rms_position']:.4g} mm")
    lines += _prediction_lines(m)
    lines.append(
        f"held-out ({m['n_validation']} poses): RMS distance {m['before_rms_position']:.4g} mm (nominal structure, registration and offsets "
        f"fitted alone) -> {m['after_rms_position']:.4g} mm"
    )
    lines.append(f"registration: the base origin {m['registration_distance_mm']:.1f} mm from the tracker, turned {m['registration_angle_deg']:.3f} deg")
    return lines + report(run_dir)


#: Why a measurement file cannot calibrate a geometry, per (file digest, geometry): checked once per process.
_USABLE: dict = {}


@functools.lru_cache(maxsize=1)
def _tracker_file(path: str, sha256: str | None) -> Any:
    return read_tracker_measurements(path)


def tracker_data(kc: "CalibrationConfig") -> Any:
    """The tracker file of the calibration config ``kc``, read once per process for its
    checks, its recording's layout and its run (keyed by the file's SHA-256 as the loader saw it)."""
    return _tracker_file(str(kc.measurements), kc.measurements_sha256)


def unusable_measurements(gc: Any, kc: "CalibrationConfig") -> str | None:
    """Why the measurement file of the calibration config ``kc`` cannot calibrate the
    geometry ``gc`` (:func:`check_measurements`), or None."""
    key = (kc.measurements_sha256, repr(gc))
    if key not in _USABLE:
        lengths, poses, _ = read_measurements(str(kc.measurements))
        try:
            check_measurements(kc.measurements, build_geometry(gc), lengths, poses)
            _USABLE[key] = None
        except MeasurementError as exc:
            _USABLE[key] = str(exc)
    return _USABLE[key]
