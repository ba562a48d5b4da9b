"""Statistical sensitivity model (paper Section 1.4, eq. 15-21).

With independent, zero-mean parameter errors of standard deviations
``sigma_i`` (the Table 1 tolerances), the pose error ``dE_S = T_R dE_R`` has
per-component standard deviations ``sqrt(sum_i T_Rji^2 sigma_i^2)`` and the
scalar of eq. (19)

.. math:: \\sigma(\\delta E_S) = \\sqrt{\\sum_{i=1}^{23} \\sum_{j=1}^{6} T_{Rji}^2 \\sigma_i^2}

Eq. (20) integrates the column norm of ``T_R`` over the workspace volume and
eq. (21) normalises:

.. math:: \\tau_{Ri} = \\int_V \\sqrt{\\sum_{j=1}^6 T_{Rji}^2}\\, dv, \\qquad
          \\bar\\tau_{Ri} = \\tau_{Ri} / \\sum_k \\tau_{Rk}

(eq. 20 is printed with the indices of ``T_R`` swapped). Two definitions of the
column norm are offered:

``"paper"``
    The paper's mixed-unit sum over ``[dx_E, dy_E, dz_E]`` (mm per mm) and
    ``[dq1, dq2, dq3]`` (per mm).
``"unit"``
    Unit-consistent: the orientation error is converted to a small rotation
    angle (rad) and multiplied by ``orientation_length`` (mm, default the
    nominal end-effector length 220 mm), so every row is a displacement in mm.
"""

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import N_PARAMS
from ..mechanism.error_model import error_jacobian
from ..mechanism.geometry import Geometry, check_errors
from ..mechanism.quaternions import angle_jacobian_from_quaternion_error
from ..mechanism.workspace import Workspace
from ..options import DEFINITIONS, Definition
from ..validation import check_choice


def _check_definition(definition: Any) -> Any:
    check_choice(definition, DEFINITIONS, "definition")


def consistent_error_jacobian(TR: np.ndarray, poses: ArrayLike, orientation_length: float) -> np.ndarray:
    """``T_R`` with its orientation rows as displacements, shape (..., 6, 23).

    Rows 3-5 become ``orientation_length * dtheta`` (mm per mm) with
    ``dtheta`` the small base-frame rotation of ``(dq1, dq2, dq3)``.
    """
    G = angle_jacobian_from_quaternion_error(np.asarray(poses)[..., 3:])
    out = np.array(TR, copy=True)
    out[..., 3:, :] = orientation_length * (G @ TR[..., 3:, :])
    return out


def _jacobian(geometry: Geometry, poses: ArrayLike, definition: Definition, orientation_length: float | None) -> np.ndarray:
    _check_definition(definition)
    TR = error_jacobian(geometry, poses)
    if definition == "unit":
        length = geometry.end_effector_length if orientation_length is None else float(orientation_length)
        if not (np.isfinite(length) and length > 0):
            raise ValueError(f"The 'orientation_length' parameter must be a positive length in mm; got {orientation_length!r}")
        TR = consistent_error_jacobian(TR, poses, length)
    return TR


def _tolerances(geometry: Geometry, tolerances: ArrayLike | None) -> np.ndarray:
    return geometry.tolerances if tolerances is None else check_errors(tolerances, "tolerances")


def pose_error_std(
    geometry: Geometry,
    poses: ArrayLike,
    tolerances: ArrayLike | None = None,
    *,
    total: bool = False,
    definition: Definition = "paper",
    orientation_length: float | None = None,
) -> np.ndarray:
    """Linear-model standard deviation of the pose error (eq. 19).

    Parameters
    ----------
    geometry : Geometry
    poses : array-like, shape (..., 7)
    tolerances : array-like, shape (23,), optional
        Standard deviations ``sigma_i`` of the errors (default: the geometry's,
        Table 1), mm.
    total : bool
        Return the scalar of eq. (19) instead of the six components.
    definition : {"paper", "unit"}
        Orientation rows as quaternion components or as ``length * angle``.
    orientation_length : float, optional
        Length for ``definition="unit"`` (default the nominal ``L_O'E``, 220), mm.

    Returns
    -------
    std : ndarray, shape (..., 6) or (...)
        Per component ``[x_E, y_E, z_E, q1, q2, q3]`` (mm and 1, or all mm
        with ``"unit"``), or the eq. (19) total.
    """
    sigma = _tolerances(geometry, tolerances)
    TR = _jacobian(geometry, poses, definition, orientation_length)
    var = np.sum((TR * sigma) ** 2, axis=-1)
    return np.sqrt(np.sum(var, axis=-1)) if total else np.sqrt(var)


def sensitivity_coefficients(
    geometry: Geometry,
    poses: ArrayLike,
    weights: ArrayLike | None = None,
    *,
    definition: Definition = "paper",
    orientation_length: float | None = None,
    tolerances: ArrayLike | None = None,
) -> np.ndarray:
    """``tau_R`` of eq. (20): the column norms of ``T_R`` integrated over the workspace.

    Parameters
    ----------
    geometry : Geometry
    poses : array-like, shape (M, 7)
        A sample of the workspace (for instance :meth:`Workspace.sample`).
    weights : array-like, shape (M,), optional
        Volume element of each pose (``WorkspaceSample.weights``); by default
        ``1 / M`` each, which gives the workspace mean (eq. 20 divided by V).
    definition, orientation_length
        See the module docstring.
    tolerances : array-like, shape (23,), optional
        When given, column ``i`` is multiplied by ``tolerances[i]`` (the
        contribution of each error at its tolerance); eq. (20) has no weights.

    Returns
    -------
    tau : ndarray, shape (23,)
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2:
        raise ValueError(f"The 'poses' argument must have shape (M, 7); got {poses.shape}")
    m = len(poses)
    if m == 0:
        raise ValueError("The 'poses' argument must hold at least one pose; got 0")
    w = np.full(m, 1.0 / m) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (m,) or np.any(w < 0) or not np.all(np.isfinite(w)):
        raise ValueError(f"The 'weights' argument must be {m} non-negative finite numbers; got shape {w.shape}")
    return w @ local_sensitivity(geometry, poses, definition=definition, orientation_length=orientation_length, tolerances=tolerances)


def local_sensitivity(
    geometry: Geometry,
    poses: ArrayLike,
    *,
    definition: Definition = "paper",
    orientation_length: float | None = None,
    tolerances: ArrayLike | None = None,
) -> np.ndarray:
    """The integrand of eq. (20) at each pose: the column norms of ``T_R``, shape (..., 23).

    ``sensitivity_coefficients`` is its weighted sum over a workspace sample;
    a row divided by its sum is the local share of each parameter at that pose.
    Arguments as in :func:`sensitivity_coefficients`.

    Parameters
    ----------
    geometry : Geometry
        The nominal geometry.
    poses : array-like, shape (..., 7)
        Workspace poses, mm, base frame.
    definition, orientation_length, tolerances
        As in :func:`sensitivity_coefficients`.

    Returns
    -------
    ndarray, shape (..., 23)
        Per pose and parameter, eq. (20)'s integrand (the unit of ``definition``).
    """
    TR = _jacobian(geometry, poses, definition, orientation_length)
    if tolerances is not None:
        TR = TR * check_errors(tolerances, "tolerances")
    return np.linalg.norm(TR, axis=-2)


def sensitivity_percentages(geometry: Geometry, poses: ArrayLike, weights: ArrayLike | None = None, **kwargs: Any) -> np.ndarray:
    """Sensitivity percentages ``tau_bar`` of eq. (21), as shares summing to 1.

    Takes the arguments of :func:`sensitivity_coefficients`; returns shape (23,)
    in eq. (13) order (:data:`PARAM_NAMES`).

    Parameters
    ----------
    geometry : Geometry
        The nominal geometry.
    poses : array-like, shape (M, 7)
        Workspace poses, mm, base frame.
    weights : array-like, shape (M,), optional
        Quadrature weights of the poses over the workspace (equal by default).
    **kwargs
        ``definition``, ``orientation_length``, ``tolerances`` of :func:`sensitivity_coefficients`.

    Returns
    -------
    ndarray, shape (23,)
        ``tau_bar``, non-negative, summing to 1.
    """
    tau = sensitivity_coefficients(geometry, poses, weights, **kwargs)
    return tau / np.sum(tau)


@dataclass(frozen=True)
class EtaScan:
    """Sensitivity against structure scale (Fig. 4).

    Attributes
    ----------
    eta : ndarray, shape (K,)
    percentages : ndarray, shape (K, 23)
        Eq. (21) shares at each eta, over that eta's reachable workspace.
    volume : ndarray, shape (K,)
        Workspace volume in ``(z_E, q1, q2)`` coordinates, mm.
    mean_std : ndarray, shape (K,)
        Workspace mean of eq. (19) at the Table 1 tolerances.
    """

    eta: np.ndarray
    percentages: np.ndarray
    volume: np.ndarray
    mean_std: np.ndarray


def sensitivity_vs_eta(
    etas: ArrayLike, workspace: "Workspace | None" = None, n_poses: int = 2048, rng: np.random.Generator | int | None = 0, **kwargs: Any
) -> "EtaScan":
    """Eq. (21) percentages as a function of the structure scale (Fig. 4).

    Each eta gets the paper geometry (platform kept, base scaled) and its own
    reachable workspace sample of ``n_poses`` Sobol points, from the same seed.

    Parameters
    ----------
    etas : array-like, shape (K,)
    workspace : Workspace, optional
        Limits (default :class:`Workspace`).
    n_poses : int
    rng : numpy.random.Generator | int | None
    **kwargs
        Passed to :func:`sensitivity_coefficients` (``definition``, ...).

    Returns
    -------
    EtaScan
    """
    etas = np.atleast_1d(np.asarray(etas, dtype=float))
    workspace = Workspace() if workspace is None else workspace
    seed = int(np.random.default_rng(rng).integers(2**63))  # common random numbers across eta
    rows, volumes, stds = [], [], []
    for eta in etas:
        geometry = Geometry.paper(eta)
        sample = workspace.sample(geometry, n_poses, rng=seed)
        rows.append(sensitivity_percentages(geometry, sample.poses, sample.weights, **kwargs))
        volumes.append(sample.volume)
        stds.append(np.mean(pose_error_std(geometry, sample.poses, total=True)))
    return EtaScan(etas, np.array(rows).reshape(len(etas), N_PARAMS), np.array(volumes), np.array(stds))
