"""Monte-Carlo tolerance studies with the full nonlinear model.

The paper's statistical model (eq. 15-21) is linear: ``dE_S = T_R dE_R``.
Here each error sample ``dE_R`` is a perturbed geometry whose forward
kinematics is solved at the commanded lengths of every workspace pose
(batched, warm-started from the linear prediction ``nominal + T_R dE_R``,
which shares the Jacobian work across samples), and the pose error against
the nominal pose is accumulated batch by batch:

* per pose and component ``[dx_E, dy_E, dz_E, dq1, dq2, dq3]``: mean and
  standard deviation (streaming moments up to the fourth, merged with the
  formulas of Chan and Pebay, so memory does not grow with the number of
  samples);
* the position error norm (mm) and the orientation error angle (deg): mean,
  standard deviation, maximum, and the 50th, 95th and 99th percentiles, per
  pose and over the workspace, from fixed-bin histograms whose range is set
  by the linear model (12 linear standard deviations, 4096 bins; values
  beyond are kept exactly), so the result does not depend on the batch size;
* the linear model's standard deviation of eq. (19) per pose and component
  beside the Monte Carlo one, and their ratio with a confidence interval.

Samples whose forward kinematics does not converge (an unreachable or
singular perturbed pose) are counted and left out of every statistic.

Error distributions, per parameter, with ``t`` its tolerance:
``"normal"`` (standard deviation ``t``, as the paper reads Table 1),
``"uniform"`` (within ``+-t``, standard deviation ``t / sqrt 3``) and
``"truncnorm"`` (standard deviation parameter ``t``, truncated at ``+-3 t``).
Samples are drawn by inverse CDF from one stream of uniforms, in sample
order, so a seed gives the same samples whatever the batch size.
"""

from dataclasses import dataclass, field

import numpy as np
from scipy import special, stats
from scipy.stats import qmc

from .constants import N_PARAMS, PARAM_NAMES
from .error_model import error_jacobian
from .geometry import check_errors, vector_from_names
from .history import History
from .kinematics import FK_TOL, SINGULAR_RATIO, check_lengths, check_poses, compiled_kernels, forward_kinematics
from .quaternions import angle_jacobian_from_quaternion_error, matrix_from_quaternion, quaternion_conjugate, quaternion_product, rotation_angle
from .sensitivity import sensitivity_percentages

DISTRIBUTIONS = ("normal", "uniform", "truncnorm")
#: Truncation of ``"truncnorm"``, in standard deviations.
TRUNCATION = 3.0
PERCENTILES = (50, 95, 99)
N_BINS = 4096
RANGE_SIGMAS = 12.0
_TRUNC_STD = float(stats.truncnorm(-TRUNCATION, TRUNCATION).std())


# --------------------------------------------------------------------------- inputs
def resolve_tolerances(geometry, tolerances=None, scale=1.0, overrides=None):
    """The 23 tolerances of a study (mm): base (default Table 1), times ``scale``,
    then per-parameter ``overrides`` ``{name: tolerance}`` (not scaled)."""
    base = geometry.tolerances if tolerances is None else check_errors(tolerances, "tolerances")
    try:
        scale = float(scale)
    except (TypeError, ValueError):
        raise ValueError(f"The 'scale' parameter must be a non-negative number; got {scale!r}") from None
    if not (np.isfinite(scale) and scale >= 0):
        raise ValueError(f"The 'scale' parameter must be a non-negative number; got {scale!r}")
    tol = base * scale
    if overrides:
        tol = vector_from_names(overrides, "overrides", default=tol)
    if np.any(tol < 0) or not np.all(np.isfinite(tol)):
        raise ValueError(f"The tolerances must be finite and non-negative; got {tol}")
    return tol


def resolve_distributions(distribution):
    """Per-parameter distribution names (23,) from a name or ``{name: distribution}``
    (unnamed parameters ``"normal"``)."""
    if isinstance(distribution, str):
        names = [distribution] * N_PARAMS
    elif isinstance(distribution, dict):
        unknown = sorted(set(distribution) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(f"The 'distribution' argument has unknown parameter names {unknown}")
        names = [distribution.get(n, "normal") for n in PARAM_NAMES]
    else:
        raise ValueError(f"The 'distribution' argument must be one of {DISTRIBUTIONS} or a dict of them; got {distribution!r}")
    bad = sorted({n for n in names if n not in DISTRIBUTIONS})
    if bad:
        raise ValueError(f"The 'distribution' argument must be one of {DISTRIBUTIONS}; got {bad}")
    return tuple(names)


def error_std(distributions, tolerances):
    """Standard deviation of each parameter error (23,), mm."""
    factor = {"normal": 1.0, "uniform": 1.0 / np.sqrt(3.0), "truncnorm": _TRUNC_STD}
    return np.array([factor[d] for d in distributions]) * tolerances


def errors_from_uniform(u, distributions, tolerances):
    """Parameter errors ``(..., 23)`` from uniforms in (0, 1) by inverse CDF."""
    u = np.asarray(u, dtype=float)
    out = np.empty_like(u)
    kinds = np.array(distributions)
    for kind in DISTRIBUTIONS:
        cols = np.flatnonzero(kinds == kind)
        if not cols.size:
            continue
        x = u[..., cols]
        if kind == "normal":
            z = special.ndtri(x)
        elif kind == "uniform":
            z = 2.0 * x - 1.0
        else:
            lo = special.ndtr(-TRUNCATION)
            z = special.ndtri(lo + x * (1.0 - 2.0 * lo))
        out[..., cols] = z * tolerances[cols]
    return out


def scipy_distribution(kind, tolerance):
    """The frozen ``scipy.stats`` distribution of one parameter error."""
    if kind == "normal":
        return stats.norm(0.0, tolerance)
    if kind == "uniform":
        return stats.uniform(-tolerance, 2 * tolerance)
    return stats.truncnorm(-TRUNCATION, TRUNCATION, scale=tolerance)


# --------------------------------------------------------------------------- streaming statistics
class Moments:
    """Streaming count, mean and central moments 2-4 of arrays, with masks.

    :meth:`add` takes a batch ``(B, ...)`` and a mask ``(B, ...)``; batches are
    merged with the pairwise formulas of Chan et al. and Pebay (2008).
    """

    def __init__(self, shape):
        self.n = np.zeros(shape)
        self.mean = np.zeros(shape)
        self.m2 = np.zeros(shape)
        self.m3 = np.zeros(shape)
        self.m4 = np.zeros(shape)

    def add(self, x, mask):
        nb = mask.sum(axis=0).astype(float)
        xs = np.where(mask, x, 0.0)
        mb = np.divide(xs.sum(axis=0), nb, out=np.zeros_like(nb), where=nb > 0)
        d = xs - mb
        d *= mask
        d2 = d * d
        m2b, m3b, m4b = d2.sum(axis=0), (d2 * d).sum(axis=0), (d2 * d2).sum(axis=0)
        na, n = self.n, self.n + nb
        safe = np.where(n > 0, n, 1.0)
        delta = mb - self.mean
        self.m4 = (
            self.m4 + m4b + delta**4 * na * nb * (na**2 - na * nb + nb**2) / safe**3
            + 6 * delta**2 * (na**2 * m2b + nb**2 * self.m2) / safe**2
            + 4 * delta * (na * m3b - nb * self.m3) / safe
        )
        self.m3 = self.m3 + m3b + delta**3 * na * nb * (na - nb) / safe**2 + 3 * delta * (na * m2b - nb * self.m2) / safe
        self.m2 = self.m2 + m2b + delta**2 * na * nb / safe
        self.mean = self.mean + delta * nb / safe
        self.n = n

    @property
    def var(self):
        return np.divide(self.m2, self.n - 1, out=np.full_like(self.m2, np.nan), where=self.n > 1)

    @property
    def std(self):
        return np.sqrt(self.var)

    @property
    def std_se(self):
        """Standard error of the standard deviation (delta method with the sample kurtosis)."""
        n = np.where(self.n > 3, self.n, np.nan)
        var = self.m2 / n
        mu4 = self.m4 / n
        var_of_var = np.maximum(mu4 - var**2 * (n - 3) / (n - 1), 0.0) / n
        return np.sqrt(var_of_var) / (2.0 * np.sqrt(np.where(var > 0, var, np.nan)))


class Quantiles:
    """Fixed-bin histograms per pose with the values above the range kept exactly."""

    def __init__(self, n_poses, upper, n_bins=N_BINS):
        self.edges_hi = float(upper)
        self.n_bins = n_bins
        self.counts = np.zeros((n_poses, n_bins), dtype=np.int64)
        self.over_pose = []
        self.over_value = []
        self.max = np.full(n_poses, -np.inf)

    def add(self, x, mask):
        """``x``, ``mask``: (B, M)."""
        m = x.shape[1]
        pose = np.broadcast_to(np.arange(m), x.shape)[mask]
        v = x[mask]
        self.max = np.maximum(self.max, np.max(np.where(mask, x, -np.inf), axis=0))
        k = np.floor(v / self.edges_hi * self.n_bins).astype(np.int64)
        inside = k < self.n_bins
        flat = pose[inside] * self.n_bins + np.maximum(k[inside], 0)
        self.counts += np.bincount(flat, minlength=self.counts.size).reshape(self.counts.shape)
        if np.any(~inside):
            self.over_pose.append(pose[~inside])
            self.over_value.append(v[~inside])

    def _overflow(self):
        if not self.over_value:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        return np.concatenate(self.over_pose), np.concatenate(self.over_value)

    def _percentiles(self, counts, pose, value, qs):
        """Percentiles ``qs`` of each row of ``counts`` (K, n_bins) plus the exact
        overflow values (``pose`` gives their row); returns {q: (K,)}."""
        width = self.edges_hi / self.n_bins
        cum = np.cumsum(counts, axis=1)
        n_over = np.bincount(pose, minlength=len(counts)) if len(pose) else np.zeros(len(counts), dtype=np.int64)
        n = cum[:, -1] + n_over
        out = {}
        for q in qs:
            rank = q / 100.0 * n
            k = np.minimum(np.argmax(cum >= rank[:, None], axis=1), self.n_bins - 1)
            before = np.where(k > 0, np.take_along_axis(cum, np.maximum(k - 1, 0)[:, None], axis=1)[:, 0], 0)
            here = counts[np.arange(len(counts)), k]
            frac = np.divide(rank - before, here, out=np.zeros(len(counts)), where=here > 0)
            v = (k + frac) * width
            for row in np.flatnonzero(rank > cum[:, -1]):  # in the overflow: exact values
                over = np.sort(value[pose == row])
                v[row] = over[min(int(np.ceil(rank[row] - cum[row, -1])) - 1, len(over) - 1)]
            v[n == 0] = np.nan
            out[q] = v
        return out

    def percentiles(self, qs=PERCENTILES, per_pose=True):
        """``({q: (M,) per pose} or None, {q: float over the workspace})``."""
        pose, value = self._overflow()
        workspace = self._percentiles(self.counts.sum(axis=0)[None], np.zeros(len(value), dtype=np.int64), value, qs)
        workspace = {q: float(v[0]) for q, v in workspace.items()}
        return (self._percentiles(self.counts, pose, value, qs) if per_pose else None), workspace


@dataclass(frozen=True)
class ErrorSummary:
    """Statistics of an error magnitude (position mm, or orientation deg).

    ``per_pose`` maps ``"mean", "std", "p50", "p95", "p99", "max"`` to (M,)
    arrays; ``workspace`` to floats, over all poses and samples together.
    """

    per_pose: dict
    workspace: dict


@dataclass
class ToleranceStudy:
    """Result of :func:`tolerance_study`.

    Attributes
    ----------
    std, mean : ndarray, shape (M, 6)
        Monte Carlo standard deviation and mean of ``[dx_E, dy_E, dz_E, dq1, dq2, dq3]``.
    std_se : ndarray, shape (M, 6)
        Standard error of ``std``.
    linear_std : ndarray, shape (M, 6)
        The linear model (eq. 19 per component, at the distributions' standard deviations).
    ratio : ndarray, shape (M, 6)
        ``std / linear_std``; ``ratio_ci`` (M, 6, 2) its 95 % interval.
    mean_ratio, mean_ratio_se : ndarray, shape (6,)
        Workspace average of ``ratio`` and its standard error (an upper
        bound: all poses share the same error samples).
    position_error, orientation_error : ErrorSummary
    importance : dict
        ``{parameter name: {"paper", "variance_share", "variance_share_orientation",
        "sobol_first", "sobol_first_ci", "sobol_total", "sobol_total_ci"}}``.
    n_samples, n_failed : int
        Error samples drawn; (sample, pose) solves that did not converge.
    n_failed_per_pose : ndarray, shape (M,)
    history : list of dict
        One record per batch (running statistics and standard errors).
    tolerances, sigma : ndarray, shape (23,)
    distributions : tuple of str
    """

    std: np.ndarray
    mean: np.ndarray
    std_se: np.ndarray
    linear_std: np.ndarray
    ratio: np.ndarray
    ratio_ci: np.ndarray
    mean_ratio: np.ndarray
    mean_ratio_se: np.ndarray
    position_error: ErrorSummary
    orientation_error: ErrorSummary
    importance: dict
    n_samples: int
    n_failed: int
    n_failed_per_pose: np.ndarray
    history: list
    tolerances: np.ndarray
    sigma: np.ndarray
    distributions: tuple
    stopped_early: bool = False
    notes: list = field(default_factory=list)

    def summary(self):
        """Flat workspace-level metrics (for tables)."""
        out = {"n_samples": self.n_samples, "n_failed": self.n_failed}
        for prefix, s in (("position", self.position_error), ("orientation", self.orientation_error)):
            for k, v in s.workspace.items():
                out[f"{prefix}_{k}"] = v
        for j, c in enumerate(("x", "y", "z", "q1", "q2", "q3")):
            out[f"ratio_{c}"] = float(self.mean_ratio[j])
        return out


# --------------------------------------------------------------------------- the study
class _Grid:
    """What a study shares across samples: the nominal poses, ``T_R`` and the
    factored nominal constraint Jacobian of every pose."""

    def __init__(self, geometry, lengths, nominal, T_R):
        from .kinematics import _limb_vectors, _origin_from_pose, constraint_jacobian

        self.geometry, self.lengths, self.nominal, self.T_R = geometry, lengths, nominal, T_R
        p, D = _origin_from_pose(nominal, geometry.L_OE)
        w, d = _limb_vectors(p, D, geometry.base_joints, geometry.platform_joints)
        self.J = np.ascontiguousarray(constraint_jacobian(w, d, geometry.axes)[0])
        self._lu = None

    def lu(self):
        if self._lu is None:
            self._lu = compiled_kernels("numba").factor_jacobians(self.J)[:2]
        return self._lu

    def subset(self, rows):
        return _Grid(self.geometry, self.lengths[rows], self.nominal[rows], self.T_R[rows])


def _batch_solve(grid, dE, backend):
    """Forward kinematics of ``B`` perturbed geometries at the ``M`` poses of
    ``grid``: poses (B, M, 7), ok (B, M). Starts from the linear prediction."""
    geometry, lengths, nominal, T_R = grid.geometry, grid.lengths, grid.nominal, grid.T_R
    A, a, dr, L = geometry.joints_of(geometry.errors + dE)
    kernels = compiled_kernels(backend)
    if kernels is not None:
        LU, piv = grid.lu()
        poses, status = kernels.study_grid(
            np.ascontiguousarray(A), np.ascontiguousarray(a), geometry.axes, np.ascontiguousarray(L),
            np.ascontiguousarray(dr), lengths, nominal, np.ascontiguousarray(T_R), np.ascontiguousarray(dE),
            LU, piv, FK_TOL, 50, SINGULAR_RATIO, 8,
        )
        return poses, status == 0
    from .kinematics import _newton_numpy

    lin = np.einsum("mjk,bk->bmj", T_R, dE)
    guess = np.broadcast_to(nominal, lin.shape[:2] + (7,)).copy()
    guess[..., :3] += lin[..., :3]
    qv = guess[..., 4:] + lin[..., 3:]
    guess[..., 3] = np.sqrt(np.maximum(1.0 - np.sum(qv * qv, axis=-1), 0.0))
    guess[..., 4:] = qv
    D = matrix_from_quaternion(guess[..., 3:])
    p0 = guess[..., :3] - D[..., :, 2] * L[:, None, None]
    target = lengths[None] + dr[:, None, :]
    B, M = target.shape[:2]
    shape = (B, M, 3, 3)
    p, q, status, _, _ = _newton_numpy(
        np.broadcast_to(A[:, None], shape).reshape(-1, 3, 3), np.broadcast_to(a[:, None], shape).reshape(-1, 3, 3),
        geometry.axes, target.reshape(-1, 3), p0.reshape(-1, 3), guess[..., 3:].reshape(-1, 4), FK_TOL, 50,
    )
    D = matrix_from_quaternion(q)
    poses = np.concatenate([p + D[:, :, 2] * np.repeat(L, M)[:, None], q], axis=-1).reshape(B, M, 7)
    return poses, (status == 0).reshape(B, M)


def _pose_errors(poses, nominal):
    """Components (B, M, 6), position norm (B, M) mm, orientation angle (B, M) deg."""
    dp = poses[..., :3] - nominal[..., :3]
    dq = poses[..., 4:] - nominal[..., 4:]
    rel = quaternion_product(quaternion_conjugate(nominal[..., 3:]), poses[..., 3:])
    return np.concatenate([dp, dq], axis=-1), np.linalg.norm(dp, axis=-1), np.degrees(rotation_angle(rel))


def tolerance_study(
    geometry,
    lengths,
    n_samples,
    tolerances=None,
    distribution="normal",
    rng=None,
    batch_size=None,
    *,
    scale=1.0,
    overrides=None,
    nominal_poses=None,
    stop_rse=None,
    sobol_samples=128,
    sobol_poses=32,
    backend="auto",
    callback=None,
):
    """Monte-Carlo tolerance study over a workspace sample (module docstring).

    Parameters
    ----------
    geometry : Geometry
        The design (its errors, usually zero, are the centre of the samples).
    lengths : array-like, shape (M, 3)
        Commanded limb lengths of the workspace poses, mm.
    n_samples : int
        Error samples ``N`` (each a perturbed geometry solved at all M poses).
    tolerances : array-like, shape (23,), optional
        Tolerances, mm (default ``geometry.tolerances``, Table 1).
    distribution : str or dict
        ``"normal"``, ``"uniform"``, ``"truncnorm"``, or ``{name: kind}``.
    rng : numpy.random.Generator | int | None
    batch_size : int, optional
        Samples per batch (one history record each); default
        ``max(1, 250000 // M)``, at most ``N``.
    scale : float
        Global factor on the tolerances.
    overrides : dict, optional
        ``{parameter name: tolerance}`` applied after ``scale``.
    nominal_poses : array-like, shape (M, 7), optional
        Nominal poses of ``lengths`` (default: forward kinematics of ``geometry``).
    stop_rse : float, optional
        Stop after the batch where the relative standard error of the
        workspace RMS position error falls below this.
    sobol_samples : int
        Base sample size (power of 2) of the Sobol indices estimated with
        ``scipy.stats.sobol_indices`` on ``sobol_poses`` poses; 0 to skip.
    sobol_poses : int
    backend : {"auto", "numba", "numpy"}
    callback : callable, optional
        Called with each batch's history record as soon as it is made.

    Returns
    -------
    ToleranceStudy
    """
    lengths = check_lengths(lengths)
    if lengths.ndim != 2:
        raise ValueError(f"The 'lengths' argument must have shape (M, 3); got {lengths.shape}")
    if int(n_samples) != n_samples or n_samples < 2:
        raise ValueError(f"The 'n_samples' parameter must be an integer >= 2; got {n_samples!r}")
    n_samples = int(n_samples)
    m = len(lengths)
    if batch_size is None:
        batch_size = max(1, min(n_samples, 250_000 // m))
    if int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"The 'batch_size' parameter must be a positive integer; got {batch_size!r}")
    batch_size = int(batch_size)
    if stop_rse is not None and not (0 < float(stop_rse) < 1):
        raise ValueError(f"The 'stop_rse' parameter must be in (0, 1); got {stop_rse!r}")
    if sobol_samples and (int(sobol_samples) != sobol_samples or sobol_samples < 2 or (int(sobol_samples) & (int(sobol_samples) - 1))):
        raise ValueError(f"The 'sobol_samples' parameter must be 0 or a power of 2; got {sobol_samples!r}")
    tol = resolve_tolerances(geometry, tolerances, scale, overrides)
    kinds = resolve_distributions(distribution)
    sigma = error_std(kinds, tol)
    rng = np.random.default_rng(rng)
    sobol_rng = rng.spawn(1)[0]
    if nominal_poses is None:
        nominal, ok = forward_kinematics(geometry, lengths)
        if not ok.all():
            raise ValueError(f"The 'lengths' argument holds poses the geometry cannot reach: rows {np.flatnonzero(~ok).tolist()}")
    else:
        nominal = check_poses(nominal_poses, "nominal_poses")
        if nominal.shape != (m, 7):
            raise ValueError(f"The 'nominal_poses' argument must have shape ({m}, 7); got {nominal.shape}")
    T_R = error_jacobian(geometry, nominal)
    grid = _Grid(geometry, lengths, nominal, T_R)
    linear = np.sqrt(np.sum((T_R * sigma) ** 2, axis=-1))  # eq. (19) per component
    G = angle_jacobian_from_quaternion_error(nominal[:, 3:])
    ang_rows = G @ T_R[:, 3:]
    lin_pos = np.sqrt(np.sum((T_R[:, :3] * sigma) ** 2, axis=(-2, -1)))
    lin_ang = np.degrees(np.sqrt(np.sum((ang_rows * sigma) ** 2, axis=(-2, -1))))
    components = Moments((m, 6))
    pos_moments, ang_moments = Moments(m), Moments(m)
    pos_q = Quantiles(m, RANGE_SIGMAS * max(lin_pos.max(), 1e-300))
    ang_q = Quantiles(m, RANGE_SIGMAS * max(lin_ang.max(), 1e-300))
    rms_stream = Moments(())
    failed = np.zeros(m, dtype=np.int64)
    history = History(callback)
    done = 0
    stopped = False
    while done < n_samples:
        b = min(batch_size, n_samples - done)
        dE = errors_from_uniform(rng.random((b, N_PARAMS)), kinds, tol)
        poses, ok = _batch_solve(grid, dE, backend)
        comp, pos, ang = _pose_errors(np.where(ok[..., None], poses, nominal), nominal)
        components.add(comp, np.broadcast_to(ok[..., None], comp.shape))
        pos_moments.add(pos, ok)
        ang_moments.add(ang, ok)
        pos_q.add(pos, ok)
        ang_q.add(ang, ok)
        failed += (~ok).sum(axis=0)
        per_sample = np.divide((np.where(ok, pos, 0.0) ** 2).sum(axis=1), ok.sum(axis=1), out=np.full(b, np.nan), where=ok.sum(axis=1) > 0)
        good = np.isfinite(per_sample)
        rms_stream.add(per_sample[good], np.ones(good.sum(), bool))
        done += b
        record = _history_record(len(history), done, failed, rms_stream, pos_moments, ang_moments, pos_q, ang_q)
        history.append(record)
        if stop_rse is not None and record["rms_position_rse"] < stop_rse and done < n_samples:
            stopped = True
            break
    std = components.std
    std_se = components.std_se
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = std / linear
        ratio_se = std_se / linear
    ratio_ci = np.stack([ratio - 1.96 * ratio_se, ratio + 1.96 * ratio_se], axis=-1)
    finite = np.isfinite(ratio)
    mean_ratio = np.array([np.mean(ratio[finite[:, j], j]) if finite[:, j].any() else np.nan for j in range(6)])
    # the poses share the samples, so their errors are correlated: the mean of
    # the per-pose standard errors bounds that of the average from above
    mean_ratio_se = np.array([np.mean(ratio_se[finite[:, j], j]) if finite[:, j].any() else np.nan for j in range(6)])
    position = _summary(pos_moments, pos_q)
    orientation = _summary(ang_moments, ang_q)
    importance = _importance(grid, ang_rows, sigma, tol, kinds, sobol_samples, sobol_poses, sobol_rng, backend)
    notes = []
    if failed.sum():
        notes.append(f"{int(failed.sum())} of {done * m} (sample, pose) solves did not converge and are left out")
    return ToleranceStudy(
        std=std, mean=components.mean, std_se=std_se, linear_std=linear, ratio=ratio, ratio_ci=ratio_ci,
        mean_ratio=mean_ratio, mean_ratio_se=mean_ratio_se, position_error=position, orientation_error=orientation,
        importance=importance, n_samples=done, n_failed=int(failed.sum()), n_failed_per_pose=failed, history=list(history),
        tolerances=tol, sigma=sigma, distributions=kinds, stopped_early=stopped, notes=notes,
    )


def _summary(moments, quantiles, per_pose=True):
    per_pose_q, workspace = quantiles.percentiles(per_pose=per_pose)
    n = moments.n.sum()
    mean = float(np.sum(moments.mean * moments.n) / n) if n else np.nan
    # pooled variance over the workspace: within-pose plus between-pose parts
    m2 = float(np.sum(moments.m2) + np.sum(moments.n * (moments.mean - mean) ** 2)) if n else np.nan
    pp = {"mean": moments.mean, "std": moments.std, **{f"p{q}": v for q, v in (per_pose_q or {}).items()}, "max": quantiles.max}
    ws = {"mean": mean, "std": float(np.sqrt(m2 / (n - 1))) if n > 1 else np.nan, **{f"p{q}": v for q, v in workspace.items()}, "max": float(np.max(quantiles.max))}
    return ErrorSummary(pp, ws)


def _history_record(i, done, failed, rms_stream, pos_moments, ang_moments, pos_q, ang_q):
    ms = float(rms_stream.mean)
    rms = np.sqrt(ms)
    se_ms = float(np.sqrt(rms_stream.var / rms_stream.n)) if rms_stream.n > 1 else np.nan
    se = se_ms / (2 * rms) if rms > 0 else np.nan
    pos = _summary(pos_moments, pos_q, per_pose=False).workspace
    ang = _summary(ang_moments, ang_q, per_pose=False).workspace
    return {
        "iteration": i,
        "n_samples": int(done),
        "n_failed": int(failed.sum()),
        "rms_position": float(rms),
        "rms_position_se": float(se),
        "rms_position_rse": float(se / rms) if rms > 0 else np.nan,
        **{f"position_{k}": v for k, v in pos.items()},
        **{f"orientation_{k}": v for k, v in ang.items()},
    }


def _importance(grid, ang_rows, sigma, tol, kinds, sobol_samples, sobol_poses, rng, backend):
    T_R = grid.T_R
    paper = sensitivity_percentages(grid.geometry, grid.nominal)
    var_pos = np.sum((T_R[:, :3] * sigma) ** 2, axis=(0, 1))
    var_ang = np.sum((ang_rows * sigma) ** 2, axis=(0, 1))
    share = var_pos / var_pos.sum() if var_pos.sum() > 0 else np.zeros(N_PARAMS)
    share_ang = var_ang / var_ang.sum() if var_ang.sum() > 0 else np.zeros(N_PARAMS)
    first = total = np.full(N_PARAMS, np.nan)
    first_ci = total_ci = np.full((N_PARAMS, 2), np.nan)
    active = np.flatnonzero(tol > 0)
    if sobol_samples and active.size:
        first, total, first_ci, total_ci = _sobol(grid, tol, kinds, active, int(sobol_samples), sobol_poses, rng, backend)
    return {
        name: {
            "paper": float(paper[i]),
            "variance_share": float(share[i]),
            "variance_share_orientation": float(share_ang[i]),
            "sobol_first": float(first[i]),
            "sobol_first_ci": tuple(float(v) for v in first_ci[i]),
            "sobol_total": float(total[i]),
            "sobol_total_ci": tuple(float(v) for v in total_ci[i]),
        }
        for i, name in enumerate(PARAM_NAMES)
    }


def _sobol(grid, tol, kinds, active, n, n_poses, rng, backend):
    """First- and total-order Sobol indices of the position error (nonlinear model).

    Outputs are the three position-error components at ``n_poses`` evenly
    spread workspace poses; the indices of each output are combined with
    weights proportional to its variance (which makes them the indices of the
    summed variance over the poses, comparable with the variance share).
    """
    m = len(grid.lengths)
    rows = np.unique(np.linspace(0, m - 1, min(n_poses, m)).round().astype(int))
    sub = grid.subset(rows)
    P, T = sub.nominal, sub.T_R

    def func(x):
        dE = np.zeros((x.shape[1], N_PARAMS))
        dE[:, active] = x.T
        poses, ok = _batch_solve(sub, dE, backend)
        lin = np.einsum("mjk,bk->bmj", T[:, :3], dE)
        d = np.where(ok[..., None], poses[..., :3] - P[..., :3], lin)  # a failed solve gets its linear value
        return d.reshape(x.shape[1], -1).T

    # Saltelli's A, B and AB matrices from one scrambled Sobol sequence of this
    # study's stream, evaluated here; scipy computes the indices from them, and
    # scipy.stats.bootstrap (seeded) their intervals.
    d = len(active)
    u = qmc.Sobol(d=2 * d, scramble=True, seed=rng).random(n)
    dists = [scipy_distribution(kinds[i], tol[i]) for i in active]
    A = np.stack([dist.ppf(u[:, k]) for k, dist in enumerate(dists)])
    B = np.stack([dist.ppf(u[:, d + k]) for k, dist in enumerate(dists)])
    AB = np.repeat(A[None], d, axis=0)
    AB[np.arange(d), np.arange(d)] = B
    f_A, f_B = func(A), func(B)
    f_AB = func(np.concatenate(AB, axis=1)).reshape(f_A.shape[0], d, n).transpose(1, 0, 2)
    res = stats.sobol_indices(func={"f_A": f_A, "f_B": f_B, "f_AB": f_AB}, n=n)

    def statistic(idx, which):
        idx = idx.astype(int)
        r = stats.sobol_indices(func={"f_A": f_A[:, idx], "f_B": f_B[:, idx], "f_AB": f_AB[..., idx]}, n=n)
        return getattr(r, which).ravel()

    def interval(which):
        b = stats.bootstrap(
            (np.arange(n, dtype=float),), lambda idx: statistic(idx, which), vectorized=False, n_resamples=199,
            confidence_level=0.95, method="percentile", rng=rng,
        )
        shape = res.first_order.shape
        return b.confidence_interval.low.reshape(shape), b.confidence_interval.high.reshape(shape)

    first_lo, first_hi = interval("first_order")
    total_lo, total_hi = interval("total_order")
    # weights: the (linear-model) variance of each output, in the order of func's rows
    sigma = error_std(kinds, tol)
    weights = np.sum((T[:, :3] * sigma) ** 2, axis=-1).ravel()
    weights = weights / weights.sum()

    def combine(values):
        return weights @ np.asarray(values)

    first = np.zeros(N_PARAMS)
    total = np.zeros(N_PARAMS)
    first_ci = np.zeros((N_PARAMS, 2))
    total_ci = np.zeros((N_PARAMS, 2))
    first[active] = combine(res.first_order)
    total[active] = combine(res.total_order)
    first_ci[active, 0] = combine(first_lo)
    first_ci[active, 1] = combine(first_hi)
    total_ci[active, 0] = combine(total_lo)
    total_ci[active, 1] = combine(total_hi)
    return first, total, first_ci, total_ci
