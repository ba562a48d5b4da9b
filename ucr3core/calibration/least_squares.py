"""Structure calibration (paper Section 2, eq. 22-29): the solvers.

This module holds :func:`calibrate`, its result and its three methods; the
measurement model (pose error, identification Jacobian, symmetries, simulated
measurements, accuracy) is :mod:`ucr3core.calibration.measurement`, the reduced least
squares (QR-reduced systems, truncated SVD, standard errors, the trust-region
step) :mod:`ucr3core.calibration.reduced`, the options of each method
:mod:`ucr3core.calibration.method_options`. Their public names are importable from
here too.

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
    in the pose, see :mod:`ucr3core.calibration.conditioning`), and with the paper's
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

from collections.abc import Callable, Iterator

import numpy as np
from numpy.typing import ArrayLike

from ..history import History
from ..mechanism.constants import N_PARAMS
from ..mechanism.forward import forward_kinematics
from ..mechanism.geometry import Geometry
from ..mechanism.kinematics import check_lengths, check_poses
from ..options import METHODS, JacobianMode, Loss, Method, Solver
from ..validation import check_choice
from . import measurement
from .measurement import (
    DEFAULT_NOISE,
    accuracy,
    identification_jacobian,
    pose_error,
    structural_null_space,
)
from .method_options import METHOD_OPTIONS, MAPOptions, MethodOptions, PaperOptions, method_options
from .reduced import (
    MAX_HALVINGS,
    RCOND,
    ReducedSystem,
    numerical_rank,
    reduce_rows,
    reduced_covariance,
    reduced_standard_errors,
    truncated_lstsq,
    trust_region_step,
)
from .result import CalibrationResult


def _weights(method: Method, position_sigma: float | None, orientation_sigma: float | None) -> np.ndarray:
    default = (1.0, 1.0) if method == "paper" else DEFAULT_NOISE
    sp = default[0] if position_sigma is None else float(position_sigma)
    so = default[1] if orientation_sigma is None else float(orientation_sigma)
    for name, v in (("position_sigma", sp), ("orientation_sigma", so)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"The '{name}' parameter must be positive; got {v!r}")
    return np.array([1 / sp] * 3 + [1 / so] * 3)


def _system(
    geometry: Geometry,
    model: np.ndarray,
    measured: np.ndarray,
    w: np.ndarray,
    scale: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    dS: np.ndarray | None = None,
) -> ReducedSystem:
    """The :class:`ReducedSystem` of the Gauss-Newton step at ``geometry``: ``A = J_R`` weighted
    (columns times ``scale``), ``r`` the weighted ``dE_S`` (eq. 22; ``dS``, (N, 6), when already
    computed), built over blocks of JACOBIAN_CHUNK poses, so the (6 N, 23) ``J_R`` is never
    held; with ``prior``, the MAP rows ``-x / prior`` for the residuals
    ``(start errors + x) / prior`` after them."""
    dS = pose_error(model, measured) if dS is None else dS

    def blocks() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        chunk = measurement.JACOBIAN_CHUNK  # one setting for the pose errors, the Jacobian and these blocks
        W = np.tile(w, chunk)
        for lo in range(0, len(model), chunk):
            A = identification_jacobian(geometry, model[lo : lo + chunk], scale)
            A *= W[: len(A), None]
            yield A, (dS[lo : lo + chunk] * w).ravel()
        if prior is not None:
            yield -np.diag(1.0 / prior), geometry.errors / prior

    return reduce_rows(blocks())


def _sandwich_covariance(geometry: Geometry, model: np.ndarray, measured: np.ndarray, w: np.ndarray, rcond: float) -> np.ndarray:
    """The covariance (23, 23) of a least-squares estimate whose rows all had the weight ``w``
    while the position and the orientation rows have noises of their own: ``H+ (s_p^2 J_p^T J_p +
    s_q^2 J_q^T J_q) H+`` with ``H = J^T J`` (the pseudo-inverse on what the data determine, in
    column-normalised units) and ``s_p^2``, ``s_q^2`` each kind of row's residual variance at the
    estimate (the degrees of freedom shared out by rows)."""
    from .reduced import column_norms, thin_svd

    dS = pose_error(model, measured)
    position, orientation = (_system(geometry, model, measured, w * mask, dS=dS) for mask in (np.r_[1.0, 1, 1, 0, 0, 0], np.r_[0.0, 0, 0, 1, 1, 1]))
    Hp, Hq = position.R.T @ position.R, orientation.R.T @ orientation.R
    c = column_norms(np.vstack([position.R, orientation.R]))
    s, Vt = thin_svd(np.vstack([position.R, orientation.R]), c)
    rank = int(np.count_nonzero(s > rcond * s[0])) if s.size and s[0] > 0 else 0
    V = Vt[:rank].T
    Hinv = ((V / s[:rank] ** 2) @ V.T) / np.outer(c, c)
    share = max(1.0 - rank / (6 * len(dS)), 1e-12)  # of each kind's rows, the degrees of freedom left
    s_p2, s_q2 = position.rss / (3 * len(dS) * share), orientation.rss / (3 * len(dS) * share)
    return Hinv @ (s_p2 * Hp + s_q2 * Hq) @ Hinv


def _residual_ss(geometry: Geometry, dS: np.ndarray, w: np.ndarray, prior: np.ndarray | None = None) -> float:
    """``|r|^2`` of the weighted ``dE_S`` (N, 6) and the MAP rows."""
    return float(np.sum((dS * w) ** 2)) + (float(np.sum((geometry.errors / prior) ** 2)) if prior is not None else 0.0)


def _model(geometry: Geometry, lengths: np.ndarray, measured: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    model, ok = forward_kinematics(geometry, lengths, measured, branch="any")
    return model, ok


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
        raise ValueError(f"The 'lengths' and 'measured_poses' arguments must have shapes (N, 3) and (N, 7); got {lengths.shape} and {measured.shape}")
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
        est, converged, message = _least_squares(
            start, lengths, measured, w, max_iter, step_tol, options.jacobian, getattr(options, "loss", "linear"), prior, history
        )
    # summarise
    return _result(start, est, lengths, measured, w, rcond, prior, method, converged, message, list(history), validation)


def _prior(start: Geometry, options: MethodOptions) -> np.ndarray | None:
    """The MAP prior standard deviations (23,), or None for the other methods."""
    if not isinstance(options, MAPOptions):
        return None
    prior = start.tolerances if options.prior_sigma is None else np.asarray(options.prior_sigma, dtype=float)
    if prior.shape != (N_PARAMS,) or np.any(prior <= 0):
        raise ValueError(f"The 'prior_sigma' argument must be 23 positive numbers (mm); got {prior}")
    return prior


def _model_or_raise(start: Geometry, lengths: np.ndarray, measured: np.ndarray) -> None:
    _model_poses, ok = _model(start, lengths, measured)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        raise ValueError(
            f"The start geometry does not assemble at the commanded lengths of poses {bad.tolist()} (check the 'lengths' argument and its units, mm)"
        )


def _result(
    start: Geometry,
    est: Geometry,
    lengths: np.ndarray,
    measured: np.ndarray,
    w: np.ndarray,
    rcond: float,
    prior: np.ndarray | None,
    method: Method,
    converged: bool,
    message: str,
    history: list,
    validation: tuple | None,
) -> "CalibrationResult":
    """The :class:`CalibrationResult`: rank, standard errors and accuracy at the estimate."""
    model, ok = _model(est, lengths, measured)
    if not ok.all():  # the estimate left this mechanism: no Jacobian, no standard errors to give
        bad = np.flatnonzero(~ok)
        raise ValueError(
            f"The calibrated geometry ({method}) does not assemble at the commanded lengths of {len(bad)} of the {len(lengths)} "
            f"fitted poses ({bad[:10].tolist()}): the fit left the mechanism; {len(lengths)} poses "
            f"({6 * len(lengths)} residuals for 23 parameters) cannot hold it there: measure more poses, spread over the workspace"
        )
    system = _system(est, model, measured, w)  # the data rows only
    rank = numerical_rank(system.R, rcond)
    covariance = reduced_covariance(system, rcond, prior_sigma=prior)
    standard_errors = reduced_standard_errors(system, rcond, prior_sigma=prior)
    if prior is None and w[0] == w[3]:  # unweighted (the paper's): one variance cannot stand for millimetres and quaternion units
        covariance = _sandwich_covariance(est, model, measured, w, rcond)
        standard_errors = np.where(np.isfinite(standard_errors), np.sqrt(np.clip(np.diag(covariance), 0.0, None)), np.inf)
    result = CalibrationResult(
        geometry=est,
        dE=est.errors.copy(),
        history=history,
        converged=converged,
        method=method,
        rank=rank,
        standard_errors=standard_errors,
        fit=accuracy(est, lengths, measured),
        message=message,
        n_poses=len(measured),
        covariance=covariance,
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


def _record(iteration: int, geometry: Geometry, dS: np.ndarray, w: np.ndarray, step: np.ndarray, rank: int) -> dict:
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
    from ..mechanism.workspace import Workspace
    from ..uncertainty.sensitivity import sensitivity_percentages

    sample = Workspace().sample(geometry.nominal(), n_poses, rng=rng)
    return sensitivity_percentages(geometry.nominal(), sample.poses, sample.weights)


def _successive_approximation(
    start: Geometry,
    lengths: np.ndarray,
    measured: np.ndarray,
    w: np.ndarray,
    max_iter: int,
    step_tol: float,
    rcond: float,
    options: PaperOptions,
    history: History,
) -> tuple[Geometry, bool, str]:
    """The paper's method: truncated-SVD steps of eq. (23) in the eq. (28) scaling, a step halved
    (at most :data:`~.reduced.MAX_HALVINGS` times) while the model does not assemble at every
    pose after it. Returns ``(estimate, converged, message)``."""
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
    model, ok = _model(est, lengths, measured)
    for it in range(max_iter + 1):
        if not ok.all():
            return est, False, f"the estimate stopped assembling at poses {np.flatnonzero(~ok).tolist()} (iteration {it})"
        dS = pose_error(model, measured)
        norm = float(np.linalg.norm(dS * w))
        if norm < tol:
            history.append(_record(it, est, dS, w, np.zeros(N_PARAMS), numerical_rank(_system(est, model, measured, w).R, rcond)))
            return est, True, f"|dE_S| = {norm:.3g} < {tol:g} after {it} iterations"
        if it == max_iter:
            history.append(_record(it, est, dS, w, np.zeros(N_PARAMS), 0))
            return est, False, f"no convergence in {max_iter} iterations (|dE_S| = {norm:.3g})"
        system = _system(est, model, measured, w, scale)
        x, rank = truncated_lstsq(system.R, system.qtr, rcond, normalize=False)
        step = scale * x
        model, ok = _model(est.perturbed(step), lengths, measured)
        for _ in range(MAX_HALVINGS):  # a step that leaves the mechanism at some pose is halved (as the tracker fit's)
            if ok.all():
                break
            step = step / 2
            model, ok = _model(est.perturbed(step), lengths, measured)
        history.append(_record(it, est, dS, w, step, rank))
        est = est.perturbed(step)
        if np.linalg.norm(step) < step_tol:
            model, _ = _model(est, lengths, measured)
            dS = pose_error(model, measured)
            history.append(_record(it + 1, est, dS, w, np.zeros(N_PARAMS), rank))
            return est, True, f"step below {step_tol:g} mm after {it + 1} iterations (|dE_S| = {np.linalg.norm(dS * w):.3g})"
    raise AssertionError("unreachable")


def _levenberg_marquardt(
    start: Geometry, lengths: np.ndarray, measured: np.ndarray, w: np.ndarray, max_iter: int, step_tol: float, prior: np.ndarray | None, history: History
) -> tuple[Geometry, bool, str]:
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
        z = trust_region_step(system.R / d, system.qtr, delta)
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
        if rho >= 1e-4 and trial_dS is not None:  # (a finite actual reduction has trial_dS)
            x, g, model, dS = x + step, trial, trial_model, trial_dS
            system = _system(g, model, measured, w, prior=prior, dS=dS)
            history.append(_record(len(history), g, dS, w, step, 0))
        if small or predicted <= 1e-15 * system.rss:
            return (
                g,
                True,
                (
                    f"step below {step_tol:g} of the estimate (in tolerance units) after {len(history) - 1} iterations, "
                    f"{nfev + 1} evaluations (|dE_S| = {np.sqrt(system.rss):.6g})"
                ),
            )
    return g, False, f"no convergence in {max_nfev} evaluations (|dE_S| = {np.sqrt(system.rss):.6g})"


def _least_squares(
    start: Geometry,
    lengths: np.ndarray,
    measured: np.ndarray,
    w: np.ndarray,
    max_iter: int,
    step_tol: float,
    jacobian: JacobianMode,
    loss: Loss,
    prior: np.ndarray | None,
    history: History,
) -> tuple[Geometry, bool, str]:
    """Levenberg-Marquardt (or trust-region reflective with a robust loss), with
    the MAP prior rows when ``prior`` is given. Returns ``(estimate, converged, message)``."""
    from scipy.optimize import (
        least_squares,
    )  # imported where used: scipy.optimize costs a quarter of a second to import, paid by every command that loads the run kinds

    W = np.tile(w, len(measured))
    x0 = np.zeros(N_PARAMS)
    cache: dict = {}

    def model_at(x: np.ndarray) -> tuple[Geometry, np.ndarray, np.ndarray]:
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            g = start.perturbed(x)
            cache[key] = (g,) + _model(g, lengths, measured)
        return cache[key]

    def residual(x: np.ndarray) -> np.ndarray:
        _g, model, ok = model_at(x)
        r = np.where(np.isfinite(model).all(axis=-1, keepdims=True), pose_error(model, measured), 1e3)
        r = (r * w).ravel()
        if prior is not None:
            r = np.concatenate([r, (start.errors + x) / prior])
        return r

    def jac(x: np.ndarray) -> np.ndarray:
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


def _off_symmetries(start: Geometry, est: Geometry) -> Geometry:
    """``est`` with its change from ``start`` along the exact symmetries removed: damped least
    squares has no preference there and can drift by millimetres (the poses do not change)."""
    N = structural_null_space()
    x = est.errors - start.errors
    return start.perturbed(x - N @ (N.T @ x))
