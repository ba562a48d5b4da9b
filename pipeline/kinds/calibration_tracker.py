"""A calibration run from a laser tracker file (``calibration.frame = "tracker"``): the structure,
the tracker's registration, the targets' offsets (and the 6-DOF probes' mounts) identified
together (:func:`ucr3core.calibrate_tracker`) on the fitted poses, with the configured robust
loss and outlier rule; the held-out poses' target points predicted before and after; and the
table of dropped rows (``outliers.csv``, one of a run's files) of both frames' runs."""

import io
from dataclasses import replace
from typing import Any

import numpy as np

from .base import Observer, RunOutput
from .calibration_files import tracker_data
from .calibration_verdict import drop_outliers, tracker_verdict, verdict_markdown
from .calibration_views import tracker_view

#: The run file that lists the rows the outlier rule dropped (``calibration.outlier_threshold``).
OUTLIERS_NAME = "outliers.csv"


def outlier_table(columns: dict) -> dict:
    """The run files of the dropped rows: ``{OUTLIERS_NAME: CSV bytes}`` of ``columns`` (name to
    (n,) values; ``row`` first: the measurement file's data row, 1-based), none when no row was dropped."""
    import pandas as pd

    frame = pd.DataFrame(columns)
    if not len(frame):
        return {}
    buffer = io.StringIO()
    frame.to_csv(buffer, index=False, float_format="%.6g", lineterminator="\n")
    return {OUTLIERS_NAME: buffer.getvalue().encode()}


def tracker_run(c: Any, nominal: Any, observer: Observer, workspace: Any = None) -> RunOutput:
    """The run of the calibration config ``c`` (a ``CalibrationConfig`` with ``frame = "tracker"``)
    from its tracker file: ``before`` (the nominal structure, with the registration, the offsets
    and the mounts fitted alone) and ``after`` (everything), on the observations the outlier rule
    keeps, each with ``c.loss``."""
    from ucr3core import N_PARAMS as N_STRUCTURE
    from ucr3core import TrackerSetup, calibrate_tracker, predict_target_points, register_tracker, split_holdout

    data = tracker_data(c)
    fit, held = split_holdout(len(data.lengths), c.holdout, c.holdout_seed)
    remap = np.full(len(data.lengths), -1)
    remap[fit] = np.arange(len(fit))
    rows = remap[data.pose_index] >= 0
    pi, ti, points = remap[data.pose_index[rows]], data.target_index[rows], data.points[rows]
    q = None if data.orientations is None else data.orientations[rows]
    sigma = c.position_sigma + c.position_sigma_per_m * np.linalg.norm(points, axis=1) / 1000.0
    offsets = np.array([c.targets[t] for t in data.targets], dtype=float)
    guess = TrackerSetup(np.eye(3), np.zeros(3), offsets, data.targets, data.probes, np.broadcast_to(np.eye(3), (len(data.probes), 3, 3)).copy())
    lengths = data.lengths[fit]
    start = register_tracker(nominal, guess, lengths, pi, ti, points, q)
    alone = np.arange(start.n_parameters) >= N_STRUCTURE  # the registration, the offsets and the mounts
    options = {"max_iter": c.max_iter, "method": c.method, "target_tolerance": c.target_tolerance, "orientation_sigma": np.radians(c.orientation_sigma)}
    options["loss"] = c.loss

    def fit_on(keep: np.ndarray, free: Any = None) -> Any:
        """The calibration from the fitted observations ``keep`` (indices)."""
        orientations = None if q is None else q[keep]
        return calibrate_tracker(nominal, start, lengths, pi[keep], ti[keep], points[keep], sigma=sigma[keep], free=free, orientations=orientations, **options)

    def residuals(cal: Any, keep: np.ndarray) -> np.ndarray:
        """Each kept observation's distance from its predicted target point, in units of its sigma."""
        predicted = predict_target_points(cal.geometry, lengths, cal.setup)[0][pi[keep], ti[keep]]
        return np.linalg.norm(points[keep] - predicted, axis=1) / sigma[keep]

    everything = np.arange(len(points))
    after = fit_on(everything)
    dropped: list[int] = []
    if c.outlier_threshold is not None:
        after, dropped = drop_outliers(fit_on, after, len(points), residuals, c.outlier_threshold, minimum=len(points) // 2)
    kept = np.setdiff1d(everything, dropped)
    before = fit_on(kept, alone)
    return _tracker_output(c, nominal, observer, workspace, data, split=(fit, held, rows, kept, dropped), fits=(before, after), sigma=sigma)


def _tracker_output(c: Any, nominal: Any, observer: Observer, workspace: Any, data: Any, *, split: tuple, fits: tuple, sigma: np.ndarray) -> RunOutput:
    """The metrics, notes, arrays, files and view of a tracker run (:func:`tracker_run`): ``split``
    is ``(fitted poses, held-out poses, fitted observations (bool over the file's), kept and
    dropped indices of the fitted observations)``, ``fits`` is ``(before, after)``."""
    from ucr3core import held_out_errors, known_null_directions, predict_target_points, rotation_angle_deg

    (fit, held, rows, kept, dropped), (before, after) = split, fits
    lengths = data.lengths[fit]
    remap = np.full(len(data.lengths), -1)
    remap[fit] = np.arange(len(fit))
    pi, ti, points = remap[data.pose_index[rows]], data.target_index[rows], data.points[rows]
    history = []
    for h in after.history:
        history.append({**h, "position_rms": h["rms_mm"]})
        observer.record(history[-1])
    hrows = ~rows

    def held_rms(cal: Any) -> tuple[float, float]:
        """RMS distance (mm) and, with probes, RMS angle (deg) of the held-out observations."""
        q_held = None if data.orientations is None else data.orientations[hrows]
        return held_out_errors(cal, data.lengths, data.pose_index[hrows], data.target_index[hrows], data.points[hrows], q_held)

    P = after.setup.n_parameters
    identifiable = P - len(known_null_directions(after.geometry, after.setup))
    R = after.setup.rotation
    predicted, fitted_poses, _ = predict_target_points(after.geometry, lengths, after.setup)
    verdict = tracker_verdict(after, nominal, workspace, fitted_poses)
    (before_position, before_orientation), (after_position, after_orientation) = held_rms(before), held_rms(after)
    metrics: dict[str, Any] = {
        "fit_rms_position": after.rms_after,
        "before_rms_position": before_position,
        "after_rms_position": after_position,
        "iterations": after.iterations,
        "converged": after.converged,
        "rank": after.rank,
        "rank_deficit": identifiable - after.rank,
        "trustworthy": bool(after.converged and after.rank >= identifiable and not verdict.reasons),
        "n_poses": len(fit),
        "n_validation": len(held),
        "n_targets": len(data.targets),
        "n_probes": len(data.probes),
        "n_observations": len(kept),
        "n_outliers": len(dropped),
        "registration_distance_mm": float(np.linalg.norm(after.setup.translation)),
        "registration_angle_deg": rotation_angle_deg(R),
    }
    if data.probes:
        metrics.update(fit_rms_orientation=after.orientation_rms_after, before_rms_orientation=before_orientation, after_rms_orientation=after_orientation)
    metrics.update(verdict.metrics)
    file_rows = np.flatnonzero(rows) + 1  # the tracker file's data rows of the fitted observations
    out = np.array(sorted(dropped), dtype=int)
    distance = np.linalg.norm(points[out] - predicted[pi[out], ti[out]], axis=1)
    files = outlier_table(
        {
            "row": file_rows[out],
            "pose": [data.poses[k] for k in data.pose_index[rows][out]],
            "target": [data.targets[k] for k in ti[out]],
            "residual_mm": distance,
            "residual_sigma": distance / sigma[out],
        }
    )
    notes = [
        *verdict.reasons,
        *([f"NOT TRUSTWORTHY: the fit did not converge in {after.iterations} iterations"] if not after.converged else []),
        *([_dropped_note(file_rows[out], c, len(kept))] if len(out) else []),
        f"cannot be identified from these measurements (moving the parameters of each together changes no point): {'; '.join(after.null_combinations)}",
    ]
    metrics["notes"] = "\n".join(notes)
    arrays = {
        "dE": after.geometry.errors,
        "standard_errors": after.standard_errors,
        "covariance": after.covariance,
        "registration_rotation": R,
        "registration_translation": after.setup.translation,
        "offsets": after.setup.offsets,
        "lengths": lengths,
        "measured": points,
        "outlier_rows": file_rows[out],
    }
    if data.probes:
        arrays["mounts"] = after.setup.mounts
    probes_note = (
        f" {len(data.probes)} of them 6-DOF probes ({', '.join(data.probes)}): held-out RMS angle {before_orientation:.4g} deg before, "
        f"{after_orientation:.4g} deg after."
        if data.probes
        else ""
    )
    summary = (
        f"**Tracker calibration**: {len(data.targets)} targets, {len(fit)} poses fitted, {len(held)} held out. Held-out RMS distance "
        f"{metrics['before_rms_position']:.4g} mm before (nominal structure, registration and offsets fitted alone), "
        f"{metrics['after_rms_position']:.4g} mm after.{probes_note} Registration: the base origin {metrics['registration_distance_mm']:.1f} mm "
        f"from the tracker, turned {metrics['registration_angle_deg']:.2f} deg. Rank {after.rank} of {P} ({identifiable} identifiable)."
    )
    scene, view = tracker_view(nominal, after, lengths, (pi[kept], ti[kept], points[kept]), summary=summary, observer=observer)
    view = replace(view, headline=verdict_markdown(metrics, notes))
    return RunOutput(metrics, history, arrays, scene, view, files=files)


def _dropped_note(file_rows: np.ndarray, c: Any, n_kept: int) -> str:
    """The note naming the tracker file's rows the outlier rule dropped."""
    shown = ", ".join(str(int(r)) for r in file_rows[:20]) + (", ..." if len(file_rows) > 20 else "")
    return (
        f"dropped {len(file_rows)} outlier observation(s), rows {shown} of {c.measurements} (listed in outliers.csv): their distance from the "
        f"predicted target point exceeded {c.outlier_threshold:g} robust standard deviations; refitted on the other {n_kept}"
    )
