"""Structure calibration (paper Section 2, eq. 22-29).

From commanded limb lengths and measured end-effector poses, identify the 23
parameter errors ``dE_R`` of eq. (13).

Pose error (eq. 24-26)
    ``E_W = [[D_E, E_xyz], [0, 1]]`` for the model pose and ``E_WS`` for the
    measured one; ``dE_W = E_W^-1 (E_WS - E_W) = [[dD_E, dE_xyz], [0, 0]]``
    (the paper prints the lower-right element as 1; it is 0).
    ``dE_xyz = D_E^T (p_S - p)`` is the position error in the end-effector
    frame and ``dD_E = D_E^T D_S - I`` the orientation error (skew to first
    order, eq. 26). The 6-vector of eq. (22) is taken in the coordinates of
    ``T_R``: ``[dx_E, dy_E, dz_E] = D_E dE_xyz`` (base frame) and
    ``[dq1, dq2, dq3]`` the components of ``q_S - q`` with ``q_S`` the
    quaternion of ``D_E (I + dD_E)``.
Identification Jacobian (eq. 22, 27, 29)
    ``J_R``: the ``T_R`` of each pose stacked, ``(6 N, 23)``, so that
    ``dE_S = J_R dE_R`` to first order.
Sensitivity scaling (eq. 28)
    ``de_R = de_E / tau_bar``: the unknowns are the offsets divided by the
    sensitivity percentages of eq. (21), i.e. the columns of ``J_R`` are
    multiplied by ``tau_bar``. It changes the path and, where the system is
    rank deficient, which minimum-norm step is taken, not the fixed point.
Successive approximation (eq. 23)
    ``dE_R = (J_R^T J_R)^-1 J_R^T dE_S``, applied and repeated until
    ``|dE_S|`` is below a threshold (paper: 0.01, no unit). ``J_R^T J_R`` is
    singular for every pose set (two combinations of the 23 errors never show
    in the pose, see :mod:`ucr3core.identifiability`), and with the paper's
    four poses ``J_R`` is 24 x 23; the step is therefore the truncated-SVD
    (minimum-norm) least-squares solution, with singular values below
    ``rcond`` times the largest (of the column-normalised matrix) dropped.

Other solvers: damped least squares (``"lm"``: Levenberg-Marquardt, or
``scipy.optimize.least_squares``' trust-region reflective with a robust loss)
and a maximum a posteriori variant (``"map"``) with the Table 1 tolerances as
prior standard deviations of the errors.

Memory: every step works on the :class:`ReducedSystem` of the weighted
``J_R`` and ``dE_S``, the 24 x 23 triangular factor of their QR accumulated
over blocks of ``JACOBIAN_CHUNK`` poses (the least-squares problem of all the
rows, exactly), so the (6 N, 23) Jacobian is never held: the paper's
truncated-SVD steps, the rank and the standard errors are those of the small
factor, and ``"lm"`` / ``"map"`` run MINPACK's Levenberg-Marquardt iteration
(the one ``scipy.optimize.least_squares(method="lm")`` runs, on the whole
Jacobian) on it. Memory is linear in the poses (``docs/benchmarks.md``). The
robust losses and the finite-difference Jacobians go through scipy,
on the whole Jacobian. Along the two exact symmetries of the
parameters (:func:`structural_null_space`) the data say nothing: the paper's
minimum-norm steps do not move there, Levenberg-Marquardt can drift there by
millimetres, so its change from the start is projected off them (which
changes no pose), and the MAP prior holds them at the nominal values.

Weighting: the residual rows are divided by ``position_sigma`` (mm) and
``orientation_sigma`` (quaternion units). The paper weights nothing (both 1);
``"lm"`` and ``"map"`` default to the measurement-noise levels
``DEFAULT_NOISE`` (0.01 mm, 1e-5), which whitens the residuals.
"""

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.optimize
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from .constants import N_PARAMS, PARAM_NAMES
from .error_model import error_jacobian
from .geometry import Geometry
from .history import History
from .forward import forward_kinematics
from .kinematics import check_lengths, check_poses
from .options import JACOBIANS, LOSSES, METHODS, SOLVERS, Branch, JacobianMode, Loss, Method, Solver
from .quaternions import (
    canonical_quaternion,
    matrix_from_quaternion,
    quaternion_conjugate,
    quaternion_from_matrix,
    quaternion_product,
    rotation_angle,
)
from .validation import check_choice

#: Default measurement noise ``(position mm, quaternion component)`` used to
#: weight the ``"lm"`` and ``"map"`` residuals.
DEFAULT_NOISE = (0.01, 1e-5)
#: Relative singular-value cut-off of the truncated-SVD steps and of the
#: numerical rank (column-normalised Jacobian); as ``identifiability.RTOL``.
RCOND = 1e-10


def structural_null_space() -> np.ndarray:
    """The two exact symmetries of the 23 parameters, orthonormal columns, (23, 2).

    Moving the three platform joints by ``d`` along ``Z'`` and lengthening the
    end effector by ``d`` leaves every pose unchanged, exactly; so does
    lengthening the platform side by ``d`` and moving each platform joint by
    ``-d / sqrt(3)`` along its radius. No pose set can identify these
    combinations (see :mod:`ucr3core.identifiability`).
    """
    from .geometry import RADIAL, SQRT3

    index = {n: i for i, n in enumerate(PARAM_NAMES)}
    v1 = np.zeros(N_PARAMS)
    v1[index["L_OE"]] = 1.0
    v2 = np.zeros(N_PARAMS)
    v2[index["L_m"]] = 1.0
    for i in range(3):
        v1[index[f"a{i + 1}_z"]] = 1.0
        v2[index[f"a{i + 1}_x"]] = -RADIAL[i, 0] / SQRT3
        v2[index[f"a{i + 1}_y"]] = -RADIAL[i, 1] / SQRT3
    return np.linalg.qr(np.stack([v1, v2], axis=1))[0]


def homogeneous_from_pose(poses: ArrayLike) -> np.ndarray:
    """``E_W`` of eq. (24): ``[[D_E, E_xyz], [0, 1]]``, shape (..., 4, 4)."""
    poses = np.asarray(poses, dtype=float)
    E = np.zeros(poses.shape[:-1] + (4, 4))
    E[..., :3, :3] = matrix_from_quaternion(poses[..., 3:])
    E[..., :3, 3] = poses[..., :3]
    E[..., 3, 3] = 1.0
    return E


def pose_error_matrix(model_poses: ArrayLike, measured_poses: ArrayLike) -> np.ndarray:
    """``dE_W = E_W^-1 (E_WS - E_W)`` of eq. (25), shape (..., 4, 4)."""
    E = homogeneous_from_pose(model_poses)
    ES = homogeneous_from_pose(measured_poses)
    return np.linalg.solve(E, ES - E)


def pose_error(model_poses: ArrayLike, measured_poses: ArrayLike) -> np.ndarray:
    """Pose error ``[dx_E, dy_E, dz_E, dq1, dq2, dq3]`` of eq. (22), from eq. (25).

    Parameters
    ----------
    model_poses, measured_poses : array-like, shape (..., 7)

    Returns
    -------
    dE_S : ndarray, shape (..., 6)
        Position error in the base frame (mm) and quaternion-component error,
        the coordinates of :func:`~ucr3core.error_jacobian`.
    """
    model_poses, measured_poses = np.broadcast_arrays(np.asarray(model_poses, dtype=float), np.asarray(measured_poses, dtype=float))
    model, measured = model_poses.reshape(-1, 7), measured_poses.reshape(-1, 7)
    out = np.empty((len(model), 6))
    for lo in range(0, len(model), JACOBIAN_CHUNK):  # in chunks: the (4, 4) matrices of eq. (25) stay small
        out[lo:lo + JACOBIAN_CHUNK] = _pose_error(model[lo:lo + JACOBIAN_CHUNK], measured[lo:lo + JACOBIAN_CHUNK])
    return out.reshape(model_poses.shape[:-1] + (6,))


def _pose_error(model_poses, measured_poses):
    dEW = pose_error_matrix(model_poses, measured_poses)
    D = matrix_from_quaternion(model_poses[..., 3:])
    dp = np.einsum("...ij,...j->...i", D, dEW[..., :3, 3])
    DS = D @ (np.eye(3) + dEW[..., :3, :3])
    qS = quaternion_from_matrix(DS)
    q = canonical_quaternion(model_poses[..., 3:])
    return np.concatenate([dp, (qS - q)[..., 1:]], axis=-1)


def pose_error_magnitudes(model_poses: ArrayLike, measured_poses: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Position error norm (mm) and orientation error angle (deg), each (...)."""
    model_poses = np.asarray(model_poses, dtype=float)
    measured_poses = np.asarray(measured_poses, dtype=float)
    pos = np.linalg.norm(measured_poses[..., :3] - model_poses[..., :3], axis=-1)
    rel = quaternion_product(quaternion_conjugate(model_poses[..., 3:]), measured_poses[..., 3:])
    return pos, np.degrees(rotation_angle(rel))


def identification_jacobian(geometry: Geometry, poses: ArrayLike, scale: ArrayLike | None = None) -> np.ndarray:
    """``J_R`` of eq. (22, 27, 29): the ``T_R`` of each pose stacked, ``(6 N, 23)``.

    Parameters
    ----------
    geometry : Geometry
        The current estimate.
    poses : array-like, shape (N, 7)
        Model poses of that geometry at the commanded lengths.
    scale : array-like, shape (23,), optional
        Column factors: the sensitivity percentages ``tau_bar`` for the
        offsets of eq. (28) (``J_R`` w.r.t. ``de_R = de_E / tau_bar``).
    """
    poses = np.asarray(poses, dtype=float)
    J = np.empty((6 * len(poses), N_PARAMS))
    for lo in range(0, len(poses), JACOBIAN_CHUNK):  # in chunks: the temporaries of eq. (12)-(14) stay small
        hi = min(len(poses), lo + JACOBIAN_CHUNK)
        J[6 * lo:6 * hi] = error_jacobian(geometry, poses[lo:hi]).reshape(-1, N_PARAMS)
    if scale is not None:
        J *= np.asarray(scale, dtype=float)
    return J


#: Poses per block of :func:`identification_jacobian` (memory of its temporaries: about 30 KB a pose).
JACOBIAN_CHUNK = 8192


def simulate_measurements(
    geometry: Geometry,
    lengths: ArrayLike,
    position_noise: float = 0.0,
    orientation_noise: float = 0.0,
    rng: np.random.Generator | int | None = None,
    guess: ArrayLike | None = None,
    branch: Branch = "home",
) -> tuple[np.ndarray, np.ndarray]:
    """Measured poses of a (true) geometry at commanded lengths, with noise.

    Forward kinematics of ``geometry``, then independent normal noise of
    standard deviation ``position_noise`` (mm) on ``x_E, y_E, z_E`` and
    ``orientation_noise`` on each quaternion component, renormalised.

    Returns
    -------
    poses : ndarray, shape (N, 7)
    converged : ndarray of bool, shape (N,)
    """
    rng = np.random.default_rng(rng)
    poses, ok = forward_kinematics(geometry, lengths, guess, branch=branch)
    noisy = poses.copy()
    noisy[..., :3] += position_noise * rng.standard_normal(poses[..., :3].shape)
    q = poses[..., 3:] + orientation_noise * rng.standard_normal(poses[..., 3:].shape)
    noisy[..., 3:] = canonical_quaternion(q / np.linalg.norm(q, axis=-1, keepdims=True))
    return noisy, ok


@dataclass(frozen=True)
class AccuracyReport:
    """Pose accuracy of a model against measurements.

    Attributes are in mm (position error norm) and degrees (orientation angle),
    over the ``n_poses - n_failed`` poses whose model assembles; ``n_failed``
    poses where forward kinematics of the model does not converge are counted,
    never averaged in (all statistics are NaN when every pose fails).
    """

    rms_position: float
    max_position: float
    rms_orientation: float
    max_orientation: float
    n_poses: int
    n_failed: int = 0

    def as_dict(self, prefix: str = "") -> dict[str, float]:
        return {f"{prefix}{k}": getattr(self, k) for k in ("rms_position", "max_position", "rms_orientation", "max_orientation", "n_failed")}


def accuracy(geometry: Geometry, lengths: ArrayLike, measured_poses: ArrayLike, branch: Branch = "any") -> "AccuracyReport":
    """How well ``geometry`` predicts measured poses: an :class:`AccuracyReport`.

    Model poses are forward kinematics of ``geometry`` at the commanded
    ``(N, 3)`` lengths, with the measured ``(N, 7)`` poses as guesses.
    """
    measured_poses = np.asarray(measured_poses, dtype=float)
    model, ok = forward_kinematics(geometry, lengths, measured_poses, branch=branch)
    pos, ang = pose_error_magnitudes(model[ok], measured_poses[ok])
    n, n_failed = len(ok), int(np.count_nonzero(~ok))
    if n_failed == n:
        return AccuracyReport(np.nan, np.nan, np.nan, np.nan, n, n_failed)
    rms = lambda v: float(np.sqrt(np.mean(v**2)))
    return AccuracyReport(rms(pos), float(np.max(pos)), rms(ang), float(np.max(ang)), n, n_failed)


@dataclass
class CalibrationResult:
    """Result of :func:`calibrate`.

    Attributes
    ----------
    geometry : Geometry
        The calibrated geometry (start geometry plus the identified errors).
    dE : ndarray, shape (23,)
        Identified parameter errors relative to the nominal design, mm.
    history : list of dict
        One record per iteration: ``iteration``, ``dE`` (estimate, (23,)),
        ``residual_norm`` (weighted ``|dE_S|``), ``position_rms`` (mm),
        ``orientation_rms`` (quaternion units), ``step`` ((23,)), ``step_norm``,
        ``rank``.
    converged : bool
    method : str
    rank : int
        Numerical rank of the column-normalised identification Jacobian at
        the solution (21 at most: see :mod:`ucr3core.identifiability`).
    standard_errors : ndarray, shape (23,)
        Standard error of each identified error (mm), from the residual
        covariance; ``inf`` for parameters not identifiable from these poses.
    fit : AccuracyReport
        Accuracy on the poses used for fitting.
    validation : dict or None
        ``{"before": AccuracyReport, "after": AccuracyReport}`` on held-out
        poses, when given.
    message : str
    """

    geometry: Geometry
    dE: np.ndarray
    history: list
    converged: bool
    method: str
    rank: int
    standard_errors: np.ndarray
    fit: AccuracyReport
    validation: dict | None = None
    message: str = ""
    n_poses: int = 0
    notes: list = field(default_factory=list)

    @property
    def n_iterations(self) -> int:
        return len(self.history)

    def summary(self) -> dict:
        """Flat ``{metric: value}`` of the result (for tables)."""
        out = {
            "method": self.method,
            "converged": self.converged,
            "iterations": self.n_iterations,
            "rank": self.rank,
            "n_poses": self.n_poses,
            **self.fit.as_dict("fit_"),
        }
        if self.validation:
            out.update(self.validation["before"].as_dict("before_"))
            out.update(self.validation["after"].as_dict("after_"))
        return out


def _weights(method, position_sigma, orientation_sigma):
    default = (1.0, 1.0) if method == "paper" else DEFAULT_NOISE
    sp = default[0] if position_sigma is None else float(position_sigma)
    so = default[1] if orientation_sigma is None else float(orientation_sigma)
    for name, v in (("position_sigma", sp), ("orientation_sigma", so)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"The '{name}' parameter must be positive; got {v!r}")
    return np.array([1 / sp] * 3 + [1 / so] * 3)


def _column_norms(J):
    c = np.sqrt(np.einsum("ij,ij->j", J, J))  # no squared copy of J
    return np.where(c > 0, c, 1.0)


def truncated_lstsq(J: np.ndarray, r: np.ndarray, rcond: float = RCOND, normalize: bool = True) -> tuple[np.ndarray, int]:
    """Minimum-norm least-squares solution of ``J x = r`` by truncated SVD.

    Singular values below ``rcond`` times the largest are dropped. With
    ``normalize`` the SVD is of the column-normalised ``J`` (the minimum norm
    is then taken in those units); without, of ``J`` itself (the paper's
    ``(J^T J)^-1 J^T`` as a pseudo-inverse, so that a column scaling such as
    eq. (28) decides which minimum-norm step is taken). ``J, r`` may be the
    ``R, qtr`` of a :class:`ReducedSystem` (the same solution). Returns ``(x, rank)``.
    """
    c = _column_norms(J) if normalize else np.ones(J.shape[1])
    U, s, Vt = np.linalg.svd(J / c, full_matrices=False)
    keep = s > rcond * s[0] if s.size and s[0] > 0 else np.zeros_like(s, dtype=bool)
    x = Vt[keep].T @ ((U[:, keep].T @ r) / s[keep])
    return x / c, int(np.count_nonzero(keep))


@dataclass(frozen=True)
class ReducedSystem:
    """A linear least-squares problem ``min |A x - r|`` of many rows, held small.

    ``R`` (k, n) and ``qtr`` (k,), k <= n + 1 (n = 23 here), are the triangular
    factor of the QR of ``[A | r]`` split into its first n columns and its last: for every
    ``x``, ``|A x - r| = |R x - qtr|`` exactly, so the least-squares solutions,
    the singular values and right singular vectors of ``A`` (its column norms
    too) are those of ``R``. ``rows`` is the number of rows of ``A`` (for the
    degrees of freedom) and ``rss = |r|^2``.
    """

    R: np.ndarray
    qtr: np.ndarray
    rows: int

    @property
    def rss(self) -> float:
        return float(self.qtr @ self.qtr)


def reduce_rows(blocks) -> ReducedSystem:
    """The :class:`ReducedSystem` of the rows ``(A, r)`` of ``blocks`` (A: (m_i, n), r: (m_i,)),
    stacked: the QR of each block on top of the R so far, so memory is that of one block."""
    Rr: np.ndarray | None = None
    rows = 0
    for A, r in blocks:
        Ar = np.column_stack([A, r])
        Rr = np.asarray(np.linalg.qr(Ar if Rr is None else np.vstack([Rr, Ar]), mode="r"))
        rows += len(r)
    if Rr is None:
        raise ValueError("The 'blocks' argument must hold at least one block of rows; got none")
    return ReducedSystem(Rr[:, :-1], Rr[:, -1], rows)


def _system(geometry, model, measured, w, scale=None, prior=None, dS=None):
    """The :class:`ReducedSystem` of the Gauss-Newton step at ``geometry``: ``A = J_R`` weighted
    (columns times ``scale``), ``r`` the weighted ``dE_S`` (eq. 22; ``dS``, (N, 6), when already
    computed), built over blocks of JACOBIAN_CHUNK poses, so the (6 N, 23) ``J_R`` is never
    held; with ``prior``, the MAP rows ``-x / prior`` for the residuals
    ``(start errors + x) / prior`` after them."""
    dS = pose_error(model, measured) if dS is None else dS

    def blocks():
        W = np.tile(w, JACOBIAN_CHUNK)
        for lo in range(0, len(model), JACOBIAN_CHUNK):
            A = identification_jacobian(geometry, model[lo:lo + JACOBIAN_CHUNK], scale)
            A *= W[:len(A), None]
            yield A, (dS[lo:lo + JACOBIAN_CHUNK] * w).ravel()
        if prior is not None:
            yield -np.diag(1.0 / prior), geometry.errors / prior

    return reduce_rows(blocks())


def _residual_ss(geometry, dS, w, prior=None):
    """``|r|^2`` of the weighted ``dE_S`` (N, 6) and the MAP rows."""
    return float(np.sum((dS * w) ** 2)) + (float(np.sum((geometry.errors / prior) ** 2)) if prior is not None else 0.0)


def thin_svd(J, column_scale=None):
    """Singular values and right singular vectors of ``J / column_scale`` (rows, 23) without its
    (rows, rows) left factor: the SVD of the 23 x 23 R of its QR, computed over blocks of
    QR_BLOCK rows (R of the stacked R's of the blocks), so no copy of ``J`` is made."""
    c = np.ones(J.shape[1]) if column_scale is None else np.asarray(column_scale, dtype=float)
    if J.shape[0] > 4 * J.shape[1]:
        R = reduce_rows((J[lo:lo + QR_BLOCK] / c, np.zeros(len(J[lo:lo + QR_BLOCK]))) for lo in range(0, J.shape[0], QR_BLOCK)).R
    else:
        R = J / c
    _U, s, Vt = np.linalg.svd(R, full_matrices=False)
    return s, Vt


#: Rows per block of :func:`thin_svd`.
QR_BLOCK = 65536


def _numerical_rank(J, rcond=RCOND):
    s = thin_svd(J, _column_norms(J))[0]
    return int(np.count_nonzero(s > rcond * s[0])) if s.size and s[0] > 0 else 0


def standard_errors(J: np.ndarray, residual: np.ndarray, rcond: float = RCOND, prior_sigma: ArrayLike | None = None) -> np.ndarray:
    """Standard errors (23,) of least-squares estimates from the weighted Jacobian.

    Without a prior: ``s^2 pinv(J^T J)`` with ``s^2 = |r|^2 / (m - rank)``;
    parameters with a component in the null space of ``J`` get ``inf``.
    With a prior (MAP, whitened residuals): the posterior covariance
    ``(J^T J + diag(1 / prior_sigma^2))^-1``.
    """
    system = reduce_rows((J[lo:lo + QR_BLOCK], residual[lo:lo + QR_BLOCK]) for lo in range(0, max(len(J), 1), QR_BLOCK))
    return _standard_errors(system, rcond, prior_sigma)


def _standard_errors(system, rcond=RCOND, prior_sigma=None):
    """:func:`standard_errors` from the :class:`ReducedSystem` of ``(J, residual)``."""
    R = system.R
    if prior_sigma is not None:
        A = R.T @ R + np.diag(1.0 / np.asarray(prior_sigma) ** 2)
        return np.sqrt(np.diag(np.linalg.inv(A)))
    c = _column_norms(R)
    s, Vt = thin_svd(R, c)
    keep = s > rcond * s[0]
    rank = int(np.count_nonzero(keep))
    dof = system.rows - rank
    s2 = system.rss / dof if dof > 0 else np.nan
    V = Vt[:rank].T
    cov = (V / s[:rank] ** 2) @ V.T
    se = np.sqrt(s2 * np.diag(cov)) / c
    null = scipy.linalg.null_space(Vt[:rank]) if rank < R.shape[1] else np.zeros((R.shape[1], 0))  # all of it, also with fewer rows than 23
    in_null = np.linalg.norm(null, axis=1) > 1e-6
    return np.where(in_null, np.inf, se)


def _model(geometry, lengths, measured):
    model, ok = forward_kinematics(geometry, lengths, measured, branch="any")
    return model, ok


@dataclass(frozen=True)
class PaperOptions:
    """Options of the paper's successive approximation (``method="paper"``).

    Attributes
    ----------
    tol : float
        Stop when the weighted ``|dE_S|`` is below ``tol`` (the paper's 0.01).
    sensitivity : array-like, shape (23,), False or None
        ``tau_bar`` for the scaling of eq. (28); None: the eq. (21)
        percentages of the start geometry over 1024 Sobol poses of the
        default workspace; False: no scaling.
    """

    tol: float = 0.01
    sensitivity: ArrayLike | bool | None = None


@dataclass(frozen=True)
class LMOptions:
    """Options of damped least squares (``method="lm"``).

    Attributes
    ----------
    loss : {"linear", "soft_l1", "huber", "cauchy", "arctan"}
        ``"linear"`` (Levenberg-Marquardt on the reduced system) or a robust
        loss (``scipy.optimize.least_squares``' trust-region reflective, on the
        whole Jacobian).
    jacobian : {"analytic", "2-point", "3-point"}
        Analytic ``J_R`` or finite differences (then the history holds the solution only).
    solver : {"reduced", "minpack"}
        With the linear loss and the analytic ``J_R``: Levenberg-Marquardt on the reduced
        system (memory linear in the poses), or ``scipy.optimize.least_squares(method="lm")``
        (MINPACK) on the whole Jacobian, the reference it is tested against. The robust losses
        and finite differences always go through scipy.
    """

    loss: Loss = "linear"
    jacobian: JacobianMode = "analytic"
    solver: Solver = "reduced"


@dataclass(frozen=True)
class MAPOptions:
    """Options of the maximum a posteriori solver (``method="map"``).

    Attributes
    ----------
    prior_sigma : array-like, shape (23,), optional
        Prior standard deviations of the errors, mm (default: the start
        geometry's tolerances, Table 1).
    jacobian : {"analytic", "2-point", "3-point"}
    solver : {"reduced", "minpack"}
        As :class:`LMOptions`.
    """

    prior_sigma: ArrayLike | None = None
    jacobian: JacobianMode = "analytic"
    solver: Solver = "reduced"


#: The options class of each method.
METHOD_OPTIONS: dict[str, type] = {"paper": PaperOptions, "lm": LMOptions, "map": MAPOptions}
MethodOptions = PaperOptions | LMOptions | MAPOptions


def method_options(method: Method, **given) -> MethodOptions:
    """The options object of ``method`` from the keyword arguments that were given
    (not None); an argument of another method is a ``ValueError``."""
    check_choice(method, METHODS, "method")
    cls = METHOD_OPTIONS[method]
    own = {f.name for f in dataclasses.fields(cls)}
    for name, value in given.items():
        if value is not None and name not in own:
            users = [m for m, c in METHOD_OPTIONS.items() if name in {f.name for f in dataclasses.fields(c)}]
            raise ValueError(f"The '{name}' parameter applies to method {' or '.join(map(repr, users))} only; got method {method!r}")
    opts = cls(**{k: v for k, v in given.items() if k in own and v is not None})
    if hasattr(opts, "jacobian"):
        check_choice(opts.jacobian, JACOBIANS, "jacobian")
    if hasattr(opts, "loss"):
        check_choice(opts.loss, LOSSES, "loss")
    if hasattr(opts, "solver"):
        check_choice(opts.solver, SOLVERS, "solver")
    return opts


def calibrate(
    geometry: Geometry,
    lengths: ArrayLike,
    measured_poses: ArrayLike,
    method: Method = "paper",
    *,
    max_iter: int = 50,
    step_tol: float = 1e-9,
    position_sigma: float | None = None,
    orientation_sigma: float | None = None,
    rcond: float = RCOND,
    validation: tuple[ArrayLike, ArrayLike] | None = None,
    callback: Callable[[dict], None] | None = None,
    options: MethodOptions | None = None,
    tol: float | None = None,
    sensitivity: ArrayLike | bool | None = None,
    loss: Loss | None = None,
    jacobian: JacobianMode | None = None,
    prior_sigma: ArrayLike | None = None,
    solver: Solver | None = None,
) -> "CalibrationResult":
    """Identify the 23 parameter errors from measured poses.

    Parameters
    ----------
    geometry : Geometry
        Start geometry (usually the nominal design); its errors are the start.
    lengths : array-like, shape (N, 3)
        Commanded limb lengths of the measured poses, mm.
    measured_poses : array-like, shape (N, 7)
        Measured end-effector poses (unit quaternions).
    method : {"paper", "lm", "map"}
        Successive approximation of eq. (23) with the scaling of eq. (28);
        damped least squares (Levenberg-Marquardt); or MAP with the
        tolerances as prior standard deviations.
    max_iter : int
        Iterations at most (``"paper"``); ``"lm"`` and ``"map"`` allow
        ``4 max_iter (23 + 1)`` residual evaluations.
    step_tol : float
        ``"paper"``: stop when the step norm (mm) falls below ``step_tol``: with
        noise the residual never reaches ``tol`` (forward kinematics is solved
        to 1e-11 mm, so steps below about 1e-10 mm are numerical noise).
        ``"lm"``, ``"map"``: when the step, in tolerance units, is below
        ``step_tol`` times the estimate in those units (MINPACK's ``xtol``).
    position_sigma, orientation_sigma : float, optional
        Residual weights (module docstring).
    rcond : float
        Truncation of the SVD steps and of the numerical rank.
    validation : (lengths, measured_poses), optional
        Held-out poses not used for fitting; the result then reports the
        accuracy before and after calibration on them.
    callback : callable, optional
        Called with each iteration's history record as soon as it is made.
    options : PaperOptions, LMOptions or MAPOptions, optional
        The method's own options as one object; or give them one by one:
    tol, sensitivity
        Of ``"paper"`` (:class:`PaperOptions`).
    loss
        Of ``"lm"`` (:class:`LMOptions`).
    jacobian, solver
        Of ``"lm"`` and ``"map"``.
    prior_sigma
        Of ``"map"`` (:class:`MAPOptions`).

    Returns
    -------
    CalibrationResult
    """
    # validate
    given = {"tol": tol, "sensitivity": sensitivity, "loss": loss, "jacobian": jacobian, "prior_sigma": prior_sigma, "solver": solver}
    if options is None:
        options = method_options(method, **given)
    elif not isinstance(options, METHOD_OPTIONS[check_choice(method, METHODS, "method")]) or any(v is not None for v in given.values()):
        raise ValueError(f"The 'options' argument must be a {METHOD_OPTIONS[method].__name__} (and no separate method options); got {options!r}")
    lengths = check_lengths(lengths)
    measured = check_poses(measured_poses, "measured_poses")
    if lengths.ndim != 2 or measured.shape[:-1] != lengths.shape[:-1]:
        raise ValueError(
            f"The 'lengths' and 'measured_poses' arguments must have shapes (N, 3) and (N, 7); got {lengths.shape} and {measured.shape}"
        )
    w = _weights(method, position_sigma, orientation_sigma)
    prior = _prior(geometry, options)
    if validation is not None:
        validation = (check_lengths(validation[0], "validation[0]"), check_poses(validation[1], "validation[1]"))
    # set up
    start = geometry
    _model_or_raise(start, lengths, measured)
    history = History(callback)
    # iterate
    if isinstance(options, PaperOptions):
        est, converged, message = _successive_approximation(start, lengths, measured, w, max_iter, step_tol, rcond, options, history)
    elif options.jacobian == "analytic" and getattr(options, "loss", "linear") == "linear" and options.solver == "reduced":
        est, converged, message = _levenberg_marquardt(start, lengths, measured, w, max_iter, step_tol, prior, history)
        if prior is None:
            est = _off_symmetries(start, est)
    else:
        est, converged, message = _least_squares(start, lengths, measured, w, max_iter, step_tol, options.jacobian, getattr(options, "loss", "linear"), prior, history)
    # summarise
    return _result(start, est, lengths, measured, w, rcond, prior, method, converged, message, list(history), validation)


def _prior(start, options):
    """The MAP prior standard deviations (23,), or None for the other methods."""
    if not isinstance(options, MAPOptions):
        return None
    prior = start.tolerances if options.prior_sigma is None else np.asarray(options.prior_sigma, dtype=float)
    if prior.shape != (N_PARAMS,) or np.any(prior <= 0):
        raise ValueError(f"The 'prior_sigma' argument must be 23 positive numbers (mm); got {prior}")
    return prior


def _model_or_raise(start, lengths, measured):
    _model_poses, ok = _model(start, lengths, measured)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        raise ValueError(
            f"The start geometry does not assemble at the commanded lengths of poses {bad.tolist()} "
            "(check the 'lengths' argument and its units, mm)"
        )


def _result(start, est, lengths, measured, w, rcond, prior, method, converged, message, history, validation):
    """The :class:`CalibrationResult`: rank, standard errors and accuracy at the estimate."""
    model, _ = _model(est, lengths, measured)
    system = _system(est, model, measured, w)  # the data rows only
    rank = _numerical_rank(system.R, rcond)
    result = CalibrationResult(
        geometry=est,
        dE=est.errors.copy(),
        history=history,
        converged=converged,
        method=method,
        rank=rank,
        standard_errors=_standard_errors(system, rcond, prior_sigma=prior),
        fit=accuracy(est, lengths, measured),
        message=message,
        n_poses=len(measured),
    )
    if rank < N_PARAMS:
        how = {
            "paper": "the steps are minimum-norm (truncated SVD) solutions",
            "lm": "the solution is projected off the exact symmetries",
            "map": "the prior holds them",
        }[method]
        result.notes.append(
            f"rank {rank} < {N_PARAMS}: J_R^T J_R is singular; {N_PARAMS - rank} parameter combinations are not "
            f"identifiable from these poses (see identifiability()); {how}"
        )
    if validation is not None:
        v_len, v_meas = validation
        result.validation = {"before": accuracy(start, v_len, v_meas), "after": accuracy(est, v_len, v_meas)}
    return result


def _record(iteration, geometry, dS, w, step, rank):
    weighted = dS * w
    return {
        "iteration": iteration,
        "dE": geometry.errors.copy(),
        "residual_norm": float(np.linalg.norm(weighted)),
        "position_rms": float(np.sqrt(np.mean(np.sum(dS[:, :3] ** 2, axis=1)))),
        "orientation_rms": float(np.sqrt(np.mean(np.sum(dS[:, 3:] ** 2, axis=1)))),
        "step": np.asarray(step, dtype=float).copy(),
        "step_norm": float(np.linalg.norm(step)),
        "rank": int(rank),
    }


def default_sensitivity(geometry: Geometry, n_poses: int = 1024, rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """Eq. (21) percentages of ``geometry`` over its default workspace (the ``tau_bar`` of eq. 28)."""
    from .sensitivity import sensitivity_percentages
    from .workspace import Workspace

    sample = Workspace().sample(geometry.nominal(), n_poses, rng=rng)
    return sensitivity_percentages(geometry.nominal(), sample.poses, sample.weights)


def _successive_approximation(start, lengths, measured, w, max_iter, step_tol, rcond, options, history):
    """The paper's method: truncated-SVD steps of eq. (23) in the eq. (28) scaling.
    Returns ``(estimate, converged, message)``."""
    tol, sensitivity = options.tol, options.sensitivity
    if sensitivity is False:
        scale = np.ones(N_PARAMS)
    elif sensitivity is None:
        scale = default_sensitivity(start)
    else:
        scale = np.asarray(sensitivity, dtype=float)
        if scale.shape != (N_PARAMS,) or np.any(scale <= 0):
            raise ValueError(f"The 'sensitivity' argument must be 23 positive numbers; got shape {scale.shape}")
    est = start
    for it in range(max_iter + 1):
        model, ok = _model(est, lengths, measured)
        if not ok.all():
            return est, False, f"the estimate stopped assembling at poses {np.flatnonzero(~ok).tolist()} (iteration {it})"
        dS = pose_error(model, measured)
        norm = float(np.linalg.norm(dS * w))
        if norm < tol:
            history.append(_record(it, est, dS, w, np.zeros(N_PARAMS), _numerical_rank(_system(est, model, measured, w).R, rcond)))
            return est, True, f"|dE_S| = {norm:.3g} < {tol:g} after {it} iterations"
        if it == max_iter:
            history.append(_record(it, est, dS, w, np.zeros(N_PARAMS), 0))
            return est, False, f"no convergence in {max_iter} iterations (|dE_S| = {norm:.3g})"
        system = _system(est, model, measured, w, scale)
        x, rank = truncated_lstsq(system.R, system.qtr, rcond, normalize=False)
        step = scale * x
        history.append(_record(it, est, dS, w, step, rank))
        est = est.perturbed(step)
        if np.linalg.norm(step) < step_tol:
            model, _ = _model(est, lengths, measured)
            dS = pose_error(model, measured)
            history.append(_record(it + 1, est, dS, w, np.zeros(N_PARAMS), rank))
            return est, True, f"step below {step_tol:g} mm after {it + 1} iterations (|dE_S| = {np.linalg.norm(dS * w):.3g})"
    raise AssertionError("unreachable")


def _levenberg_marquardt(start, lengths, measured, w, max_iter, step_tol, prior, history):
    """Levenberg-Marquardt on the :class:`ReducedSystem` (at most 24 x 23) of each iterate, with
    the MAP prior rows when ``prior`` is given: the (6 N, 23) Jacobian is never held, so memory is
    that of the poses and of one block of JACOBIAN_CHUNK poses.

    The iteration of MINPACK's ``lmder`` (which ``scipy.optimize.least_squares(method="lm")``
    runs; More 1978) in the variables ``z = x / tolerances``: a trust region of radius ``delta``
    (100 at the start); the step is Gauss-Newton's when it fits, else the damped step
    ``(B^T B + lam I)^-1 B^T r`` whose length is ``delta``, ``lam`` found from the SVD of the
    small ``B``; a step is taken when it achieves at least 1e-4 of the predicted reduction.
    Stops when the step is below ``step_tol`` relative to the estimate, both scaled.
    Returns ``(estimate, converged, message)``."""
    d = 1.0 / start.tolerances if np.all(start.tolerances > 0) else np.ones(N_PARAMS)
    max_nfev = max_iter * (N_PARAMS + 1) * 4
    x, g = np.zeros(N_PARAMS), start
    model, _ok = _model(g, lengths, measured)
    dS = pose_error(model, measured)
    system = _system(g, model, measured, w, prior=prior, dS=dS)
    history.append(_record(0, g, dS, w, np.zeros(N_PARAMS), 0))
    delta = 100.0
    for nfev in range(1, max_nfev):
        z = _trust_region_step(system.R / d, system.qtr, delta)
        step = z / d
        predicted = system.rss - float(np.sum((system.qtr - system.R @ step) ** 2))
        trial = start.perturbed(x + step)
        trial_model, ok = _model(trial, lengths, measured)
        trial_dS = pose_error(trial_model, measured) if ok.all() else None
        actual = system.rss - (_residual_ss(trial, trial_dS, w, prior) if trial_dS is not None else np.inf)
        rho = actual / predicted if predicted > 0 else -1.0
        size = float(np.linalg.norm(z))
        small = size <= step_tol * (step_tol + np.linalg.norm(d * x))
        if rho < 0.25:
            delta = 0.25 * size
        elif rho > 0.75 and size >= 0.95 * delta:
            delta = 2 * size
        if rho >= 1e-4:
            x, g, model, dS = x + step, trial, trial_model, trial_dS
            system = _system(g, model, measured, w, prior=prior, dS=dS)
            history.append(_record(len(history), g, dS, w, step, 0))
        if small or predicted <= 1e-15 * system.rss:
            return g, True, (f"step below {step_tol:g} of the estimate (in tolerance units) after {len(history) - 1} iterations, "
                             f"{nfev + 1} evaluations (|dE_S| = {np.sqrt(system.rss):.6g})")
    return g, False, f"no convergence in {max_nfev} evaluations (|dE_S| = {np.sqrt(system.rss):.6g})"


def _trust_region_step(B, b, delta, rcond=RCOND):
    """The minimiser of ``|B z - b|`` with ``|z| <= delta``: the minimum-norm Gauss-Newton step
    (singular values below ``rcond`` of the largest dropped) when it fits, else
    ``z(lam) = V diag(s / (s^2 + lam)) U^T b`` with ``|z(lam)| = delta``."""
    U, s, Vt = np.linalg.svd(B, full_matrices=False)
    beta = U.T @ b
    keep = s > rcond * s[0] if s.size and s[0] > 0 else np.zeros(s.shape, dtype=bool)
    gauss_newton = Vt[keep].T @ (beta[keep] / s[keep])
    if np.linalg.norm(gauss_newton) <= delta:
        return gauss_newton
    size = lambda lam: np.linalg.norm(s * beta / (s**2 + lam)) - delta
    lam = scipy.optimize.brentq(size, 0.0, np.linalg.norm(s * beta) / delta, xtol=1e-14, rtol=1e-12)
    return Vt.T @ (s * beta / (s**2 + lam))


def _least_squares(start, lengths, measured, w, max_iter, step_tol, jacobian, loss, prior, history):
    """Levenberg-Marquardt (or trust-region reflective with a robust loss), with
    the MAP prior rows when ``prior`` is given. Returns ``(estimate, converged, message)``."""
    W = np.tile(w, len(measured))
    x0 = np.zeros(N_PARAMS)
    cache = {}

    def model_at(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            g = start.perturbed(x)
            cache[key] = (g,) + _model(g, lengths, measured)
        return cache[key]

    def residual(x):
        _g, model, ok = model_at(x)
        r = np.where(np.isfinite(model).all(axis=-1, keepdims=True), pose_error(model, measured), 1e3)
        r = (r * w).ravel()
        if prior is not None:
            r = np.concatenate([r, (start.errors + x) / prior])
        return r

    def jac(x):
        g, model, ok = model_at(x)
        J = identification_jacobian(g, np.where(ok[:, None], model, measured))
        J *= -W[:, None]  # in place: no second (6 N, 23) array
        if prior is not None:
            J = np.vstack([J, np.diag(1.0 / prior)])
        dS = pose_error(model, measured)
        step = x - (history[-1]["_x"] if history else x0)
        rec = _record(len(history), g, dS, w, step, 0)
        rec["_x"] = x.copy()  # private: the callback does not get it
        history.append(rec)
        return J

    robust = loss != "linear"
    res = least_squares(
        residual,
        x0,
        jac=jac if jacobian == "analytic" else jacobian,
        method="trf" if robust else "lm",
        loss=loss,
        x_scale=start.tolerances if np.all(start.tolerances > 0) else 1.0,
        xtol=step_tol,
        ftol=1e-15,
        gtol=1e-15,
        max_nfev=max_iter * (N_PARAMS + 1) * 4,
    )
    if jacobian != "analytic":  # finite differences: only the solution is recorded
        g, model, _ok = model_at(res.x)
        history.append(_record(0, g, pose_error(model, measured), w, res.x, 0))
    for rec in history:
        rec.pop("_x", None)
    est = start.perturbed(res.x)
    return (est if prior is not None else _off_symmetries(start, est)), bool(res.success), str(res.message)


def _off_symmetries(start, est):
    """``est`` with its change from ``start`` along the exact symmetries removed: damped least
    squares has no preference there and can drift by millimetres (the poses do not change)."""
    N = structural_null_space()
    x = est.errors - start.errors
    return start.perturbed(x - N @ (N.T @ x))
