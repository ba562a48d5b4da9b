"""The linear step of a tolerance design (:class:`LinearModel`).

Under the linear model (eq. 15-19) the mean squared position error over
the workspace is ``sum_i w_i t_i^2`` with ``w_i = A_i f_i^2`` (``A_i`` the workspace mean of
the squared position rows of ``T_R`` in column ``i``, ``f_i`` the standard deviation per unit
tolerance of its distribution; for the orientation angle the rows of the small rotation vector,
eq. 22, in deg). The least cost for a given budget satisfies the Lagrange
conditions ``c_i'(t_i) + 2 lambda w_i t_i = 0`` within the bounds (every model above is convex,
so each ``t_i(lambda)`` is unique and falls as ``lambda`` grows); ``lambda`` is found by bisection
so that the linear model's statistic equals a goal. For an RMS target and the reciprocal cost
this is the closed form ``t_i ∝ (k_i r_i / w_i)^(1/3)``. With a process table the least-cost
choice for a budget ``sum w_i t_i^2 <= B`` is an integer program (binary ``x_ip``, one process
per parameter); for a percentile metric ``B`` is found by bisection so that the linear
statistic of the choice is at most the goal.
"""

import functools
from dataclasses import dataclass

import numpy as np

from ..mechanism.constants import N_PARAMS
from ..mechanism.error_model import error_jacobian
from ..mechanism.geometry import Geometry
from ..mechanism.quaternions import angle_jacobian_from_quaternion_error
from ..options import Distribution
from ..uncertainty.distributions import error_std, errors_from_uniform, resolve_distributions
from .costs import CostModel, ProcessTable, lagrange_tolerances


def metric_unit(metric: str) -> str:
    """The unit of a design metric.

    Parameters
    ----------
    metric : str, one of :data:`DESIGN_METRICS`

    Returns
    -------
    str
        ``"deg"`` for an orientation statistic, else ``"mm"``.
    """
    return "deg" if metric.startswith("orientation") else "mm"


@dataclass(frozen=True)
class LinearModel:
    """The linear model of a design over a workspace: the position rows of ``T_R`` (M, 3, 23),
    mm per mm, the rows of the small rotation vector ``A`` (M, 3, 23), deg per mm (eq. 22),
    their budget weights ``w`` and ``w_orientation`` (23,), the standard deviation per unit
    tolerance ``f`` (23,), and common uniforms ``U`` (K, 23) for its percentiles."""

    T: np.ndarray
    w: np.ndarray
    f: np.ndarray
    kinds: tuple
    U: np.ndarray
    A: np.ndarray
    w_orientation: np.ndarray

    @classmethod
    def of(
        cls, geometry: Geometry, nominal_poses: np.ndarray, distribution: "Distribution | dict[str, Distribution]", n_linear: int, rng: np.random.Generator
    ) -> "LinearModel":
        T_R = error_jacobian(geometry, nominal_poses)
        T = T_R[:, :3]
        A = np.degrees(angle_jacobian_from_quaternion_error(np.asarray(nominal_poses)[:, 3:]) @ T_R[:, 3:])
        kinds = tuple(resolve_distributions(distribution))
        f = error_std(kinds, np.ones(N_PARAMS))
        weights = lambda rows: np.mean(np.sum(rows**2, axis=1), axis=0) * f**2  # noqa: E731
        return cls(T, weights(T), f, kinds, rng.random((n_linear, N_PARAMS)), A, weights(A))

    @functools.cached_property
    def Z(self) -> np.ndarray:
        """The common draws ``U`` as errors per unit tolerance, (K, 23)."""
        return errors_from_uniform(self.U, self.kinds, np.ones(N_PARAMS))

    def weights(self, metric: str) -> np.ndarray:
        """The budget weights of the metric's error magnitude: its mean square is ``sum w t^2``."""
        return self.w_orientation if metric.startswith("orientation") else self.w

    def value(self, t: np.ndarray, metric: str) -> float:
        """The ``metric`` (:data:`DESIGN_METRICS`) at tolerances ``t`` under the linear model, mm or deg."""
        magnitude, statistic = metric.split("_", 1)
        if statistic == "rms":
            return float(np.sqrt(np.sum(self.weights(metric) * t**2)))
        rows = self.A if magnitude == "orientation" else self.T
        dE = self.Z * t  # (K, 23): the errors scale with the tolerance
        M = len(rows)
        err = np.linalg.norm((dE @ rows.reshape(M * 3, N_PARAMS).T).reshape(len(dE), M, 3), axis=-1)  # (K, M): one BLAS product
        if statistic == "max_p95":
            return float(np.max(np.percentile(err, 95.0, axis=0)))
        return float(np.percentile(err, float(statistic[1:])))

    def design(self, cost: "CostModel | ProcessTable", goal: float, metric: str, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """The least-cost tolerances whose linear ``metric`` is ``goal`` (bisection on the multiplier,
        geometric); the tightest (``lower``) when even they miss it. A :class:`ProcessTable`
        chooses its processes instead (:meth:`ProcessTable.design`; ``lower``, ``upper`` are its own)."""
        if isinstance(cost, ProcessTable):
            return cost.design(self, goal, metric)
        w = self.weights(metric)
        a, b = 1e-12, 1e12
        if self.value(lagrange_tolerances(cost, w, b, lower, upper), metric) > goal:
            return lower.copy()
        for _ in range(80):
            mid = np.sqrt(a * b)
            if self.value(lagrange_tolerances(cost, w, mid, lower, upper), metric) > goal:
                a = mid
            else:
                b = mid
        return lagrange_tolerances(cost, w, b, lower, upper)
