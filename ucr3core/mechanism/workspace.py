"""Reachable workspace of the 3-UCR manipulator in its 3 DOF ``(z_E, q1, q2)``.

The manipulator has three degrees of freedom (Section 1.2): the height and two
tilts. The project describes the workspace in the coordinates
``(z_E, q1, q2)`` of :func:`~ucr3core.pose_from_tilt` (``q3 = 0``), and its
volume, the ``V`` of eq. (20), is measured in those coordinates (unit: mm,
since ``q1`` and ``q2`` are dimensionless). A point is reachable when

* ``z_E`` is within ``z_range`` and the tilt of ``Z'`` from ``Z``
  (``2 asin(sqrt(q1^2 + q2^2))``) is at most ``max_tilt``;
* the commanded limb lengths are within the actuator ``stroke``;
* the pose is on the home assembly mode (``det J > 0`` for the constraint
  Jacobian ``J`` of :func:`~ucr3core.mechanism.kinematics.loop_state`) and away
  from forward singularities: the inverse condition number of ``J`` with its
  rotation columns scaled by ``1 / R_m`` (dimensionless) is at least
  ``min_conditioning``. It is 0.66 at the level home pose of the paper
  geometry; the largest entry of the position rows of ``T_R`` grows roughly as
  its inverse (at 0.05 it is about 36 mm/mm), so the bound keeps the
  first-order model meaningful.

The defaults cover the valid poses of the paper's Tables 2 and 3 (tilts of 64
to 81 degrees, lengths 262 to 377 mm, heights 304 to 396 mm); with a stroke
starting at 250 mm and ``L_O'E = 220`` mm this is a workspace of large tilts
(about 55 to 85 degrees). Table 2's group 1 (tilt 89 degrees) and Table 3's
group 2 (84 degrees) lie beyond the forward singularity, on another assembly
mode, and are not reachable from the home pose (see
``docs/paper-reproduction.md``).
"""

import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ..options import MAX_TILT_RANGE, MIN_CONDITIONING_RANGE, POSE_REPLICATES, SAMPLINGS, Sampling
from ..validation import check_choice, check_interval
from .kinematics import loop_state, pose_from_tilt

if TYPE_CHECKING:
    from .geometry import Geometry


#: Why a design cannot drive to a pose (:meth:`Workspace.task`), by index.
UNREACHABLE = ("", "its lengths are beyond the actuator stroke", "it is not on the home assembly mode", "it is near a forward singularity")
#: How far a task pose may be from the mechanism's constraint: x_E, y_E (mm) and q3.
POSITION_ATOL = 1e-3
POSE_ATOL = 1e-6


def _check_range(value: Any, name: str, positive: bool = False) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"The '{name}' parameter must be a pair (min, max) of numbers; got {value!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi) or (positive and lo <= 0):
        raise ValueError(f"The '{name}' parameter must be a pair (min, max) with {'0 < ' if positive else ''}min < max; got {value!r}")
    return lo, hi


def inverse_condition(J: np.ndarray, length: float) -> np.ndarray:
    """``sigma_min / sigma_max`` of constraint Jacobians ``(..., 6, 6)`` whose
    rotation columns are divided by ``length`` (mm); 0 where not finite."""
    scale = np.array([1.0, 1.0, 1.0, 1.0 / length, 1.0 / length, 1.0 / length])
    J = J * scale
    finite = np.all(np.isfinite(J), axis=(-2, -1))
    s = np.linalg.svd(np.where(finite[..., None, None], J, 0.0), compute_uv=False)
    return np.where(finite & (s[..., 0] > 0), s[..., -1] / np.where(s[..., 0] > 0, s[..., 0], 1.0), 0.0)


@dataclass(frozen=True)
class WorkspaceSample:
    """Reachable points of a workspace.

    Attributes
    ----------
    coords : ndarray, shape (M, 3)
        ``(z_E, q1, q2)``.
    poses : ndarray, shape (M, 7)
        Nominal poses ``[x_E, y_E, z_E, q0, q1, q2, q3]``.
    lengths : ndarray, shape (M, 3)
        Commanded limb lengths, mm.
    volume : float
        Estimated workspace volume in ``(z_E, q1, q2)`` coordinates, mm.
    weights : ndarray, shape (M,)
        Volume element of each point (``volume / M``), for eq. (20).
    n_candidates : int
        Points of the box drawn to find these.
    index : ndarray of int, shape (M,)
        Each point's index in the sequence of candidates (of a grid: in the grid), so
        that samples of two designs drawn from one sequence name their common points alike.
    box_volume : float
        Volume of the candidate box, mm (NaN for a task or a grid: no volume interval).
    """

    coords: np.ndarray
    poses: np.ndarray
    lengths: np.ndarray
    volume: float
    weights: np.ndarray
    n_candidates: int
    index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    box_volume: float = float("nan")

    def __len__(self) -> int:
        return len(self.coords)


@dataclass(frozen=True)
class Workspace:
    """Limits that define the reachable workspace (module docstring).

    Parameters
    ----------
    z_range : (float, float)
        Height of ``E`` above the base, mm.
    max_tilt : float
        Largest angle between ``Z'`` and ``Z``, degrees, in (0, 180).
    stroke : (float, float)
        Commanded limb length limits, mm.
    min_conditioning : float
        Smallest accepted inverse condition number of the scaled constraint
        Jacobian (module docstring), in [0, 1).
    """

    z_range: tuple[float, float] = (300.0, 400.0)
    max_tilt: float = 85.0
    stroke: tuple[float, float] = (250.0, 400.0)
    min_conditioning: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(self, "z_range", _check_range(self.z_range, "z_range"))
        object.__setattr__(self, "stroke", _check_range(self.stroke, "stroke", positive=True))
        object.__setattr__(self, "max_tilt", check_interval(self.max_tilt, MAX_TILT_RANGE, "max_tilt", "degrees"))
        object.__setattr__(self, "min_conditioning", check_interval(self.min_conditioning, MIN_CONDITIONING_RANGE, "min_conditioning"))

    @property
    def q_bound(self) -> float:
        """Largest ``|q1|``, ``|q2|``: ``sin(max_tilt / 2)``."""
        return float(np.sin(np.deg2rad(self.max_tilt) / 2))

    @property
    def box_volume(self) -> float:
        """Volume of the ``(z_E, q1, q2)`` box that holds the workspace, mm."""
        return (self.z_range[1] - self.z_range[0]) * (2 * self.q_bound) ** 2

    def box_from_unit(self, u: ArrayLike) -> np.ndarray:
        """Map points of the unit cube ``(..., 3)`` to ``(z_E, q1, q2)`` in the box."""
        u = np.asarray(u, dtype=float)
        lo = np.array([self.z_range[0], -self.q_bound, -self.q_bound])
        hi = np.array([self.z_range[1], self.q_bound, self.q_bound])
        return lo + u * (hi - lo)

    def reachable(self, geometry: "Geometry", coords: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Which points ``(..., 3)`` of ``(z_E, q1, q2)`` are reachable; bool (...).

        Also returns the poses and commanded lengths of all points (NaN-free
        only where the tilt is defined): ``(mask, poses, lengths)``.
        """
        coords = np.asarray(coords, dtype=float)
        z, q1, q2 = coords[..., 0], coords[..., 1], coords[..., 2]
        s = q1 * q1 + q2 * q2
        in_box = (z >= self.z_range[0]) & (z <= self.z_range[1])
        in_tilt = 2 * np.arcsin(np.sqrt(np.minimum(s, 1.0))) <= np.deg2rad(self.max_tilt)
        in_tilt &= s < 1
        poses = pose_from_tilt(geometry, z, np.where(in_tilt, q1, 0.0), np.where(in_tilt, q2, 0.0))
        lengths, why = self._drive(geometry, poses)
        return in_box & in_tilt & (why == 0), poses, lengths

    def _drive(self, geometry: "Geometry", poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The commanded lengths of ``poses`` (..., 7) and why each cannot be driven: an index
        of :data:`UNREACHABLE` (0: it can)."""
        lengths, why, _c = self._limits(geometry, poses)
        return lengths, why

    def _limits(self, geometry: "Geometry", poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_drive` and each pose's inverse condition number."""
        state = loop_state(geometry, poses)
        lengths = state.lengths - geometry.length_offsets
        J = state.jacobian
        in_stroke = np.all((lengths >= self.stroke[0]) & (lengths <= self.stroke[1]), axis=-1)
        home = np.linalg.det(J) > 0
        conditioning = inverse_condition(J, geometry.platform_radius)
        why = np.where(~in_stroke, 1, np.where(~home, 2, np.where(conditioning < self.min_conditioning, 3, 0)))
        return lengths, why, conditioning

    def drivable(self, geometry: "Geometry", poses: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Whether ``geometry`` can drive to each of ``poses`` (..., 7) within the stroke, on the
        home assembly mode and at least ``min_conditioning`` (the box limits ``z_range`` and
        ``max_tilt`` not applied), and each pose's inverse condition number.

        Parameters
        ----------
        geometry : Geometry
        poses : array-like, shape (..., 7)

        Returns
        -------
        ok : ndarray of bool, shape (...)
        conditioning : ndarray, shape (...)
            The inverse condition number of the scaled constraint Jacobian (module docstring).
        """
        _lengths, why, conditioning = self._limits(geometry, np.asarray(poses, dtype=float))
        return why == 0, conditioning

    def task(self, geometry: "Geometry", poses: ArrayLike) -> tuple[WorkspaceSample, list[tuple[int, str]]]:
        """A task's poses as a design reaches them: every pose of ``poses`` (M, 7) the design
        can drive to (its commanded lengths within the stroke, on the home assembly mode, an
        inverse condition number of at least ``min_conditioning``; the box limits
        ``z_range`` and ``max_tilt`` do not apply: the task sets the poses).

        Returns
        -------
        sample : WorkspaceSample
            The reachable poses, ``index`` their rows in ``poses``; its volume is NaN (a task
            is not a sample of a volume) and each pose's weight 1.
        unreachable : list of (int, str)
            The row of each pose the design cannot reach and why.

        Raises
        ------
        ValueError
            When a pose is not one of this mechanism (``q3 != 0``, or ``x_E, y_E`` not those
            that ``(z_E, q1, q2)`` constrain, :func:`~ucr3core.pose_from_tilt`), naming its row.
        """
        poses = np.asarray(poses, dtype=float)
        if poses.ndim != 2 or poses.shape[1] != 7 or not len(poses):
            raise ValueError(f"The 'poses' argument must have shape (M, 7) with M >= 1; got {poses.shape}")
        q = poses[:, 3:] * np.where(poses[:, 3:4] < 0, -1.0, 1.0)
        s = q[:, 1] ** 2 + q[:, 2] ** 2
        bad = (np.abs(q[:, 3]) > POSE_ATOL) | (s >= 1)
        constrained = pose_from_tilt(geometry.nominal(), poses[:, 2], np.where(bad, 0.0, q[:, 1]), np.where(bad, 0.0, q[:, 2]))
        bad |= np.any(np.abs(constrained[:, :2] - poses[:, :2]) > POSITION_ATOL, axis=-1)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"row {row + 1} is not a pose of this mechanism: with q3 = 0, (z_E, q1, q2) = {tuple(np.round(poses[row, [2, 4, 5]], 9))} "
                f"constrain x_E, y_E = {tuple(np.round(constrained[row, :2], 6))} mm (got {tuple(poses[row, :2])}, q3 = {poses[row, 6]:.3g})"
            )
        lengths, why = self._drive(geometry, constrained)
        ok = why == 0
        coords = np.c_[constrained[:, 2], constrained[:, 4], constrained[:, 5]]
        index = np.flatnonzero(ok)
        sample = WorkspaceSample(coords[ok], constrained[ok], lengths[ok], float("nan"), np.ones(len(index)), len(poses), index)
        return sample, [(int(r), UNREACHABLE[why[r]]) for r in np.flatnonzero(~ok)]

    def grid(self, geometry: "Geometry", n_z: int = 11, n_q: int = 21) -> WorkspaceSample:
        """The reachable points of a regular ``n_z x n_q x n_q`` grid over the box.

        The volume estimate is the box volume times the reachable fraction.
        """
        for name, n in (("n_z", n_z), ("n_q", n_q)):
            if int(n) != n or n < 2:
                raise ValueError(f"The '{name}' parameter must be an integer >= 2; got {n!r}")
        axes = (
            np.linspace(*self.z_range, int(n_z)),
            np.linspace(-self.q_bound, self.q_bound, int(n_q)),
            np.linspace(-self.q_bound, self.q_bound, int(n_q)),
        )
        coords = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        return self._keep(geometry, coords, np.arange(len(coords)), len(coords), replicates=False)

    def sample(self, geometry: "Geometry", n: int, rng: np.random.Generator | int | None = None, method: Sampling = "sobol") -> WorkspaceSample:
        """``n`` reachable points drawn uniformly over the workspace.

        Parameters
        ----------
        geometry : Geometry
        n : int
            Number of reachable points wanted.
        rng : numpy.random.Generator | int | None
            Seed of the scrambled Sobol sequence (or of the uniform draws).
        method : {"sobol", "random"}
            Scrambled Sobol points (``scipy.stats.qmc.Sobol``) or plain
            uniform random points of the box; only reachable ones are kept.

        Returns
        -------
        WorkspaceSample
            The first ``n`` reachable points of the sequence; the volume is
            the box volume times the fraction of candidates that were
            reachable up to the ``n``-th.
        """
        if int(n) != n or n < 1:
            raise ValueError(f"The 'n' parameter must be a positive integer; got {n!r}")
        n = int(n)
        found, n_found, drawn = [], 0, 0
        for index, u in self._sequence(rng, method, 2 * n):
            coords = self.box_from_unit(u)
            ok = self.reachable(geometry, coords)[0]
            found.append(np.c_[coords[ok], index[ok]])
            n_found += int(ok.sum())
            drawn = int(index[-1]) + 1
            if n_found >= n:
                break
            if drawn >= 2**16 and n_found < 1e-4 * drawn:
                raise ValueError(
                    f"The workspace {self} holds (almost) no reachable point for this geometry "
                    f"(eta={geometry.eta:g}): {n_found} of {drawn} candidates were reachable"
                )
        points = np.concatenate(found)[:n]
        index = points[:, 3].astype(np.int64)
        return self._keep(geometry, points[:, :3], index, int(index[-1]) + 1, all_reachable=True)

    def candidates(self, geometry: "Geometry", n_candidates: int, rng: np.random.Generator | int | None = None, method: Sampling = "sobol") -> WorkspaceSample:
        """The reachable points among the first ``n_candidates`` points of the box's
        sequence: what a design reaches of a set of candidates common to every design
        (the same ``rng`` gives the same candidates whatever the geometry and limits of the
        box; a point a design cannot reach is dropped, not replaced).

        Parameters
        ----------
        geometry : Geometry
        n_candidates : int
            Points of the sequence to try (for instance ``n_candidates`` of another
            design's :meth:`sample`, so that this one is scored on its candidates).
        rng, method
            As for :meth:`sample`.

        Returns
        -------
        WorkspaceSample
            ``index`` says which candidates were reached; the volume is the box volume
            times the reached fraction.

        Raises
        ------
        ValueError
            When the design reaches none of the candidates.
        """
        if int(n_candidates) != n_candidates or n_candidates < 1:
            raise ValueError(f"The 'n_candidates' parameter must be a positive integer; got {n_candidates!r}")
        n_candidates = int(n_candidates)
        u = next(self._sequence(rng, method, n_candidates))[1][:n_candidates]
        coords = self.box_from_unit(u)
        sample = self._keep(geometry, coords, np.arange(n_candidates), n_candidates)
        if not len(sample):
            raise ValueError(f"The workspace {self} holds none of the {n_candidates} candidates for this geometry (eta={geometry.eta:g})")
        return sample

    def _sequence(
        self, rng: np.random.Generator | int | None, method: Sampling, n: int, replicates: int = POSE_REPLICATES
    ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Batches ``(candidate indices, points of the unit cube)`` of the candidate sequence, in
        order, so that the same ``rng`` gives the same candidates whatever the batch sizes
        (batches of a power of two >= ``n``, at least 1024).

        ``"sobol"``: :data:`POSE_REPLICATES` independently scrambled Sobol sequences
        (``scipy.stats.qmc.Sobol``, Owen's scrambling; randomized QMC replicates), interleaved:
        candidate ``k`` is point ``k // R`` of replicate ``k mod R``, so the first ``n``
        candidates hold a prefix of every replicate, and the pose groups of the intervals
        (``k mod R``, :data:`~ucr3core.uncertainty.intervals.POSE_GROUPS`) are the replicates.
        ``"random"``: uniform random points. (``replicates``: another count, a power of 2, for
        ``benchmarks/bench_pose_groups.py``, which measures what each count gives.)"""
        check_choice(method, SAMPLINGS, "method")
        rng = np.random.default_rng(rng)
        engines = []
        if method == "sobol":
            from scipy.stats import qmc  # imported where used: scipy.stats costs about a second to import (random points need none)

            engines = [qmc.Sobol(d=3, scramble=True, seed=child) for child in rng.spawn(replicates)]
        batch = max(1024, 1 << int(np.ceil(np.log2(n))))
        drawn = 0
        while True:
            if engines:
                with warnings.catch_warnings():  # a prefix of a replicate that is not a power of 2 long: still an RQMC estimate
                    warnings.filterwarnings("ignore", message="The balance properties of Sobol", category=UserWarning)
                    u = np.stack([e.random(batch // replicates) for e in engines], axis=1).reshape(batch, 3)
            else:
                u = rng.random((batch, 3))
            yield drawn + np.arange(batch), u
            drawn += batch

    def _keep(
        self, geometry: "Geometry", coords: np.ndarray, index: np.ndarray, n_candidates: int, all_reachable: bool = False, replicates: bool = True
    ) -> "WorkspaceSample":
        ok, poses, lengths = self.reachable(geometry, coords)
        if not all_reachable:
            coords, poses, lengths, index = coords[ok], poses[ok], lengths[ok], index[ok]
        m = len(coords)
        volume = self.box_volume * (m / n_candidates)
        weights = np.full(m, volume / m) if m else np.zeros(0)
        box = self.box_volume if replicates else float("nan")  # a grid's volume has no interval
        return WorkspaceSample(coords, poses, lengths, volume, weights, int(n_candidates), np.asarray(index, dtype=np.int64), box)

    def volume(self, geometry: "Geometry", n: int = 4096, rng: np.random.Generator | int | None = 0) -> float:
        """Workspace volume in ``(z_E, q1, q2)`` coordinates, mm (Sobol estimate from ``n`` reachable points)."""
        return self.sample(geometry, n, rng=rng).volume
