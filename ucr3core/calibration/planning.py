"""Which poses to measure: the ``n`` candidate poses whose measurement leaves the smallest
predicted position error over the workspace (an I-optimal design, the criterion of
:func:`~ucr3core.predict_accuracy`), chosen greedily.

With the measurements of the poses chosen so far, the identified errors' covariance is ``M^-1``,
``M = P + sum_k T_k^T W T_k`` (``T_k`` the error transmission matrix of eq. 12-14 at pose ``k``,
``W`` the noise weights, ``P`` a weak prior of ten tolerances so that ``M`` is invertible from the
first pose on); the workspace's mean squared position error is ``trace(A M^-1)``, ``A`` the mean
of ``T_j^T T_j`` (position rows) over workspace poses ``j``. Each step adds the candidate that
lowers it most (a rank-6 Woodbury update: ``trace(S_c^-1 B_c A B_c^T)``, ``B_c = T_c M^-1``,
``S_c = W^-1 + B_c T_c^T``).

:func:`plan_tracker_poses` does the same for a laser tracker: each pose's rows are its targets'
points (:func:`~ucr3core.calibration.tracker_model.tracker_jacobian`, 3 K rows over the extended
parameters: the structure, the registration and the offsets), and the criterion is the mean
squared error of the target points over the workspace (:func:`~ucr3core.predict_target_accuracy`'s).
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.error_model import error_jacobian
from ..mechanism.geometry import Geometry
from .measurement import DEFAULT_NOISE
from .tracker_model import DEFAULT_POSITION_SIGMA

if TYPE_CHECKING:
    from .tracker_model import TrackerSetup

#: The plan's weak prior, in tolerances of each structure parameter (and of each target offset).
PRIOR_TOLERANCES = 10.0
#: The tracker plan's weak prior on the registration: translation (mm) and rotation (rad) of a roughly placed tracker.
REGISTRATION_PRIOR = (1000.0, 1.0)


@dataclass(frozen=True)
class PosePlan:
    """The poses :func:`plan_poses` chose.

    Attributes
    ----------
    indices : ndarray of int, shape (n,)
        Into the candidates, in the order chosen.
    predicted_rms_position : float
        The predicted RMS position error over the workspace after measuring them, mm.
    random_rms_position : float
        The same for ``n`` candidates drawn at random (the median over ``n_random`` draws), mm.
    """

    indices: np.ndarray
    predicted_rms_position: float
    random_rms_position: float


def plan_poses(
    geometry: Geometry,
    candidates: ArrayLike,
    workspace: ArrayLike,
    n: int,
    *,
    noise: tuple[float, float] = DEFAULT_NOISE,
    n_random: int = 5,
    rng: np.random.Generator | int | None = 0,
) -> PosePlan:
    """Choose ``n`` of the ``candidates`` poses (M, 7) of ``geometry`` to measure, for the smallest
    predicted position error over the ``workspace`` poses (W, 7) (module docstring).

    Parameters
    ----------
    geometry : Geometry
        The geometry the poses are of (the nominal one, before calibrating).
    candidates : array-like, shape (M, 7)
        Poses that can be measured (a workspace sample), mm and unit quaternions, base frame.
    workspace : array-like, shape (W, 7)
        Poses where the robot will work: the prediction is over them.
    n : int
        Poses to choose, 1 to M.
    noise : (float, float)
        The measurement noise: position (mm) and each quaternion component.
    n_random, rng
        Random sets of ``n`` candidates to compare with (:attr:`PosePlan.random_rms_position`).

    Returns
    -------
    PosePlan
    """
    candidates, workspace = np.asarray(candidates, dtype=float), np.asarray(workspace, dtype=float)
    _check_n(n, len(candidates))
    T = error_jacobian(geometry, candidates)  # (M, 6, 23)
    Tw = error_jacobian(geometry, workspace)[:, :3]
    A = np.einsum("kip,kiq->pq", Tw, Tw) / len(workspace)
    w = np.array([1 / noise[0]] * 3 + [1 / noise[1]] * 3)
    prior = 1.0 / np.where(geometry.tolerances > 0, PRIOR_TOLERANCES * geometry.tolerances, 1.0) ** 2
    return _greedy(T * w[:, None], A, prior, int(n), n_random, rng)


def plan_tracker_poses(
    geometry: Geometry,
    setup: "TrackerSetup",
    candidates: ArrayLike,
    workspace: ArrayLike,
    n: int,
    *,
    sigma: float = DEFAULT_POSITION_SIGMA,
    target_tolerance: float = 1.0,
    n_random: int = 5,
    rng: np.random.Generator | int | None = 0,
) -> PosePlan:
    """Choose ``n`` of the ``candidates`` poses (M, 7) of ``geometry`` at which a laser tracker is
    to measure the targets of ``setup``, for the smallest predicted error of the target points
    over the ``workspace`` poses (W, 7) (module docstring).

    Parameters
    ----------
    geometry : Geometry
        The geometry the poses are of (the nominal one, before calibrating).
    setup : TrackerSetup
        The targets (their approximate offsets) and a registration; the criterion does not depend
        on where the tracker stands (``TrackerSetup.identity`` will do).
    candidates : array-like, shape (M, 7)
        Poses that can be measured, mm and unit quaternions, base frame.
    workspace : array-like, shape (W, 7)
        Poses where the robot will work.
    n : int
        Poses to choose, 1 to M.
    sigma : float
        Each target point's position uncertainty, mm.
    target_tolerance : float
        How well the offsets are known before, mm (the weak prior: :data:`PRIOR_TOLERANCES` of it).
    n_random, rng
        Random sets of ``n`` candidates to compare with (:attr:`PosePlan.random_rms_position`).

    Returns
    -------
    PosePlan
        Its RMS figures are of the target points, mm.
    """
    from .tracker_model import tracker_jacobian

    candidates, workspace = np.asarray(candidates, dtype=float), np.asarray(workspace, dtype=float)
    _check_n(n, len(candidates))
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"The 'sigma' argument must be a positive position uncertainty in mm; got {sigma!r}")
    J = tracker_jacobian(geometry, candidates, setup)  # (M, K, 3, P)
    M, K, _, P = J.shape
    Jw = tracker_jacobian(geometry, workspace, setup).reshape(-1, 3, P)
    A = np.einsum("kip,kiq->pq", Jw, Jw) / len(Jw)
    structure = np.where(geometry.tolerances > 0, PRIOR_TOLERANCES * geometry.tolerances, 1.0)
    rest = np.full(P - len(structure) - 6, PRIOR_TOLERANCES * float(target_tolerance))  # the offsets (and any mounts)
    scale = np.r_[structure, [REGISTRATION_PRIOR[0]] * 3, [REGISTRATION_PRIOR[1]] * 3, rest]
    return _greedy(J.reshape(M, 3 * K, P) / sigma, A, 1.0 / scale**2, int(n), n_random, rng)


def _check_n(n: int, m: int) -> None:
    if not 1 <= int(n) <= m:
        raise ValueError(f"The 'n' argument must be in [1, {m}] (the candidates); got {n!r}")


def _greedy(Wt: np.ndarray, A: np.ndarray, prior: np.ndarray, n: int, n_random: int, rng: np.random.Generator | int | None) -> PosePlan:
    """The greedy I-optimal choice of ``n`` candidates from their whitened rows ``Wt`` (M, r, P),
    the criterion ``trace(A M^-1)`` and the prior's information ``prior`` (P,) (module docstring)."""
    r = Wt.shape[1]

    def rms(rows: np.ndarray) -> float:
        information = np.diag(prior) + np.einsum("kip,kiq->pq", rows, rows)
        return float(np.sqrt(max(np.trace(A @ np.linalg.inv(information)), 0.0)))

    Minv = np.diag(1.0 / prior)
    chosen: list[int] = []
    free = np.ones(len(Wt), dtype=bool)
    for _ in range(n):
        B = Wt @ Minv  # (M, r, P)
        S = np.eye(r) + np.einsum("kip,kjp->kij", B, Wt)
        G = np.einsum("kip,kjp->kij", B @ A, B)  # B A B^T, two products (not one three-operand sum)
        gain = np.einsum("kii->k", np.linalg.solve(S, G))
        gain[~free] = -np.inf
        c = int(np.argmax(gain))
        chosen.append(c)
        free[c] = False
        Minv = Minv - B[c].T @ np.linalg.solve(S[c], B[c])
    gen = np.random.default_rng(rng)
    random = [rms(Wt[gen.choice(len(Wt), n, replace=False)]) for _ in range(n_random)]
    return PosePlan(np.array(chosen), rms(Wt[chosen]), float(np.median(random)))
