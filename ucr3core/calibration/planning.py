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
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.error_model import error_jacobian
from ..mechanism.geometry import Geometry
from .measurement import DEFAULT_NOISE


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


def _information(T: np.ndarray, w: np.ndarray) -> np.ndarray:
    return np.einsum("kip,i,kiq->pq", T, w * w, T)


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
    if not 1 <= int(n) <= len(candidates):
        raise ValueError(f"The 'n' argument must be in [1, {len(candidates)}] (the candidates); got {n!r}")
    T = error_jacobian(geometry, candidates)  # (M, 6, 23)
    Tw = error_jacobian(geometry, workspace)[:, :3]
    A = np.einsum("kip,kiq->pq", Tw, Tw) / len(workspace)
    w = np.array([1 / noise[0]] * 3 + [1 / noise[1]] * 3)
    prior = np.diag(1.0 / np.where(geometry.tolerances > 0, 10 * geometry.tolerances, 1.0) ** 2)

    def rms(information: np.ndarray) -> float:
        return float(np.sqrt(max(np.trace(A @ np.linalg.inv(prior + information)), 0.0)))

    Minv = np.linalg.inv(prior)
    Wt = T * w[:, None]  # whitened rows
    chosen: list[int] = []
    free = np.ones(len(candidates), dtype=bool)
    for _ in range(int(n)):
        B = Wt @ Minv  # (M, 6, 23)
        S = np.eye(6) + np.einsum("kip,kjp->kij", B, Wt)
        G = np.einsum("kip,pq,kjq->kij", B, A, B)
        gain = np.einsum("kii->k", np.linalg.solve(S, G))
        gain[~free] = -np.inf
        c = int(np.argmax(gain))
        chosen.append(c)
        free[c] = False
        Minv = Minv - B[c].T @ np.linalg.solve(S[c], B[c])
    gen = np.random.default_rng(rng)
    random = [rms(_information(T[gen.choice(len(candidates), int(n), replace=False)], w)) for _ in range(n_random)]
    return PosePlan(np.array(chosen), rms(_information(T[chosen], w)), float(np.median(random)))
