"""What a set of measured poses can calibrate, checked before a fit: enough distinct poses,
a start geometry that assembles at every one, repeated rows, and a systematic offset that the
fit would absorb into the joints (:func:`check_measured_poses`); and the split of the poses into
fitted and held-out ones (:func:`split_holdout`). Rows are indices into the arrays given.

Lengths in mm; poses ``(N, 7)`` ``[x_E, y_E, z_E, q0, q1, q2, q3]`` in the base frame.
"""

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.forward import forward_kinematics
from ..mechanism.geometry import Geometry

#: Fewest distinct measured poses a calibration takes: 6 equations each for 21 identifiable parameters.
MIN_CALIBRATION_POSES = 4
#: Below this many measured poses nothing is held out for validation.
MIN_POSES_FOR_HOLDOUT = 10
#: A mean position offset of the start model in one axis is systematic above this many mm
#: and :data:`OFFSET_SIGMAS` standard deviations of the offsets.
OFFSET_MM = 1.0
OFFSET_SIGMAS = 3.0
#: The range of :attr:`MeasurementCheck.scale` of positions in the start model's units: a robot
#: of another size is within it, a file in metres (0.001) or micrometres (1000) is not.
SCALE_RANGE = (0.2, 5.0)


def split_holdout(n: int, fraction: float, rng: "int | np.random.Generator | None") -> tuple[np.ndarray, np.ndarray]:
    """Row indices ``(fit, held_out)`` of ``n`` poses with ``round(fraction n)`` held out (none
    below :data:`MIN_POSES_FOR_HOLDOUT` poses), drawn by ``rng`` (a seed or a Generator).

    Parameters
    ----------
    n : int
        Number of measured poses.
    fraction : float
        Share held out, in [0, 1).
    rng : int or numpy.random.Generator
        The split's random stream.

    Returns
    -------
    fit, held_out : ndarray of int
        Sorted row indices.
    """
    if not (0 <= fraction < 1):
        raise ValueError(f"The 'fraction' argument must be in [0, 1); got {fraction!r}")
    n_out = round(fraction * n) if n >= MIN_POSES_FOR_HOLDOUT else 0
    order = np.random.default_rng(rng).permutation(n)
    return np.sort(order[n_out:]), np.sort(order[:n_out])


@dataclass(frozen=True)
class MeasurementCheck:
    """What :func:`check_measured_poses` found.

    Attributes
    ----------
    n_poses, n_distinct : int
        Rows, and distinct commanded lengths among them (a pose measured again adds no
        equation of another kind).
    not_assembled : ndarray of int
        Rows where the start geometry does not assemble at the commanded lengths.
    looks_like_metres, looks_scalar_last : bool
        Hints for such rows: the positions' median norm below 10 (mm expected), or the
        quaternions' last component larger than the first in median magnitude.
    repeated : ndarray of int
        Rows that equal another row exactly; ``n_duplicates`` the rows beyond the first of each.
    held_equal_fitted : ndarray of int
        Held-out rows equal to a fitted row (with a split given).
    offsets : tuple of (str, float, float)
        ``(axis, mean, sd)`` of each axis whose mean position offset from the start model is
        systematic (above :data:`OFFSET_MM` mm and :data:`OFFSET_SIGMAS` sd).
    scale : float
        The median distance of the measured positions from the base origin over the start
        model's (1 for measurements in mm of a robot like the start; 1000 for micrometres,
        0.001 for metres). :attr:`wrong_scale` is true outside :data:`SCALE_RANGE`.
    """

    n_poses: int
    n_distinct: int
    not_assembled: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    looks_like_metres: bool = False
    looks_scalar_last: bool = False
    repeated: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    n_duplicates: int = 0
    held_equal_fitted: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    offsets: tuple = ()
    scale: float = 1.0

    @property
    def wrong_scale(self) -> bool:
        """The positions are not in the start model's units (:attr:`scale` outside :data:`SCALE_RANGE`)."""
        return not (SCALE_RANGE[0] <= self.scale <= SCALE_RANGE[1])

    @property
    def too_few(self) -> bool:
        """Fewer than :data:`MIN_CALIBRATION_POSES` distinct poses."""
        return self.n_distinct < MIN_CALIBRATION_POSES


def check_measured_poses(
    start: Geometry, lengths: ArrayLike, poses: ArrayLike, fit: ArrayLike | None = None, held: ArrayLike | None = None
) -> MeasurementCheck:
    """Check measured poses before a calibration from the ``start`` geometry.

    Parameters
    ----------
    start : Geometry
        The geometry the calibration starts from.
    lengths : array-like, shape (N, 3)
        Commanded limb lengths, mm.
    poses : array-like, shape (N, 7)
        Measured poses (the guesses of the start model's forward kinematics), mm, base frame.
    fit, held : array-like of int, optional
        The rows fitted and held out (:func:`split_holdout`).

    Returns
    -------
    MeasurementCheck
        With too few distinct poses (:attr:`MeasurementCheck.too_few`) nothing else is checked;
        with rows that do not assemble, nothing after them.
    """
    lengths, poses = np.asarray(lengths, dtype=float), np.asarray(poses, dtype=float)
    n = len(lengths)
    distinct = len(np.unique(lengths, axis=0))
    if distinct < MIN_CALIBRATION_POSES:
        return MeasurementCheck(n, distinct)
    model, ok = forward_kinematics(start, lengths, poses, branch="any")
    if not ok.all():
        with np.errstate(over="ignore", invalid="ignore"):  # a file of huge values: their norm is inf, not metres
            metres = bool(np.median(np.linalg.norm(poses[:, :3], axis=1)) < 10)
        return MeasurementCheck(
            n,
            distinct,
            not_assembled=np.flatnonzero(~ok),
            looks_like_metres=metres,
            looks_scalar_last=bool(np.median(np.abs(poses[:, 3])) < np.median(np.abs(poses[:, 6]))),
        )
    table = np.column_stack([lengths, poses])
    _, inverse, counts = np.unique(table, axis=0, return_inverse=True, return_counts=True)
    repeated = np.flatnonzero(counts[inverse] > 1)
    held_equal = np.zeros(0, dtype=np.int64)
    held_rows = np.zeros(0, dtype=np.int64) if held is None else np.asarray(held)
    if len(repeated) and fit is not None and len(held_rows):
        shared = np.intersect1d(inverse[np.asarray(fit)], inverse[held_rows])
        if len(shared):
            held_equal = np.flatnonzero(np.isin(inverse, shared) & np.isin(np.arange(n), held_rows))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        scale = float(np.median(np.linalg.norm(poses[:, :3], axis=1)) / np.median(np.linalg.norm(model[:, :3], axis=1)))
    offset = poses[:, :3] - model[:, :3]
    mean, sd = offset.mean(axis=0), offset.std(axis=0)
    flagged = tuple((axis, float(m), float(s)) for axis, m, s in zip(("x_E", "y_E", "z_E"), mean, sd) if abs(m) > OFFSET_MM and abs(m) > OFFSET_SIGMAS * s)
    return MeasurementCheck(n, distinct, repeated=repeated, n_duplicates=int((counts - 1).sum()), held_equal_fitted=held_equal, offsets=flagged, scale=scale)
