"""Which parameters matter, over the workspace (:class:`Importance`): the paper's eq. (21)
percentages, the linear variance shares of the position and orientation errors, and the Sobol
indices of the position error under the nonlinear model (:func:`position_sobol`, estimated as
:mod:`.sobol` does), each with its interval over the pose groups.
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..mechanism.constants import N_PARAMS, PARAM_NAMES
from ..mechanism.fk_constants import FK_CONVERGED
from ..mechanism.perturbed import StudyGrid, solve_perturbed
from ..options import Backend
from .distributions import error_std, scipy_distribution
from .intervals import jackknife_interval, pose_share_rows
from .sensitivity import local_sensitivity
from .sobol import sobol_indices


@dataclass(frozen=True)
class Importance:
    """Importance of the 23 parameters in a tolerance study, each (23,) in
    eq. (13) order (:data:`~ucr3core.PARAM_NAMES`).

    Attributes
    ----------
    paper : ndarray, shape (23,)
        The paper's sensitivity percentages (eq. 21) over the study's poses, as
        fractions (independent of the tolerances); ``paper_ci`` (23, 2) their intervals over the
        sampling of the poses.
    variance_share, variance_share_orientation : ndarray, shape (23,)
        Share of each parameter in the workspace-integrated variance of the
        position error (and of the orientation angle) of the linear model:
        ``sum(T_R^2 sigma^2)`` normalised; 0 for a zero tolerance.
    sobol_first, sobol_total : ndarray, shape (23,)
        First- and total-order Sobol indices of the position error (nonlinear
        model); NaN when not estimated, 0 for a zero tolerance.
    sobol_first_ci, sobol_total_ci : ndarray, shape (23, 2)
        Their bootstrap 95 % intervals ``(low, high)``.
    variance_share_ci, variance_share_orientation_ci : ndarray, shape (23, 2)
        The 95 % intervals of the variance shares over the sampling of the poses
        (a grouped jackknife, :mod:`~ucr3core.uncertainty.intervals`; zero width for a task's poses).
    """

    paper: np.ndarray
    variance_share: np.ndarray
    variance_share_orientation: np.ndarray
    sobol_first: np.ndarray
    sobol_first_ci: np.ndarray
    sobol_total: np.ndarray
    sobol_total_ci: np.ndarray
    variance_share_ci: np.ndarray = field(default_factory=lambda: np.full((N_PARAMS, 2), np.nan))
    variance_share_orientation_ci: np.ndarray = field(default_factory=lambda: np.full((N_PARAMS, 2), np.nan))
    paper_ci: np.ndarray = field(default_factory=lambda: np.full((N_PARAMS, 2), np.nan))

    def share_metrics(self) -> dict:
        """``{"share_<parameter>": share, "share_<parameter>_ci_low": .., "share_<parameter>_ci_high": ..}``
        of the position error's variance shares, as a results table holds them."""
        out = {}
        for name, share, (lo, hi) in zip(PARAM_NAMES, self.variance_share, self.variance_share_ci):
            out[f"share_{name}"], out[f"share_{name}_ci_low"], out[f"share_{name}_ci_high"] = float(share), float(lo), float(hi)
        return out

    def to_frame(self) -> Any:
        """A ``pandas.DataFrame`` indexed by parameter name, one column per
        index (the intervals as ``*_low`` and ``*_high`` columns)."""
        import pandas as pd

        columns = {}
        for name in ("paper", "variance_share", "variance_share_orientation", "sobol_first", "sobol_total"):
            columns[name] = getattr(self, name)
            if name != "paper":
                ci = getattr(self, f"{name}_ci")
                columns[f"{name}_low"], columns[f"{name}_high"] = ci[:, 0], ci[:, 1]
        return pd.DataFrame(columns, index=pd.Index(PARAM_NAMES, name="parameter"))


def variance_shares(per_pose: np.ndarray, acc: Any) -> tuple[np.ndarray, np.ndarray]:
    """The shares (23,) of per-pose contributions (M, 23) and their intervals (23, 2) over the
    sampling of the poses (the error samples do not enter them)."""
    lay = acc.layout
    rows = pose_share_rows(per_pose, acc.pose_group, lay)
    if not acc.pose_variance:
        return rows[0], np.stack([rows[0], rows[0]], axis=-1)
    lo, hi, _ = jackknife_interval(rows, lay, pose_variance=True, level=acc.level)
    zero = rows[0] == 0  # a zero tolerance: no share, no interval width
    return rows[0], np.stack([np.where(zero, 0.0, np.maximum(lo, 0.0)), np.where(zero, 0.0, np.minimum(hi, 1.0))], axis=-1)


def parameter_importance(
    grid: StudyGrid,
    ang_rows: np.ndarray,
    sigma: np.ndarray,
    tol: np.ndarray,
    kinds: tuple,
    sobol_samples: int,
    sobol_poses: int,
    rng: np.random.Generator,
    backend: Backend,
    acc: Any,
) -> Importance:
    T_R = grid.T_R
    paper, paper_ci = variance_shares(local_sensitivity(grid.geometry, grid.nominal), acc)  # eq. (21) over the poses, equal weights
    share, share_ci = variance_shares(np.sum((T_R[:, :3] * sigma) ** 2, axis=1), acc)
    share_ang, share_ang_ci = variance_shares(np.sum((ang_rows * sigma) ** 2, axis=1), acc)
    first = np.full(N_PARAMS, np.nan)
    total = np.full(N_PARAMS, np.nan)
    first_ci = np.full((N_PARAMS, 2), np.nan)
    total_ci = np.full((N_PARAMS, 2), np.nan)
    active = np.flatnonzero(tol > 0)
    if sobol_samples and active.size:
        s = position_sobol(grid, tol, kinds, active, int(sobol_samples), sobol_poses, rng, backend)
        for out in (first, total, first_ci, total_ci):
            out[...] = 0.0
        first[active], total[active], first_ci[active], total_ci[active] = s.first, s.total, s.first_ci, s.total_ci
    return Importance(paper.astype(float), share, share_ang, first, first_ci, total, total_ci, share_ci, share_ang_ci, paper_ci)


def position_sobol(grid: StudyGrid, tol: np.ndarray, kinds: tuple, active: np.ndarray, n: int, n_poses: int, rng: np.random.Generator, backend: Backend) -> Any:
    """Sobol indices of the position error (nonlinear model) of the ``active`` parameters.

    Outputs are the three position-error components at ``n_poses`` evenly
    spread workspace poses; the indices of each output are combined with
    weights proportional to its (linear-model) variance, which makes them the
    indices of the summed variance over the poses, comparable with the
    variance share.
    """
    m = len(grid.lengths)
    rows = np.unique(np.linspace(0, m - 1, min(n_poses, m)).round().astype(int))
    sub = grid.subset(rows)
    P, T = sub.nominal, sub.T_R

    def func(x: np.ndarray) -> np.ndarray:
        dE = np.zeros((x.shape[1], N_PARAMS))
        dE[:, active] = x.T
        poses, status, _s, _how = solve_perturbed(sub, dE, backend=backend)
        ok = status == FK_CONVERGED
        lin = np.einsum("mjk,bk->bmj", T[:, :3], dE)
        d = np.where(ok[..., None], poses[..., :3] - P[..., :3], lin)  # a failed solve gets its linear value
        return d.reshape(x.shape[1], -1).T

    dists = [scipy_distribution(kinds[i], tol[i]) for i in active]
    indices = sobol_indices(func, dists, n, rng)
    sigma = error_std(kinds, tol)
    return indices.combined(np.sum((T[:, :3] * sigma) ** 2, axis=-1).ravel())
