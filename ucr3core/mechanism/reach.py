"""What a geometry can reach within its stroke and conditioning limits, whatever the
``z_range`` and ``max_tilt`` of a :class:`~ucr3core.Workspace` (``ucr3 workspace``).

The 3 DOF ``(z_E, q1, q2)`` (:func:`~ucr3core.pose_from_tilt`) are explored on a polar grid:
heights ``z_E``, radii ``r = sqrt(q1^2 + q2^2) = sin(tilt / 2)`` and azimuths ``atan2(q2, q1)``,
cells of equal ``dr`` and ``dphi`` (a cell's area in the ``(q1, q2)`` plane is ``r dr dphi``). A
cell is reachable when its pose is drivable (:meth:`~ucr3core.Workspace.reachable` without the
box limits: the commanded lengths within ``stroke``, the home assembly mode, an inverse condition
number of at least ``min_conditioning``). A workspace box ``z_range x [-q_b, q_b]^2`` with
``q_b = sin(max_tilt / 2)`` holds the disk ``r <= q_b`` of its tilt limit: the fraction of its
uniform candidates that are reachable is the reachable area within the disk over the square's
``4 q_b^2`` (at most ``pi / 4``), averaged over its heights. Volumes are in the workspace's own
unit, mm (``q1``, ``q2`` are dimensionless), as ``WorkspaceSample.volume``.
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .kinematics import pose_from_tilt
from .workspace import Workspace

if TYPE_CHECKING:
    from .geometry import Geometry

#: The largest tilt explored, degrees (a cell beyond it is never reachable on the home mode).
MAX_EXPLORED_TILT = 120.0


@dataclass(frozen=True)
class ReachMap:
    """The reachable cells of a geometry over a polar grid of ``(z_E, r, phi)`` (module docstring).

    Attributes
    ----------
    z_edges : ndarray, shape (n_z + 1,)
        Heights of ``E`` bounding the cells, mm.
    r_edges : ndarray, shape (n_r + 1,)
        Radii ``sin(tilt / 2)`` bounding the cells (dimensionless).
    n_phi : int
        Azimuths per ring.
    reachable : ndarray of bool, shape (n_z, n_r, n_phi)
        Whether the pose at each cell's centre is drivable.
    conditioning : ndarray, shape (n_z, n_r, n_phi)
        Its inverse condition number (0 where not drivable for another reason).
    """

    z_edges: np.ndarray
    r_edges: np.ndarray
    n_phi: int
    reachable: np.ndarray
    conditioning: np.ndarray

    @property
    def z(self) -> np.ndarray:
        """Cell centres, mm (n_z,)."""
        return 0.5 * (self.z_edges[1:] + self.z_edges[:-1])

    @property
    def tilt(self) -> np.ndarray:
        """Ring centres as tilts, degrees (n_r,)."""
        return np.rad2deg(2 * np.arcsin(0.5 * (self.r_edges[1:] + self.r_edges[:-1])))

    def _area(self) -> np.ndarray:
        """Reachable area in the ``(q1, q2)`` plane per height and ring, (n_z, n_r)."""
        r = 0.5 * (self.r_edges[1:] + self.r_edges[:-1])
        dr, dphi = np.diff(self.r_edges), 2 * np.pi / self.n_phi
        return self.reachable.sum(axis=-1) * (r * dr * dphi)

    @property
    def volume(self) -> float:
        """The reachable volume in ``(z_E, q1, q2)``, mm."""
        return float(self._area().sum(axis=1) @ np.diff(self.z_edges))

    def tilt_range(self) -> np.ndarray:
        """``(n_z, 2)``: the smallest and largest tilt (degrees) reachable at some azimuth at each
        height, NaN where nothing is."""
        any_phi = self.reachable.any(axis=-1)
        t = self.tilt
        lo = np.where(any_phi, t[None, :], np.inf).min(axis=1)
        hi = np.where(any_phi, t[None, :], -np.inf).max(axis=1)
        return np.where(np.isfinite(lo), np.c_[lo, hi].T, np.nan).T

    def fraction(self, z_range: tuple[float, float], max_tilt: float) -> float:
        """The predicted fraction of a workspace box's candidates that are reachable (module
        docstring), from the cells inside it."""
        qb = np.sin(np.deg2rad(max_tilt) / 2)
        z = self.z
        rows = (z >= z_range[0]) & (z <= z_range[1])
        r = 0.5 * (self.r_edges[1:] + self.r_edges[:-1])
        if not rows.any() or qb <= 0:
            return 0.0
        return float(self._area()[rows][:, r <= qb].sum() / (rows.sum() * 4 * qb * qb))

    def suggest(self, fraction: float) -> tuple[tuple[float, float], float, float]:
        """The workspace box of largest reachable volume whose candidates are at least
        ``fraction`` reachable (predicted, :meth:`fraction`): ``(z_range, max_tilt, predicted
        fraction)``; a box's limits are cell edges. ValueError when none is (or ``fraction`` is
        not below ``pi / 4``, the disk's share of its square)."""
        if not 0 < fraction < np.pi / 4:
            raise ValueError(f"The 'fraction' argument must be in (0, {np.pi / 4:.3f}) (the tilt disk's share of the box); got {fraction!r}")
        area = self._area()  # (n_z, n_r)
        inner = np.cumsum(area, axis=1)  # within r < r_edges[k + 1]
        qb = self.r_edges[1:]  # a box of half-width r_edges[k + 1] holds rings 0..k
        total = np.r_[np.zeros((1, len(qb))), np.cumsum(inner, axis=0)]  # (n_z + 1, n_r): heights 0..i-1
        lo, hi = np.triu_indices(len(self.z), 0)  # boxes over the cells lo..hi
        reach = total[hi + 1] - total[lo]  # (pairs, n_r)
        heights = (hi - lo + 1)[:, None]
        share = reach / (heights * 4 * qb * qb)
        volume = reach * (self.z_edges[1] - self.z_edges[0])  # cells of equal height: reachable area x dz
        volume = np.where(share >= fraction, volume, -1.0)
        best = np.unravel_index(np.argmax(volume), volume.shape)
        if volume[best] < 0:
            raise ValueError(f"no workspace box keeps {fraction:.0%} of its candidates for this geometry (it reaches a volume of {self.volume:.3g} mm)")
        i, k = best
        z_range = (float(self.z_edges[lo[i]]), float(self.z_edges[hi[i] + 1]))
        return z_range, float(np.rad2deg(2 * np.arcsin(qb[k]))), float(share[best])


def reach_map(
    geometry: "Geometry",
    stroke: tuple[float, float],
    min_conditioning: float,
    *,
    z_range: tuple[float, float] | None = None,
    max_tilt: float = MAX_EXPLORED_TILT,
    n_z: int = 64,
    n_r: int = 40,
    n_phi: int = 48,
) -> ReachMap:
    """The reachable cells of ``geometry`` over heights ``z_range`` and tilts up to
    ``max_tilt`` (module docstring).

    Parameters
    ----------
    geometry : Geometry
    stroke : (float, float)
        Commanded limb length limits, mm.
    min_conditioning : float
        Smallest accepted inverse condition number, in [0, 1).
    z_range : (float, float), optional
        Heights of ``E`` explored, mm; default ``[0, stroke[1] + L_O'E]`` explored coarsely, then
        again over the heights found reachable (a cell of a twentieth of them, at most).
    max_tilt : float
        Largest tilt explored, degrees.
    n_z, n_r, n_phi : int
        Cells per height, radius and azimuth.

    Returns
    -------
    ReachMap
    """
    limits = Workspace(stroke=stroke, min_conditioning=min_conditioning)  # checked here
    if z_range is None:
        coarse = reach_map(
            geometry, stroke, min_conditioning, z_range=(0.0, stroke[1] + geometry.end_effector_length), max_tilt=max_tilt, n_z=48, n_r=16, n_phi=24
        )
        rows = np.flatnonzero(coarse.reachable.any(axis=(1, 2)))
        if not len(rows):
            return coarse
        dz = coarse.z_edges[1] - coarse.z_edges[0]
        z_range = (max(0.0, coarse.z_edges[rows[0]] - dz), coarse.z_edges[rows[-1] + 1] + dz)
    z_edges = np.linspace(*z_range, n_z + 1)
    r_edges = np.linspace(0.0, np.sin(np.deg2rad(max_tilt) / 2), n_r + 1)
    z = 0.5 * (z_edges[1:] + z_edges[:-1])
    r = 0.5 * (r_edges[1:] + r_edges[:-1])
    phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    Z, R, P = np.meshgrid(z, r, phi, indexing="ij")
    poses = pose_from_tilt(geometry, Z, R * np.cos(P), R * np.sin(P))  # as Workspace.reachable does
    state_ok, conditioning = limits.drivable(geometry, poses)
    return ReachMap(z_edges, r_edges, int(n_phi), state_ok, conditioning)
