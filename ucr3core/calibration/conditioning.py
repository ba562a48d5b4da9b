"""Identifiability of the 23 parameter errors, observability indices and pose selection.

Not in the paper, which calibrates with four poses and a singular
``J_R^T J_R``. For a set of commanded lengths the identification Jacobian
``J_R`` (:func:`~ucr3core.calibration.least_squares.identification_jacobian`) is evaluated at
the nominal poses and its columns are normalised to unit norm (so that the
rank does not depend on the units of the parameters). Then

* the numerical rank counts singular values above ``rtol`` times the largest;
* the right singular vectors of the dropped singular values span the
  combinations of errors that do not change any measured pose to first order
  (returned in mm units, as ``{name: coefficient}``, unit norm);
* a set of base parameters (one per identifiable direction) is chosen by
  QR with column pivoting (``scipy.linalg.qr(pivoting=True)``), keeping the
  pivots above ``rtol`` times the largest.

Two combinations are never identifiable from end-effector poses, whatever the
poses: a common shift of the three platform joints along ``Z'`` against the
end-effector length, and the platform side ``L_m`` against a radial shift of
the three platform joints.

Observability indices of a pose set (Sun and Hollerbach's O1-O4) must compare
pose sets, so they use a scaling that does not depend on the set: the rows
of ``J_R`` divided by the measurement noise (``DEFAULT_NOISE``: 0.01 mm,
1e-5 per quaternion component) and the columns multiplied by the Table 1
tolerances (each singular value is then "noise standard deviations per
tolerance-sized error"). On the singular values ``s_1 >= ... >= s_L`` of
that matrix restricted to the base parameters (``L`` of them), for ``N``
poses:

* O1 (Borm and Menq): ``(s_1 s_2 ... s_L)^(1/L) / sqrt(N)``
* O2: inverse condition number ``s_L / s_1``
* O3: minimum singular value ``s_L``
* O4 (Nahvi and Hollerbach, noise amplification index): ``s_L^2 / s_1``
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import PARAM_NAMES
from ..mechanism.forward import forward_kinematics
from ..mechanism.geometry import Geometry
from ..mechanism.kinematics import check_lengths
from ..options import INDICES, Index
from ..validation import check_choice
from .measurement import DEFAULT_NOISE, identification_jacobian
from .reduced import thin_svd
from .tracker_model import DEFAULT_ORIENTATION_SIGMA, DEFAULT_POSITION_SIGMA, TrackerSetup, tracker_jacobians, tracker_parameter_names

#: Relative tolerance of the numerical rank (singular values of the
#: column-normalised J_R). The two structural null directions sit at 1e-16;
#: ill-conditioned but identifiable directions reach 1e-8 with few poses.
RTOL = 1e-10


@dataclass(frozen=True)
class Identifiability:
    """What a pose set can identify (module docstring).

    Attributes
    ----------
    rank : int
    singular_values : ndarray, shape (min(6 N, 23),)
        Of the column-normalised ``J_R``, descending.
    condition_number : float
        ``s_1 / s_rank`` over the identifiable part.
    null_combinations : list of dict
        ``{parameter name: coefficient}`` spanning what cannot be identified
        (coefficients below 1e-6 omitted).
    base_parameters : tuple of str
        Names of an identifiable set of parameters (pivoted QR).
    null_space : ndarray, shape (23, 23 - rank)
        The same combinations as columns, in mm units, unit norm; each has a
        leading parameter that the others do not contain.
    """

    rank: int
    singular_values: np.ndarray
    condition_number: float
    null_combinations: list
    base_parameters: tuple
    null_space: np.ndarray


def _jacobian(geometry: Geometry, lengths: ArrayLike, name: str = "lengths", setup: TrackerSetup | None = None) -> np.ndarray:
    """``J_R`` (6 N, 23); with a tracker ``setup``, the target points' Jacobian over the extended
    parameters (3 K N, 23 + 6 + 3 K + 3 Kp) of :func:`~ucr3core.calibration.tracker_model.tracker_jacobian`, and
    its probes' orientation rows (3 Kp N, :func:`~ucr3core.calibration.tracker_model.probe_jacobian`) below them
    in mm per :data:`~ucr3core.calibration.tracker.DEFAULT_ORIENTATION_SIGMA` of turn per mm of the
    default position sigma (both rows weighted by their typical noise)."""
    lengths = check_lengths(lengths, name)
    if lengths.ndim != 2:
        raise ValueError(f"The '{name}' argument must have shape (N, 3); got {lengths.shape}")
    poses, ok = forward_kinematics(geometry, lengths, branch="any")
    if not ok.all():
        raise ValueError(f"The '{name}' argument holds poses that do not assemble: rows {np.flatnonzero(~ok).tolist()}")
    if setup is not None:
        J, Jo = tracker_jacobians(geometry, poses, setup, orientation=bool(setup.probes))
        rows = [J.reshape(-1, J.shape[-1])]
        if setup.probes:
            rows.append(Jo.reshape(-1, J.shape[-1]) * (DEFAULT_POSITION_SIGMA / DEFAULT_ORIENTATION_SIGMA))
        return np.concatenate(rows)
    return identification_jacobian(geometry, poses)


def _names(setup: TrackerSetup | None) -> tuple:
    return PARAM_NAMES if setup is None else tracker_parameter_names(setup.targets, setup.probes)


def _normalised_jacobian(geometry: Geometry, lengths: ArrayLike, setup: TrackerSetup | None = None) -> tuple[np.ndarray, np.ndarray]:
    J = _jacobian(geometry, lengths, setup=setup)
    c = np.linalg.norm(J, axis=0)
    c = np.where(c > 0, c, 1.0)
    return J / c, c


#: With a tracker: the scales of the registration's columns in the observability indices (1 mm,
#: 1 mrad); a probe's mount columns take the rotation's (1 mrad).
REGISTRATION_SCALE = (1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3)


def _observability_jacobian(
    geometry: Geometry, lengths: ArrayLike, name: str = "lengths", setup: TrackerSetup | None = None, target_tolerance: float = 1.0
) -> np.ndarray:
    """``J_R`` with rows divided by the noise and columns times the tolerances; with a tracker
    ``setup``, its target rows divided by :data:`~ucr3core.calibration.tracker.DEFAULT_POSITION_SIGMA` (a probe's orientation
    rows by :data:`~ucr3core.calibration.tracker.DEFAULT_ORIENTATION_SIGMA`) and the columns times the
    tolerances, :data:`REGISTRATION_SCALE`, ``target_tolerance`` and 1 mrad per mount angle."""
    J = _jacobian(geometry, lengths, name, setup)
    if setup is not None:
        scale = np.r_[geometry.tolerances, REGISTRATION_SCALE, np.full(3 * setup.n_targets, target_tolerance), np.full(3 * len(setup.probes), 1e-3)]
        return J / DEFAULT_POSITION_SIGMA * scale
    rows = np.tile(np.repeat(1.0 / np.asarray(DEFAULT_NOISE), 3), len(J) // 6)
    return J * rows[:, None] * geometry.tolerances


def identifiability(geometry: Geometry, lengths: ArrayLike, rtol: float = RTOL, setup: TrackerSetup | None = None) -> "Identifiability":
    """Rank, singular values, unidentifiable combinations and base parameters of a pose set.

    Parameters
    ----------
    geometry : Geometry
        Where the Jacobian is evaluated (the nominal design, usually).
    lengths : array-like, shape (N, 3)
        Commanded limb lengths of the poses to be measured, mm.
    rtol : float
        Relative tolerance of the rank and of the QR pivots.
    setup : TrackerSetup, optional
        With a laser tracker: the pose set's target points (:mod:`ucr3core.calibration.tracker`), over the
        extended parameters (:func:`~ucr3core.tracker_parameter_names`: structure, registration,
        offsets); the attributes are then of those P parameters.

    Returns
    -------
    Identifiability
    """
    import scipy.linalg  # imported where used: scipy.linalg costs a tenth of a second to import, paid by every command that loads the run kinds

    Jn, c = _normalised_jacobian(geometry, lengths, setup)
    names = _names(setup)
    P = len(names)
    s, Vt = thin_svd(Jn)
    rank = int(np.count_nonzero(s > rtol * s[0]))
    null_n = scipy.linalg.null_space(Vt[:rank]) if rank < P else np.zeros((P, 0))  # normalised coordinates
    null = null_n / c[:, None]  # dE = diag(1/c) v
    null = null / np.linalg.norm(null, axis=0, keepdims=True) if null.size else null
    # A readable basis: each combination has its own leading parameter (chosen
    # by pivoted QR) that the others do not contain (reduced echelon form).
    if null.shape[1] > 1:
        _, _, lead = scipy.linalg.qr(null.T, pivoting=True)
        lead = lead[: null.shape[1]]
        null = null @ np.linalg.inv(null[lead])
        null = null / np.linalg.norm(null, axis=0, keepdims=True)
    null = np.where(np.abs(null) < 1e-12, 0.0, null)
    combos = []
    for v in null.T:
        v = v * np.sign(v[np.argmax(np.abs(v))])
        combos.append({names[i]: float(v[i]) for i in range(P) if abs(v[i]) > 1e-6})
    # the first `rank` pivots of QR with column pivoting
    _, _, piv = scipy.linalg.qr(Jn, pivoting=True, mode="economic")
    base = tuple(names[i] for i in sorted(piv[:rank]))
    cond = float(s[0] / s[rank - 1]) if rank else np.inf
    return Identifiability(rank, s, cond, combos, base, null)


def _base_columns(base: Sequence[str], names: Sequence[str] = PARAM_NAMES) -> np.ndarray:
    index = {n: i for i, n in enumerate(names)}
    return np.array([index[n] for n in base])


def observability_from_jacobian(Jn: np.ndarray, n_poses: int) -> dict[str, float]:
    """O1-O4 of a scaled Jacobian (restricted to the wanted columns); dict."""
    s = np.linalg.svd(Jn, compute_uv=False)
    L = Jn.shape[1]
    if len(s) < L or s[-1] <= 0:
        return {"O1": 0.0, "O2": 0.0, "O3": 0.0, "O4": 0.0}
    return {
        "O1": float(np.exp(np.mean(np.log(s))) / np.sqrt(n_poses)),
        "O2": float(s[-1] / s[0]),
        "O3": float(s[-1]),
        "O4": float(s[-1] ** 2 / s[0]),
    }


def observability(geometry: Geometry, lengths: ArrayLike, base_parameters: Sequence[str] | None = None, setup: TrackerSetup | None = None) -> dict[str, float]:
    """Observability indices O1-O4 of a pose set (module docstring).

    Parameters
    ----------
    geometry : Geometry
    lengths : array-like, shape (N, 3)
    base_parameters : sequence of str, optional
        Columns to keep (default: those of :func:`identifiability` for these
        poses).
    setup : TrackerSetup, optional
        With a laser tracker: of the target points over the extended parameters (rows per
        ``DEFAULT_NOISE``'s position noise, the registration's columns per 1 mm and 1 mrad, the
        offsets' per 1 mm).

    Returns
    -------
    dict
        ``{"O1": ..., "O2": ..., "O3": ..., "O4": ...}``.
    """
    J = _observability_jacobian(geometry, lengths, setup=setup)
    if base_parameters is None:
        base_parameters = identifiability(geometry, lengths, setup=setup).base_parameters
    cols = _base_columns(base_parameters, _names(setup))
    return observability_from_jacobian(J[:, cols], len(check_lengths(lengths)))


@dataclass(frozen=True)
class PoseSelection:
    """Result of :func:`select_poses`.

    Attributes
    ----------
    indices : ndarray of int, shape (N,)
        Chosen rows of the candidate pool.
    index : str
        The observability index maximised.
    value : float
        Its value for the chosen poses.
    random_values : ndarray, shape (n_random,)
        The same index for random sets of N candidates (for comparison).
    base_parameters : tuple of str
    """

    indices: np.ndarray
    index: str
    value: float
    random_values: np.ndarray
    base_parameters: tuple


def select_poses(
    geometry: Geometry,
    candidate_lengths: ArrayLike,
    n: int,
    index: Index = "O1",
    rng: np.random.Generator | int | None = None,
    n_random: int = 20,
    exchange_sweeps: int = 2,
    setup: TrackerSetup | None = None,
) -> "PoseSelection":
    """Choose ``n`` poses from a candidate pool that maximise an observability index.

    Greedy forward selection (while the chosen set cannot yet identify all
    base parameters, the log-product of its nonzero singular values is
    maximised), then exchange sweeps that swap a chosen pose for a candidate
    whenever the index improves.

    Parameters
    ----------
    geometry : Geometry
    candidate_lengths : array-like, shape (M, 3)
        Commanded lengths of the candidate poses (for instance a workspace sample).
    n : int
        Poses to choose, at least 4 (the paper's count).
    index : {"O1", "O2", "O3", "O4"}
    rng : numpy.random.Generator | int | None
        For the random comparison sets.
    n_random : int
        Random sets of ``n`` candidates to evaluate for comparison.
    exchange_sweeps : int
    setup : TrackerSetup, optional
        With a laser tracker: choose the poses for the target points of its targets, over the
        extended parameters (structure, registration, offsets), so that a given number of
        targets identifies everything it can.

    Returns
    -------
    PoseSelection
    """
    check_choice(index, INDICES, "index")
    candidate_lengths = check_lengths(candidate_lengths, "candidate_lengths")
    m = len(candidate_lengths)
    if int(n) != n or not (4 <= n <= m):
        raise ValueError(f"The 'n' parameter must be an integer in [4, {m}] (the candidate count); got {n!r}")
    n = int(n)
    rng = np.random.default_rng(rng)
    J = _observability_jacobian(geometry, candidate_lengths, "candidate_lengths", setup)
    base = identifiability(geometry, candidate_lengths, setup=setup).base_parameters
    blocks = J.reshape(m, len(J) // m, J.shape[1])[:, :, _base_columns(base, _names(setup))]
    L = blocks.shape[-1]

    def score(rows: list) -> tuple[float, float]:
        J = blocks[rows].reshape(-1, L)
        s = np.linalg.svd(J, compute_uv=False)
        if len(s) >= L and s[-1] > RTOL * s[0]:
            return 1.0, observability_from_jacobian(J, len(rows))[index]
        return 0.0, float(np.sum(np.log(s[s > RTOL * s[0]])))  # progress before the set identifies every base parameter

    chosen: list[int] = []
    for _ in range(n):
        best, best_key = None, None
        for c in range(m):
            if c in chosen:
                continue
            key = score(chosen + [c])
            if best_key is None or key > best_key:
                best, best_key = c, key
        if best is None:  # fewer candidates than poses wanted (checked above)
            break
        chosen.append(best)
    for _ in range(exchange_sweeps):
        improved = False
        current = score(chosen)
        for k in range(n):
            for c in range(m):
                if c in chosen:
                    continue
                trial = chosen[:k] + [c] + chosen[k + 1 :]
                key = score(trial)
                if key > current:
                    chosen, current, improved = trial, key, True
        if not improved:
            break

    def value(rows: list) -> float:  # the index, or 0 for a set that leaves a base parameter unidentified
        full, v = score(rows)
        return v if full else 0.0

    random_values = np.array([value(list(rng.choice(m, n, replace=False))) for _ in range(n_random)])
    return PoseSelection(np.array(chosen), index, float(value(chosen)), random_values, base)
