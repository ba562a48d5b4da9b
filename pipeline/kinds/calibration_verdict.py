"""Whether a calibration can be trusted where the robot will work: its predicted accuracy over a
sample of the configured ``[workspace]`` (:func:`ucr3core.predict_accuracy`), judged against what
the measurements resolve at the fitted poses, and how much of the workspace the measured poses
cover (docs/calibration.md, "The verdict")."""

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ucr3core import PREDICTION_NOISE_MULTIPLE, forward_kinematics, predict_accuracy, predict_target_accuracy

#: The workspace poses a calibration's accuracy is predicted over, drawn with a fixed seed: every
#: calibration of one workspace is judged on the same poses.
N_PREDICTION_POSES = 512
PREDICTION_SEED = 20110
#: A workspace pose is covered when a measured pose lies within this many standard deviations
#: of the workspace sample (per coordinate: x, y, z and the quaternion's vector part) of it.
COVERAGE_RADIUS_SD = 0.5


@dataclass(frozen=True)
class Verdict:
    """The metrics of the prediction and the reasons, each a note starting NOT TRUSTWORTHY, that
    keep the calibration from being trusted (none: trusted, as far as the prediction goes)."""

    metrics: dict
    reasons: list = field(default_factory=list)


def predicted_verdict(result: Any, start: Any, workspace: Any, measured: np.ndarray) -> Verdict:
    """The verdict on a base-frame calibration ``result`` (a :class:`~ucr3core.CalibrationResult`)
    from ``start`` over ``workspace`` (a :class:`~ucr3core.Workspace`; None: no prediction),
    ``measured`` the fitted poses."""
    if workspace is None or result.covariance is None:
        return Verdict({})
    geometry, covariance = result.geometry, result.covariance

    def predict(poses: np.ndarray) -> Any:
        return predict_accuracy(geometry, covariance, poses, geometry.errors - start.errors)

    return verdict_of(geometry, start, workspace, measured, fit_rms=result.fit.rms_position, predict=predict)


def tracker_verdict(calibration: Any, start: Any, workspace: Any, measured: np.ndarray) -> Verdict:
    """The verdict on a tracker calibration (a :class:`~ucr3core.TrackerCalibration`): its target
    points' accuracy predicted over ``workspace`` in the tracker frame, against the fit's RMS
    distance; ``measured`` the fitted poses (the model's, base frame)."""
    g, setup, C = calibration.geometry, calibration.setup, calibration.covariance

    def predict(poses: np.ndarray) -> Any:
        return predict_target_accuracy(g, setup, C, poses, g.errors - start.errors)

    verdict = verdict_of(g, start, workspace, measured, fit_rms=calibration.rms_after, predict=predict)
    verdict.metrics.pop("predicted_rms_orientation", None)  # the target points' prediction has no orientation
    return verdict


def verdict_of(geometry: Any, start: Any, workspace: Any, measured: np.ndarray, *, fit_rms: float, predict: Callable[[np.ndarray], Any]) -> Verdict:
    """The verdict on the calibrated ``geometry``, from ``start``: its accuracy predicted over
    ``workspace`` (``predict(poses)``: a :class:`~ucr3core.WorkspacePrediction` over poses of
    ``geometry``), trusted up to :data:`~ucr3core.PREDICTION_NOISE_MULTIPLE` times ``fit_rms`` (the
    fit's RMS position residual, mm) and below the correction it makes; ``measured`` the fitted
    poses (coverage)."""
    if workspace is None:
        return Verdict({})
    try:
        sample = workspace.sample(start.nominal(), N_PREDICTION_POSES, rng=PREDICTION_SEED)
    except ValueError as exc:  # a workspace this geometry does not reach
        return Verdict({}, [f"NOT TRUSTWORTHY: no prediction over the workspace ({str(exc)[:200]}): set [workspace] to where this robot works"])
    poses, ok = forward_kinematics(geometry, sample.lengths, sample.poses)
    if ok.sum() < 2:
        return Verdict({}, ["NOT TRUSTWORTHY: the calibrated robot does not assemble over the workspace: it left the mechanism"])
    prediction = predict(poses[ok])
    limit = PREDICTION_NOISE_MULTIPLE * fit_rms
    metrics = {**prediction.summary(), "prediction_limit": limit, "workspace_coverage": coverage(measured, sample.poses)}
    reasons = []
    if not ok.all():
        reasons.append(f"NOT TRUSTWORTHY: the calibrated robot does not assemble at {int((~ok).sum())} of {len(ok)} workspace poses")
    low, high = prediction.rms_position_ci
    if prediction.rms_position > limit:
        reasons.append(
            f"NOT TRUSTWORTHY: over the workspace the calibrated robot is predicted to be off by {prediction.rms_position:.3g} mm RMS "
            f"(95 % interval {low:.3g} to {high:.3g}; the worst 5 % of poses {prediction.p95_position:.3g} mm), more than the "
            f"{limit:.3g} mm the measurements resolve at the fitted poses: these poses leave combinations of the parameters undetermined "
            f"where the robot works (they cover {metrics['workspace_coverage']:.0%} of the workspace); measure poses spread over it (select_poses)"
        )
    if prediction.rms_position > prediction.correction_rms_position:
        reasons.append(
            f"NOT TRUSTWORTHY: the predicted uncertainty over the workspace ({prediction.rms_position:.3g} mm RMS) exceeds the correction "
            f"the calibration makes there ({prediction.correction_rms_position:.3g} mm): it is no surer to be better than the start geometry"
        )
    return Verdict(metrics, reasons)


def verdict_markdown(metrics: dict, notes: list) -> str:
    """The verdict as the recording's final view opens with it: **TRUSTWORTHY** with the predicted
    workspace accuracy, or **NOT TRUSTWORTHY** with each reason (the ``NOT TRUSTWORTHY`` notes)."""
    m = metrics
    predicted = ""
    if "predicted_rms_position" in m:
        predicted = (
            f"predicted over the workspace: {m['predicted_rms_position']:.3g} mm RMS (95 % interval {m['predicted_rms_position_ci_low']:.3g} "
            f"to {m['predicted_rms_position_ci_high']:.3g}), trusted up to {m['prediction_limit']:.3g} mm"
        )
    if m.get("trustworthy"):
        return f"**Verdict: TRUSTWORTHY**{': ' + predicted if predicted else ''}.\n\n"
    reasons = [n.removeprefix("NOT TRUSTWORTHY: ") for n in notes if n.startswith("NOT TRUSTWORTHY") or n.startswith("rank ")]
    told = "".join(f"\n- {r}" for r in reasons) or "\n- the rank falls short of what the measurements can identify"
    return f"**Verdict: NOT TRUSTWORTHY**{' (' + predicted + ')' if predicted else ''}:{told}\n\n"


def coverage(measured: np.ndarray, workspace: np.ndarray) -> float:
    """The share of the ``workspace`` poses (M, 7) with a ``measured`` pose (N, 7) within
    :data:`COVERAGE_RADIUS_SD` standard deviations of the workspace sample, per coordinate."""
    from scipy.spatial import cKDTree

    columns = [0, 1, 2, 4, 5, 6]
    scale = np.std(workspace[:, columns], axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    tree = cKDTree(np.asarray(measured)[:, columns] / scale)
    distance, _ = tree.query(workspace[:, columns] / scale)
    return float(np.mean(distance <= COVERAGE_RADIUS_SD))


#: An identified error is far beyond its tolerance above this many tolerances (it gets a note: :func:`diagnosis`).
FAR_BEYOND_TOLERANCE = 20.0
#: Two parameters the poses cannot tell apart: the correlation of their estimates above this.
CORRELATED = 0.99
#: An identified error is well determined when it is this many standard errors from zero.
DETERMINED_SE = 3.0


def correlated_pairs(covariance: np.ndarray, names: tuple, limit: float = CORRELATED) -> list:
    """``[(name, name, correlation)]`` of the parameters whose estimates correlate beyond
    ``limit`` (in magnitude), the strongest first."""
    sd = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = covariance / np.outer(sd, sd)
    i, j = np.triu_indices(len(sd), 1)
    keep = np.isfinite(corr[i, j]) & (np.abs(corr[i, j]) > limit)
    order = np.argsort(-np.abs(corr[i, j][keep]))
    return [(names[a], names[b], float(corr[a, b])) for a, b in zip(i[keep][order], j[keep][order])]


def diagnosis(result: Any, start: Any, identified: np.ndarray) -> list:
    """Notes naming the cause of identified errors far beyond the tolerances (``identified``: the
    identifiable part of the errors from the start's, mm): poorly determined by these poses (their
    standard errors as large; the pairs the poses cannot tell apart named), or well determined, so
    likely a start geometry that is not this robot's, before an offset, units or a frame."""
    from ucr3core import PARAM_NAMES

    se = np.asarray(result.standard_errors, dtype=float)
    far = [k for k, t in enumerate(start.tolerances) if t > 0 and abs(identified[k]) > FAR_BEYOND_TOLERANCE * t]
    if not far:
        return []
    shown = lambda ks: ", ".join(f"{PARAM_NAMES[k]} {identified[k]:+.3g} mm ({abs(identified[k]) / start.tolerances[k]:.0f} x its tolerance)" for k in ks[:4])  # noqa: E731
    loose = [k for k in far if not (np.isfinite(se[k]) and abs(identified[k]) > DETERMINED_SE * se[k])]
    firm = [k for k in far if k not in loose]
    notes = []
    if loose:
        pairs = correlated_pairs(result.covariance, PARAM_NAMES) if result.covariance is not None else []
        told = "; ".join(f"{a} and {b} cannot be told apart by these poses (correlation {c:+.3f})" for a, b, c in pairs[:3])
        notes.append(
            f"identified errors far beyond the tolerances but not determined by these poses ({shown(loose)}; their standard errors are "
            f"as large{': ' + told if told else ''}): the pose set, not the data, is the cause; measure poses spread over the workspace (select_poses)"
        )
    if firm:
        notes.append(
            f"identified errors far beyond the tolerances and well determined ({shown(firm)}): this robot is likely not the start "
            "geometry (give its own with --geometry or [geometry] file); else check the measurements for an offset, wrong units or the wrong frame"
        )
    return notes


#: The median of the norm of a 3-D standard normal vector (a chi distribution of 3 degrees of freedom).
CHI3_MEDIAN = 1.5381722


def robust_outliers(e: np.ndarray, threshold: float) -> np.ndarray:
    """The rows whose residual norm ``e`` (N,) (``inf``: not assembled) exceeds ``threshold``
    robust standard deviations, the worst first: ``e_k / s > threshold`` with ``s = median(e) /
    CHI3_MEDIAN`` the per-component noise the residuals themselves give (robust to the outliers)."""
    s = float(np.median(e[np.isfinite(e)])) / CHI3_MEDIAN if np.isfinite(e).any() else 0.0
    over = np.flatnonzero(e > threshold * s) if s > 0 else np.flatnonzero(~np.isfinite(e))
    return over[np.argsort(-e[over], kind="stable")]


def position_residuals(geometry: Any, lengths: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """The position residual norms (N,) of measured poses from ``geometry``, mm (``inf`` where it does not assemble)."""
    model, ok = forward_kinematics(geometry, lengths, measured)
    return np.where(ok, np.linalg.norm(model[:, :3] - measured[:, :3], axis=1), np.inf)


def outliers(geometry: Any, lengths: np.ndarray, measured: np.ndarray, threshold: float) -> np.ndarray:
    """The measured poses beyond ``threshold`` robust standard deviations of their position
    residual from ``geometry`` (:func:`robust_outliers`), the worst first."""
    return robust_outliers(position_residuals(geometry, lengths, measured), threshold)


#: The outlier rule drops at most this share of the fitted rows (beyond, the data or the model are wrong, not a few rows).
MAX_OUTLIER_SHARE = 0.1


def drop_outliers(
    fit: Callable[[np.ndarray], Any], first: Any, n_rows: int, residuals: Callable[[Any, np.ndarray], np.ndarray], threshold: float, *, minimum: int
) -> tuple[Any, list]:
    """The outlier rule (``calibration.outlier_threshold``): from the ``first`` fit, drop the
    worst row beyond ``threshold`` robust standard deviations (:func:`robust_outliers` of
    ``residuals(fit, kept indices)``, each row's residual norm in units of its own noise) and
    refit, ``fit(kept indices)``, one row at a time (an outlier pulls a fit toward itself, so
    that good rows look bad beside it), until none is left, :data:`MAX_OUTLIER_SHARE` of the
    ``n_rows`` are gone, or ``minimum`` would not remain: ``(the fit that stands, dropped indices in order)``."""
    result, dropped = first, list[int]()
    while len(dropped) < MAX_OUTLIER_SHARE * n_rows:
        kept = np.setdiff1d(np.arange(n_rows), dropped)
        worst = robust_outliers(residuals(result, kept), threshold)
        if not len(worst) or len(kept) - 1 < minimum:
            break
        dropped.append(int(kept[worst[0]]))
        result = fit(np.setdiff1d(np.arange(n_rows), dropped))
    return result, dropped
