"""The streaming statistics of a tolerance study, batch by batch (:class:`StudyAccumulator`): per
pose the moments and histograms of each error magnitude and the workspace's by jackknife group
(:class:`MagnitudeStats`), the share that does not assemble, the kept errors; the linear
model of eq. (19) they are set up from (:func:`linear_model`). :mod:`.montecarlo` runs the study.
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import N_PARAMS
from ..mechanism.fk_constants import FK_CONVERGED, FK_NO_ASSEMBLY, FK_STROKE
from ..mechanism.perturbed import StudyGrid
from ..mechanism.quaternions import (
    angle_jacobian_from_quaternion_error,
    quaternion_conjugate,
    quaternion_product,
    rotation_angle,
)
from .error_rows import ControlledMean, WorkspaceErrors
from .intervals import LEVEL, proportion_interval
from .stats import ErrorSummary, Moments, Quantiles, batch_kernels, error_summary

#: Histogram range of the percentiles, in linear-model standard deviations.
RANGE_SIGMAS = 12.0
#: No pose's histogram range falls below this fraction of the largest (a pose whose linear
#: deviation is nearly zero still gets a range that holds its nonlinear errors' bulk).
MIN_RANGE_FRACTION = 1e-3


def pose_errors(poses: np.ndarray, ok: np.ndarray, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The errors of ``poses`` (B, M, 7) from ``nominal`` (M, 7) where ``ok`` (B, M), zero
    elsewhere: components (B, M, 6), position norm (B, M) mm, orientation angle (B, M) deg."""
    kernels = batch_kernels()
    if kernels is not None:
        return kernels.pose_errors(np.ascontiguousarray(poses), np.ascontiguousarray(ok), np.ascontiguousarray(nominal))
    poses = np.where(ok[..., None], poses, nominal)
    dp = poses[..., :3] - nominal[..., :3]
    dq = poses[..., 4:] - nominal[..., 4:]
    rel = quaternion_product(quaternion_conjugate(nominal[..., 3:]), poses[..., 3:])
    return np.concatenate([dp, dq], axis=-1), np.linalg.norm(dp, axis=-1), np.degrees(rotation_angle(rel))


@dataclass(frozen=True)
class LinearStd:
    """The linear model of a study: eq. (19) per pose and component, and the
    linear standard deviations of the position norm (mm) and the angle (deg)."""

    std: np.ndarray  # (M, 6)
    angle_rows: np.ndarray  # (M, 3, 23): the rotation angle rows of T_R
    position: np.ndarray  # (M,)
    angle: np.ndarray  # (M,)


def linear_model(grid: StudyGrid, sigma: np.ndarray) -> "LinearStd":
    T_R = grid.T_R
    angle_rows = angle_jacobian_from_quaternion_error(grid.nominal[:, 3:]) @ T_R[:, 3:]
    return LinearStd(
        std=np.sqrt(np.sum((T_R * sigma) ** 2, axis=-1)),
        angle_rows=angle_rows,
        position=np.sqrt(np.sum((T_R[:, :3] * sigma) ** 2, axis=(-2, -1))),
        angle=np.degrees(np.sqrt(np.sum((angle_rows * sigma) ** 2, axis=(-2, -1)))),
    )


def histogram_ranges(linear_std: ArrayLike) -> tuple[np.ndarray, float]:
    """The histogram ranges of an error magnitude from its linear standard deviation at
    each pose: pose ``k``'s ``RANGE_SIGMAS`` times its own (at least MIN_RANGE_FRACTION of
    the largest), so its percentiles are resolved to 12 / 4096 = 0.3 % of that deviation;
    the workspace's ``RANGE_SIGMAS`` times the largest. Returns ``(upper (M,), workspace)``."""
    std = np.nan_to_num(np.asarray(linear_std, dtype=float), nan=0.0, posinf=0.0)  # a pose without a linear deviation gets the floor
    top = max(float(np.max(std, initial=0.0)), 1e-300)
    return RANGE_SIGMAS * np.maximum(std, MIN_RANGE_FRACTION * top), RANGE_SIGMAS * top


class MagnitudeStats:
    """An error magnitude (position norm or orientation angle): per-pose moments and
    histograms, and the workspace's, by group (:class:`~ucr3core.uncertainty.error_rows.WorkspaceErrors`);
    with ``rows`` (M, 3, 23), the linear model's rows of the magnitude's vector, the mean
    square over the workspace gets the squared norm of the linear prediction as a control
    variate (:class:`~ucr3core.uncertainty.error_rows.ControlledMean`), whose mean at each pose is the
    linear variance (eq. 19: ``linear_std ** 2``)."""

    def __init__(self, linear_std: np.ndarray, pose_group: np.ndarray, rows: np.ndarray | None = None, sigma: np.ndarray | None = None) -> None:
        upper, workspace_upper = histogram_ranges(linear_std)
        self.moments = Moments(len(upper))
        self.quantiles = Quantiles(len(upper), upper)
        self.workspace = WorkspaceErrors(workspace_upper, pose_group)
        self.pose_group = pose_group
        if rows is not None:
            H = self.workspace.layout.n_pose_groups
            gram = np.einsum("mjk,mjl->mkl", rows, rows)  # (M, 23, 23)
            quadratic = np.zeros((H, N_PARAMS, N_PARAMS))
            np.add.at(quadratic, pose_group, gram)
            mu = np.bincount(pose_group, np.einsum("mkk,k->m", gram, np.asarray(sigma) ** 2), minlength=H)
            self.workspace.control = ControlledMean(quadratic, mu, np.bincount(pose_group, minlength=H))

    def add(self, x: np.ndarray, ok: np.ndarray, first_sample: int, dE: np.ndarray | None = None) -> None:
        self.moments.add(x, ok)
        self.quantiles.add(x, ok)
        self.workspace.add(x, ok, first_sample)
        control = self.workspace.control
        if control is not None:
            assert dE is not None, "a magnitude with a control variate takes each batch's errors"
            kernels = batch_kernels()
            H = control.layout.n_pose_groups
            if kernels is not None:
                y, n_ok = kernels.group_squares(np.ascontiguousarray(x), np.ascontiguousarray(ok), self.pose_group, H)
            else:
                y = np.stack([np.bincount(self.pose_group, np.where(o, v * v, 0.0), minlength=H) for v, o in zip(x, ok)])
                n_ok = np.stack([np.bincount(self.pose_group, o.astype(float), minlength=H) for o in ok])
            control.add(y, n_ok, dE, first_sample)

    def summary(self, per_pose: bool = True, pose_variance: bool = True, level: float = LEVEL) -> ErrorSummary:
        return error_summary(self.moments, self.quantiles, self.workspace, per_pose, pose_variance, level)


class StudyAccumulator:
    """The streaming statistics of a study, batch by batch."""

    def __init__(
        self,
        m: int,
        linear: "LinearStd",
        pose_group: np.ndarray,
        pose_variance: bool,
        keep_errors: bool = False,
        controls: tuple | None = None,
        level: float = LEVEL,
    ) -> None:
        self.components = Moments((m, 6))
        self.level = level  # of every interval: above 95 % for a study run to a precision (stop_schedule)
        position_rows, angle_rows, sigma = controls if controls else (None, None, None)
        self.position = MagnitudeStats(linear.position, pose_group, position_rows, sigma)
        self.angle = MagnitudeStats(linear.angle, pose_group, angle_rows, sigma)
        self.pose_group = pose_group
        self.pose_variance = pose_variance
        self.layout = self.position.workspace.layout
        self.failed = np.zeros(m, dtype=np.int64)
        self.no_assembly = np.zeros(m, dtype=np.int64)
        self.samples_by_group = np.zeros(self.layout.n_sample_groups, dtype=np.int64)
        self.no_assembly_by_group = np.zeros(self.layout.n_sample_groups, dtype=np.int64)
        self.continued = 0
        self.beyond_stroke = 0
        self.fold_s: list[np.ndarray] = []  # where the motion met the folds
        self.done = 0
        self.kept: tuple[list, list] | None = ([], []) if keep_errors else None  # float32 (B, M) per batch: position, angle

    def add(self, poses: np.ndarray, status: np.ndarray, s: np.ndarray, how: np.ndarray, nominal: np.ndarray, dE: np.ndarray | None = None) -> None:
        """One batch: poses (B, M, 7), status (B, M), fold s (B, M), how (B, M); the batch's
        errors ``dE`` (B, 23) (for the controls)."""
        ok = status == FK_CONVERGED
        no = status == FK_NO_ASSEMBLY
        b = len(ok)
        groups = (self.done + np.arange(b)) % self.layout.n_sample_groups
        self.no_assembly += no.sum(axis=0)
        self.samples_by_group += np.bincount(groups, minlength=len(self.samples_by_group))
        self.no_assembly_by_group += np.bincount(groups, no.sum(axis=1), minlength=len(self.samples_by_group)).astype(np.int64)
        self.beyond_stroke += int(np.count_nonzero(status == FK_STROKE))
        self.continued += int(np.count_nonzero(how))
        self.fold_s.append(s[no])
        comp, pos, ang = pose_errors(poses, ok, nominal)
        self.components.add(comp, np.broadcast_to(ok[..., None], comp.shape))
        self.position.add(pos, ok, self.done, dE)
        self.angle.add(ang, ok, self.done, dE)
        self.failed += (~ok).sum(axis=0)
        self.done += b
        if self.kept is not None:
            for kept, x in zip(self.kept, (pos, ang)):
                kept.append(np.where(ok, x, np.nan).astype(np.float32))

    def no_assembly_rows(self) -> np.ndarray:
        """The share of (sample, pose) pairs that do not assemble, over all pairs (row 0) and
        with each group left out (:class:`~ucr3core.uncertainty.intervals.Layout`)."""
        m = len(self.no_assembly)
        H = self.layout.n_pose_groups
        pairs = self.layout.leave_one_out(self.samples_by_group * m, self.done * np.bincount(self.pose_group, minlength=H))
        no = self.layout.leave_one_out(self.no_assembly_by_group, np.bincount(self.pose_group, self.no_assembly, minlength=H))
        return np.divide(no, pairs, out=np.full(len(pairs), np.nan), where=pairs > 0)

    def workspace(self, per_pose: bool = False) -> tuple[dict, dict, ErrorSummary, ErrorSummary]:
        """The workspace statistics ``{name: value}`` and their intervals ``{name: (low, high)}``
        (position, orientation, p_no_assembly), and the summaries of both magnitudes."""
        pos = self.position.summary(per_pose, self.pose_variance, self.level)
        ang = self.angle.summary(per_pose, self.pose_variance, self.level)
        values, ci = {}, {}
        for prefix, summary in (("position", pos), ("orientation", ang)):
            values.update({f"{prefix}_{k}": v for k, v in summary.workspace.items()})
            ci.update({f"{prefix}_{k}": v for k, v in summary.workspace_ci.items()})
        rows = self.no_assembly_rows()
        m = len(self.no_assembly)
        units = min(self.done, m) if self.pose_variance else self.done
        values["p_no_assembly"] = float(rows[0])
        ci["p_no_assembly"] = proportion_interval(rows, int(self.no_assembly.sum()), self.done * m, units, self.layout, self.pose_variance, self.level)
        return values, ci, pos, ang

    def replicate_rows(self) -> dict:
        """``{statistic name: (1 + G + H,)}``: each workspace statistic with an interval, over
        all pairs and with each group left out (:class:`~ucr3core.uncertainty.intervals.Layout`)."""
        out = {}
        for prefix, mag in (("position", self.position), ("orientation", self.angle)):
            rows = mag.workspace.replicates()
            out.update({f"{prefix}_{k}": v for k, v in rows.items() if k != "n"})
        out["p_no_assembly"] = self.no_assembly_rows()
        return out

    def record(self, i: int) -> dict:
        """The history record after batch ``i``: the workspace statistics with their 95 %
        intervals (``<name>_ci_low``, ``<name>_ci_high``) and the p95 position error of each
        pose (M,), mm."""
        values, ci, _, _ = self.workspace()
        out = {"iteration": i, "n_samples": int(self.done), "n_failed": int(self.failed.sum())}
        for name, v in values.items():
            out[name] = v
            if name in ci:
                out[f"{name}_ci_low"], out[f"{name}_ci_high"] = ci[name]
        out["position_p95_per_pose"] = self.position.quantiles.percentiles(qs=(95,))[95]
        return out
