"""Calibration from laser tracker measurements (:func:`calibrate_tracker`): the structure errors,
the tracker's registration and the targets' offsets (and 6-DOF probes' mounts) identified together
from target points measured in the tracker's frame, by the paper's iteration, Levenberg-Marquardt
or MAP on the reduced system of :mod:`.reduced`; the measurement model is :mod:`.tracker_model`'s,
the naming of what the data cannot identify :mod:`.null_space`'s."""

from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import N_PARAMS
from ..mechanism.forward import forward_kinematics
from ..mechanism.geometry import Geometry
from ..mechanism.quaternions import check_quaternion, matrix_from_quaternion
from ..options import LOSSES, Loss
from ..validation import check_choice
from .null_space import known_null_directions, name_null_space
from .tracker_model import (
    DEFAULT_ORIENTATION_SIGMA,
    DEFAULT_POSITION_SIGMA,
    TrackerSetup,
    orientation_residual,
    predict_target_points,
    probe_orientations,
    rigid_fit,
    rotation_angle_deg,
    scipy_rotation,
    target_points,
    tracker_jacobians,
    tracker_parameter_names,
)

#: The methods of :func:`calibrate_tracker`.
TRACKER_METHODS: tuple[str, ...] = ("paper", "lm", "map")


def _observations(
    pose_index: ArrayLike,
    target_index: ArrayLike,
    points: ArrayLike,
    setup: TrackerSetup,
    n_poses: int,
    sigma: ArrayLike,
    orientations: ArrayLike | None = None,
    orientation_sigma: ArrayLike = DEFAULT_ORIENTATION_SIGMA,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The observations checked: pose and target indices (R,), points (R, 3) mm, sigma (R,) mm,
    the probes' measured orientations (R, 3, 3; identity on rows of targets that are no probe)
    and their sigma (R,) rad."""
    pose_index = np.asarray(pose_index)
    target_index = np.asarray(target_index)
    points = np.asarray(points, dtype=float)
    R, n_targets = len(points), setup.n_targets
    if points.shape != (R, 3) or pose_index.shape != (R,) or target_index.shape != (R,):
        raise ValueError(
            f"The 'points' (R, 3), 'pose_index' (R,) and 'target_index' (R,) arguments must agree; got {points.shape}, {pose_index.shape}, {target_index.shape}"
        )
    if not np.issubdtype(pose_index.dtype, np.integer) or not np.issubdtype(target_index.dtype, np.integer):
        raise ValueError("The 'pose_index' and 'target_index' arguments must be integer arrays")
    if R and (pose_index.min() < 0 or pose_index.max() >= n_poses or target_index.min() < 0 or target_index.max() >= n_targets):
        raise ValueError(f"The 'pose_index' and 'target_index' arguments must index {n_poses} poses and {n_targets} targets")
    if not np.all(np.isfinite(points)):
        raise ValueError("The 'points' argument must be finite")
    s = np.broadcast_to(np.asarray(sigma, dtype=float), (R,)).copy()
    if not np.all(np.isfinite(s) & (s > 0)):
        raise ValueError(f"The 'sigma' argument must be positive and finite; got {sigma!r}")
    rotations = np.broadcast_to(np.eye(3), (R, 3, 3)).copy()
    s_o = np.broadcast_to(np.asarray(orientation_sigma, dtype=float), (R,)).copy()
    probe = setup.probe_index[target_index] >= 0 if R else np.zeros(0, bool)
    if probe.any():
        if orientations is None:
            raise ValueError(f"The 'orientations' argument is needed: the setup's probes {setup.probes} read orientations")
        q = np.asarray(orientations, dtype=float)
        if q.shape != (R, 4):
            raise ValueError(f"The 'orientations' argument must have shape ({R}, 4) (a unit quaternion q0..q3 per observation); got {q.shape}")
        q = check_quaternion(np.where(probe[:, None], q, [1.0, 0.0, 0.0, 0.0]), "orientations")  # the rows of the probes only
        rotations[probe] = matrix_from_quaternion(q[probe] / np.linalg.norm(q[probe], axis=1, keepdims=True))
        if not np.all(np.isfinite(s_o[probe]) & (s_o[probe] > 0)):
            raise ValueError(f"The 'orientation_sigma' argument must be positive and finite; got {orientation_sigma!r}")
    return pose_index, target_index, points, s, rotations, s_o


def tracker_system(
    geometry: Geometry,
    lengths: np.ndarray,
    setup: TrackerSetup,
    pose_index: np.ndarray,
    target_index: np.ndarray,
    points: np.ndarray,
    sigma: np.ndarray,
    guess: np.ndarray | None = None,
    chunk: int = 4096,
    free: np.ndarray | None = None,
    orientations: np.ndarray | None = None,
    orientation_sigma: np.ndarray | None = None,
    loss: Loss = "linear",
    newton: bool = True,
) -> tuple:
    """The weighted first-order system of the observations at ``(geometry, setup)``:
    ``(ReducedSystem of (J / sigma, residual / sigma), model poses (N, 7), converged (N,), rms mm,
    orientation rms deg)``, built over chunks of ``chunk`` poses (memory linear in one chunk);
    3 rows per observation and 3 more per observation of a probe (``orientations`` (R, 3, 3),
    ``orientation_sigma`` (R,) rad); the columns of parameters not ``free`` (P,) bool are zero.
    With a robust ``loss`` the whitened rows are rescaled (:func:`.robust.robust_rows`, ``newton``
    for a trust region, else reweighted) and the
    system's ``cost`` is ``sum rho(z)``; the RMS figures are of the residuals, not rescaled."""
    from .reduced import reduce_rows
    from .robust import robust_rows

    poses, ok = forward_kinematics(geometry, lengths, guess)
    if not ok.all():
        raise ValueError(f"The model does not assemble at {int(np.count_nonzero(~ok))} of the {len(ok)} poses (first: pose {int(np.flatnonzero(~ok)[0])})")
    order = np.argsort(pose_index, kind="stable")
    starts = np.searchsorted(pose_index[order], np.arange(0, len(lengths) + chunk, chunk))
    slot = setup.probe_index
    probes = len(setup.probes) > 0
    sq, sq_o, n_o, cost = 0.0, 0.0, 0, 0.0

    def blocks() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        nonlocal sq, sq_o, n_o, cost
        for lo in range(0, len(lengths), chunk):
            rows = order[starts[lo // chunk] : starts[lo // chunk + 1]]
            if not len(rows):
                continue
            p, t = pose_index[rows] - lo, target_index[rows]
            sub = poses[lo : lo + chunk]
            Jp, Jo = tracker_jacobians(geometry, sub, setup, orientation=probes)
            J = Jp[p, t]  # (r, 3, P)
            r = points[rows] - target_points(sub, setup)[p, t]  # (r, 3)
            sq += float(np.sum(r * r))
            J, r = J / sigma[rows][:, None, None], r / sigma[rows][:, None]
            k = slot[t]
            if probes and (k >= 0).any():
                assert orientations is not None and orientation_sigma is not None  # probes: both given
                o = rows[k >= 0]
                po, ko = p[k >= 0], k[k >= 0]
                ro = orientation_residual(orientations[o], probe_orientations(sub, setup)[po, ko])  # (ro, 3) rad
                sq_o += float(np.sum(ro * ro))
                n_o += len(o)
                J = np.concatenate([J, Jo[po, ko] / orientation_sigma[o][:, None, None]])
                r = np.concatenate([r, ro / orientation_sigma[o][:, None]])
            if free is not None:
                J = J * free
            J, r = J.reshape(-1, J.shape[-1]), r.reshape(-1)
            if loss != "linear":  # rescaled to the robust objective's Gauss-Newton rows
                J, r, block_cost = robust_rows(J, r, loss, newton)
                cost += block_cost
            yield J, r

    system = reduce_rows(blocks())
    if loss != "linear":
        system = replace(system, cost=cost)
    rms_o = float(np.degrees(np.sqrt(sq_o / n_o))) if n_o else float("nan")
    return system, poses, ok, float(np.sqrt(sq / max(len(points), 1))), rms_o


@dataclass(frozen=True)
class TrackerCalibration:
    """What :func:`calibrate_tracker` found.

    Attributes
    ----------
    geometry : Geometry
        The identified structure (start + the 23 errors found).
    setup : TrackerSetup
        The identified registration and target offsets.
    names : tuple of str
        The extended parameters (:func:`tracker_parameter_names`), (P,).
    standard_errors : ndarray, shape (P,)
        Of the identified parameters (mm; rad for the registration's rotation), from the final
        system; inf along what cannot be identified.
    rank : int
        Of the column-normalised first-order system, at most P.
    null_space : ndarray, shape (P, P - rank)
        What the measurements cannot identify, orthonormal in column-normalised units, given in
        parameter units; :attr:`null_combinations` names it.
    null_combinations : tuple of str
    covariance : ndarray, shape (P, P)
        Of the estimate: the pseudo-inverse of the weighted normal matrix (of the identifiable
        part, in column-normalised units) times the residual variance per degree of freedom;
        with ``"map"``, the posterior's. Its diagonal's root is ``standard_errors`` where finite.
    iterations : int
    converged : bool
    rms_before, rms_after : float
        RMS distance between the measured and the predicted target points, mm, at the start and at the end.
    history : list of dict
        Per iteration: ``iteration, rms_mm, step_norm, rank`` and the change from the start:
        ``structure_change_mm`` (RMS of the 23 errors), ``registration_shift_mm``,
        ``registration_turn_deg`` (from the starting registration), ``offsets_change_mm`` (RMS);
        with probes also ``orientation_rms_deg`` and ``mounts_turn_deg`` (the largest).
    orientation_rms_before, orientation_rms_after : float
        RMS angle between the probes' measured and predicted orientations, deg (nan without probes).
    """

    geometry: Geometry
    setup: TrackerSetup
    names: tuple
    standard_errors: np.ndarray
    rank: int
    null_space: np.ndarray
    null_combinations: tuple
    covariance: np.ndarray
    iterations: int
    converged: bool
    rms_before: float
    rms_after: float
    history: list
    orientation_rms_before: float = float("nan")
    orientation_rms_after: float = float("nan")


def _iteration_record(it: int, now: tuple, before: tuple, rms: tuple, step: np.ndarray, rank: int) -> dict:
    """An iteration's record of :func:`calibrate_tracker`: the fit and the change from the start,
    split by parameter kind (``now``, ``before``: ``(geometry, setup)``, the iterate and the start)."""
    (g, st), (start, first) = now, before
    turn = rotation_angle_deg(st.rotation @ first.rotation.T)
    probes = {}
    if len(st.probes):
        turned = np.degrees(scipy_rotation().from_matrix(st.mounts @ np.swapaxes(first.mounts, -1, -2)).magnitude())
        probes = {"orientation_rms_deg": rms[1], "mounts_turn_deg": float(turned.max())}
    return {
        "iteration": it,
        "rms_mm": rms[0],
        "step_norm": float(np.linalg.norm(step)),
        "rank": rank,
        "structure_change_mm": float(np.sqrt(np.mean((g.errors - start.errors) ** 2))),
        "registration_shift_mm": float(np.linalg.norm(st.translation - first.translation)),
        "registration_turn_deg": float(turn),
        "offsets_change_mm": float(np.sqrt(np.mean((st.offsets - first.offsets) ** 2))),
        **probes,
    }


def _rank_null_space_covariance(system: Any, rcond: float, prior: np.ndarray | None = None) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """``(rank, null space of the column-normalised R (P, P - rank), column norms (P,), covariance
    (P, P))`` of a reduced system; with a MAP ``prior`` (P,) (inf: no prior) the posterior's
    covariance, else the least-squares one scaled by the residual variance."""
    from .reduced import column_norms

    P = system.R.shape[1]
    c = column_norms(system.R)
    _, s, Vt = np.linalg.svd(system.R / c, full_matrices=False)
    rank = int(np.count_nonzero(s > rcond * s[0]))
    null_normalised = Vt[rank:].T if rank < P else np.zeros((P, 0))
    if Vt.shape[0] < P:  # the rows of R can be fewer than P: the null space is then all of it beyond the rows
        import scipy.linalg

        null_normalised = scipy.linalg.null_space(Vt[:rank])
    if prior is not None:
        rows = np.isfinite(prior)
        covariance = np.linalg.inv(system.R.T @ system.R + np.diag(np.where(rows, 1.0 / np.where(rows, prior, 1.0) ** 2, 0.0)))
    else:
        dof = system.rows - rank
        V = Vt[:rank].T
        covariance = ((V / s[:rank] ** 2) @ V.T) / np.outer(c, c) * (system.rss / dof if dof > 0 else np.nan)
    return rank, null_normalised, c, covariance


def calibrate_tracker(
    start: Geometry,
    setup: TrackerSetup,
    lengths: ArrayLike,
    pose_index: ArrayLike,
    target_index: ArrayLike,
    points: ArrayLike,
    *,
    sigma: float | ArrayLike = DEFAULT_POSITION_SIGMA,
    max_iter: int = 30,
    step_tol: float = 1e-11,
    rcond: float | None = None,
    free: ArrayLike | None = None,
    method: str = "paper",
    target_tolerance: float = 1.0,
    orientations: ArrayLike | None = None,
    orientation_sigma: float | ArrayLike = DEFAULT_ORIENTATION_SIGMA,
    loss: Loss = "linear",
) -> TrackerCalibration:
    """Identify the structure, the registration and the target offsets together from target
    points measured in the tracker frame (Gauss-Newton with the minimum-norm truncated-SVD step
    of the column-normalised system, as the paper's method, on the extended parameters).

    Parameters
    ----------
    start : Geometry
        The structure to start from (the nominal one, or a previous calibration).
    setup : TrackerSetup
        The starting registration and offsets (:func:`register_tracker` gives the registration).
    lengths : array-like, shape (N, 3)
        Commanded limb lengths of each pose, mm.
    pose_index, target_index : array-like of int, shape (R,)
        Which pose and which target each observation is of.
    points : array-like, shape (R, 3)
        Measured target positions, mm, tracker frame.
    sigma : float or array-like, shape (R,)
        Each observation's position uncertainty, mm (the weights are 1 / sigma).
    max_iter, step_tol : int, float
        At most ``max_iter`` steps (with a robust ``loss``, as many again from the
        least-squares fit); converged when the largest step component is below ``step_tol``
        (mm, rad).
    rcond : float, optional
        Relative singular-value cut-off (default :data:`~ucr3core.calibration.reduced.RCOND`).
    free : array-like of bool, shape (P,), optional
        Which parameters are identified (default all); the others keep their start values
        (e.g. the registration and offsets alone, for the nominal structure's accuracy).
    method : {"paper", "lm", "map"}
        ``"paper"``: Gauss-Newton with the minimum-norm truncated-SVD step (eq. 23);
        ``"lm"``: Levenberg-Marquardt (MINPACK's trust region, in the variables scaled by the
        first system's column norms); ``"map"``: Gauss-Newton on the data and a prior, the
        structure errors about the start's with its tolerances and the offsets about the
        start's with ``target_tolerance`` (the registration has none), full rank.
    target_tolerance : float
        The offsets' prior standard deviation, mm (``"map"``; the mounts have none).
    orientations : array-like, shape (R, 4), optional
        Measured orientations (unit quaternions q0..q3, probe frame to tracker frame) of the
        observations of the setup's probes (other rows are not read); needed when it has probes.
    orientation_sigma : float or array-like, shape (R,)
        Their uncertainty, rad (default :data:`DEFAULT_ORIENTATION_SIGMA`).
    loss : {"linear", "soft_l1", "huber", "cauchy", "arctan"}
        The loss of each whitened residual component, ``rho((r / sigma)^2)`` (:mod:`.robust`;
        the scale is ``sigma``, as ``f_scale = 1`` on the base frame's fit): with any but
        ``"linear"``, the fit starts from the least-squares one and goes on to a stationary point
        of ``sum rho``: ``"lm"`` on the rows rescaled as scipy's trust region does (accepting
        a step by that objective), the undamped methods by iteratively reweighted least squares
        (:func:`.robust.robust_rows`); the standard errors are those of the rescaled system at
        the end.

    Returns
    -------
    TrackerCalibration
    """
    from ..mechanism.kinematics import check_lengths
    from .reduced import RCOND, reduce_rows, reduced_standard_errors

    if method not in TRACKER_METHODS:
        raise ValueError(f"The 'method' argument must be one of {TRACKER_METHODS}; got {method!r}")
    check_choice(loss, LOSSES, "loss")
    rcond = RCOND if rcond is None else float(rcond)
    lengths = check_lengths(lengths)
    pose_index, target_index, points, sig, rotations, sig_o = _observations(
        pose_index, target_index, points, setup, len(lengths), sigma, orientations, orientation_sigma
    )
    names = tracker_parameter_names(setup.targets, setup.probes)
    mask = None if free is None else np.asarray(free, dtype=bool)
    if mask is not None and mask.shape != (len(names),):
        raise ValueError(f"The 'free' argument must be {len(names)} booleans (one per parameter of tracker_parameter_names); got shape {mask.shape}")
    first = setup
    # the MAP prior: the structure errors about the start's with the tolerances, the offsets about the start's with
    # target_tolerance, the registration free (a parameter with no tolerance held at the start by a tiny sigma)
    n_mounts = 3 * len(setup.probes)
    structure_prior = np.where(start.tolerances > 0, start.tolerances, 1e-9)
    prior = np.r_[structure_prior, np.full(6, np.inf), np.full(3 * setup.n_targets, float(target_tolerance)), np.full(n_mounts, np.inf)]

    def system_at(g: Geometry, st: TrackerSetup, guess: np.ndarray | None, robust: Loss = loss, newton: bool = method == "lm") -> tuple:
        observations = (pose_index, target_index, points, sig)
        return tracker_system(g, lengths, st, *observations, guess, free=mask, orientations=rotations, orientation_sigma=sig_o, loss=robust, newton=newton)

    def evaluate_with(robust: Loss) -> Any:
        def evaluate(g: Geometry, st: TrackerSetup, guess: np.ndarray | None) -> tuple:
            system, guess, ok, *rms = system_at(g, st, guess, robust)  # a ValueError where the model does not assemble
            if method == "map":  # the prior's rows below the data's: (x - x_start) / sigma
                x = np.r_[g.errors - start.errors, np.zeros(6), (st.offsets - first.offsets).ravel(), np.zeros(n_mounts)]
                rows = np.isfinite(prior)
                A, b = np.eye(len(names))[rows] / prior[rows, None], -x[rows] / prior[rows]
                data = system
                system = reduce_rows([(data.R, data.qtr), (A, b)])
                if data.cost is not None:  # a robust loss on the data; the prior's rows are squares
                    system = replace(system, cost=data.cost + float(b @ b))
            return system, guess, rms

        return evaluate

    def moved(g: Geometry, st: TrackerSetup, step: np.ndarray) -> tuple[Geometry, TrackerSetup]:
        return g.perturbed(step[:N_PARAMS]), st.stepped(step[N_PARAMS:])

    def record(it: int, g: Geometry, st: TrackerSetup, rms: tuple, step: np.ndarray, rank: int) -> dict:
        return _iteration_record(it, (g, st), (start, first), rms, step, rank)

    system, guess, rms = evaluate_with("linear")(start, setup, None)
    rms_before = rms
    state, history, converged = _iterate(
        evaluate_with("linear"), moved, record, (start, setup, system, guess, rms), method=method, max_iter=max_iter, step_tol=step_tol, rcond=rcond
    )
    if loss != "linear":  # then the robust objective, from the least-squares fit (its rescaled rows need a near start)
        geometry, setup, _, guess, rms = state
        done = len(history)
        system = evaluate_with(loss)(geometry, setup, guess)[0]
        state, more, converged = _iterate(
            evaluate_with(loss),
            moved,
            lambda it, *a: record(done + it, *a),
            (geometry, setup, system, guess, rms),
            method=method,
            max_iter=max_iter,
            step_tol=step_tol,
            rcond=rcond,
        )
        history += more
    geometry, setup, system, guess, rms = state
    history.append(record(len(history), geometry, setup, rms, np.zeros(len(names)), history[-1]["rank"] if history else 0))  # the final point
    # the covariance of the data's rows (without the prior's; with a robust loss, reweighted: the scaled rows' rss is no variance)
    data_system = system_at(geometry, setup, guess, newton=False)[0] if method == "map" or loss != "linear" else system
    rank, null_normalised, c, covariance = _rank_null_space_covariance(data_system, rcond, prior if method == "map" else None)
    null = null_normalised / c[:, None]
    return TrackerCalibration(
        geometry=geometry,
        setup=setup,
        names=names,
        standard_errors=reduced_standard_errors(data_system, rcond, prior_sigma=prior if method == "map" else None),
        rank=rank,
        null_space=null,
        null_combinations=name_null_space(null_normalised, c, known_null_directions(geometry, setup), names),
        covariance=covariance,
        iterations=len(history) - 1,
        converged=converged,
        rms_before=rms_before[0],
        rms_after=rms[0],
        history=history,
        orientation_rms_before=rms_before[1],
        orientation_rms_after=rms[1],
    )


def _iterate(evaluate: Any, moved: Any, record: Any, state: tuple, *, method: str, max_iter: int, step_tol: float, rcond: float) -> tuple:
    """The iteration of :func:`calibrate_tracker` from ``state``, ``(geometry, setup, system,
    guess, rms)`` at the start: ``(state at the end, history, converged)``.

    ``evaluate(g, st, guess)`` is the weighted system at a point, ``moved(g, st, step)`` the
    point after a step, ``record(it, g, st, rms, step, rank)`` an iteration's record (one per
    iteration: ``it`` is its place in the history). ``"lm"`` takes trust-region
    steps in the variables scaled by the first system's column norms (a rejected step is no
    iteration); the others, the minimum-norm truncated-SVD step, halved (at most
    :data:`~.reduced.MAX_HALVINGS` times) while the model does not assemble at every pose after it: a
    first step from a rough registration can overshoot at poses near the workspace's edge."""
    from .reduced import MAX_HALVINGS, column_norms, truncated_lstsq, trust_region_step

    geometry, setup, system, guess, rms = state
    history: list[dict] = []
    converged = False
    scale = column_norms(system.R)  # the variables of the trust region (lm): z = scale x
    delta = 100.0
    it = 0
    while it < max_iter and not converged:
        if method == "lm":
            z = trust_region_step(system.R / scale, system.qtr, delta, rcond)
            step = z / scale
            Rs = system.R @ step
            predicted = float(2.0 * system.qtr @ Rs - Rs @ Rs)  # rss - |qtr - R step|^2, without the cancellation of a large rss
            trial = moved(geometry, setup, step)
            try:
                t_system, t_guess, t_rms = evaluate(trial[0], trial[1], guess)
                actual = system.objective - t_system.objective  # with a robust loss, its objective
            except ValueError:  # the trial does not assemble: shrink
                actual = -np.inf
            rho = actual / predicted if predicted > 0 else -1.0
            size = float(np.linalg.norm(z))
            delta = 0.25 * size if rho < 0.25 else (2 * size if rho > 0.75 and size >= 0.95 * delta else delta)
            converged = bool(np.max(np.abs(step)) < step_tol or predicted <= 1e-15 * max(system.objective, 1e-300))
            if rho < 1e-4:
                if size < 1e-14:
                    converged = True
                continue  # a rejected step: not an iteration
            history.append(record(it, geometry, setup, rms, step, 0))
            (geometry, setup), system, guess, rms = trial, t_system, t_guess, t_rms
        else:
            step, rank = truncated_lstsq(system.R, system.qtr, rcond)
            for halving in range(MAX_HALVINGS + 1):  # a step that leaves the mechanism somewhere is halved
                trial = moved(geometry, setup, step)
                try:
                    t_system, t_guess, t_rms = evaluate(trial[0], trial[1], guess)
                    break
                except ValueError:
                    if halving == MAX_HALVINGS:
                        raise
                    step = step / 2
            history.append(record(it, geometry, setup, rms, step, rank))
            (geometry, setup), system, guess, rms = trial, t_system, t_guess, t_rms
            converged = bool(np.max(np.abs(step)) < step_tol)
        it += 1
    return (geometry, setup, system, guess, rms), history, converged


def register_tracker(
    start: Geometry,
    setup: TrackerSetup,
    lengths: ArrayLike,
    pose_index: ArrayLike,
    target_index: ArrayLike,
    points: ArrayLike,
    orientations: ArrayLike | None = None,
) -> TrackerSetup:
    """The starting registration of :func:`calibrate_tracker`: the rigid fit (:func:`rigid_fit`)
    of the start model's target points onto the measured ones; with probes, each probe's mount
    is the mean (scipy's ``Rotation.mean``) of ``(R D_j)^T Q_j`` over its observations.

    Parameters
    ----------
    start : Geometry
    setup : TrackerSetup
        Its offsets, targets and probes are kept; its registration (and mounts) replaced.
    lengths : array-like, shape (N, 3)
        Commanded limb lengths, mm.
    pose_index, target_index : array-like of int, shape (R,)
    points : array-like, shape (R, 3)
        Measured target points, mm, tracker frame.
    orientations : array-like, shape (R, 4), optional
        Measured orientations of the probes' observations (unit quaternions q0..q3, probe frame
        to tracker frame); needed when the setup has probes.

    Returns
    -------
    TrackerSetup
    """
    pi, ti, measured, _, rotations, _ = _observations(pose_index, target_index, points, setup, len(np.asarray(lengths)), 1.0, orientations)
    base = replace(setup, rotation=np.eye(3), translation=np.zeros(3))
    model, poses, ok = predict_target_points(start, lengths, base)
    keep = ok[pi]
    R, t = rigid_fit(model[pi[keep], ti[keep]], measured[keep])
    if not setup.probes:
        return replace(setup, rotation=R, translation=t)
    D = matrix_from_quaternion(poses[:, 3:])
    mounts = []
    for name in setup.probes:
        rows = np.flatnonzero(keep & (ti == setup.targets.index(name)))
        if not len(rows):
            raise ValueError(f"The probe {name!r} has no observation at a pose that assembles: its mount cannot be estimated")
        mounts.append(scipy_rotation().from_matrix(np.swapaxes(R @ D[pi[rows]], -1, -2) @ rotations[rows]).mean().as_matrix())
    return replace(setup, rotation=R, translation=t, mounts=np.array(mounts))


def held_out_errors(
    calibration: TrackerCalibration,
    lengths: ArrayLike,
    pose_index: ArrayLike,
    target_index: ArrayLike,
    points: ArrayLike,
    orientations: ArrayLike | None = None,
) -> tuple[float, float]:
    """How far a calibrated model (structure, registration, offsets, mounts) puts observations it
    was not fitted to: the held-out target points and, with 6-DOF probes, their orientations.

    Parameters
    ----------
    calibration : TrackerCalibration
        The geometry and setup to predict with (:func:`calibrate_tracker`).
    lengths : array-like, shape (N, 3)
        Commanded limb lengths of every pose the observations index, mm.
    pose_index, target_index : array-like of int, shape (K,)
        Each observation's pose (into ``lengths``) and target (into the setup's targets).
    points : array-like, shape (K, 3)
        The measured target points, mm, tracker frame.
    orientations : array-like, shape (K, 4), optional
        The measured orientations (unit quaternions, scalar first) of the observations; only
        those of probes are read.

    Returns
    -------
    distance, angle : float
        RMS distance of the points to the model's, mm; RMS angle of the probes' orientations
        to the model's, deg (NaN without probe observations); both NaN without observations.
    """
    pj, tk, points = np.asarray(pose_index), np.asarray(target_index), np.asarray(points, dtype=float)
    if not len(pj):
        return np.nan, np.nan
    model, poses, _ = predict_target_points(calibration.geometry, lengths, calibration.setup)
    distance = float(np.sqrt(np.mean(np.sum((model[pj, tk] - points) ** 2, axis=1))))
    slot = calibration.setup.probe_index[tk]
    if orientations is None or not (slot >= 0).any():
        return distance, np.nan
    measured = matrix_from_quaternion(np.asarray(orientations, dtype=float)[slot >= 0])
    turn = orientation_residual(measured, probe_orientations(poses, calibration.setup)[pj[slot >= 0], slot[slot >= 0]])
    return distance, float(np.degrees(np.sqrt(np.mean(np.sum(turn**2, axis=1)))))
