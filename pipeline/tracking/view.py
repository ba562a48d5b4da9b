"""What a run's recording shows besides its iterations: a :class:`RunView`.

The run kinds (:mod:`pipeline.kinds`) fill one at the end of a run;
the sinks draw it (rerun: :mod:`.rerun_sink`; Foxglove: :mod:`.foxglove`).
Positions are in mm here, as the core computes them; the sinks write metres.
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ucr3core import quaternion_from_matrix, quaternion_xyzw_from_wxyz

#: The colour map of coloured points (perceptually uniform, readable in grey).
COLORMAP = "viridis"
#: sqrt of the chi-squared 95 % quantile with 3 degrees of freedom: the
#: half-axes of the 95 % ellipsoid of a 3D normal, in standard deviations.
CHI3_95 = 2.7954834829151074


def colormap(values, lo=None, hi=None):
    """RGBA in [0, 1] of ``values`` on :data:`COLORMAP` between ``lo`` and ``hi``
    (default their range); NaN is grey. Returns ``(colors (N, 4), lo, hi)``."""
    from matplotlib import colormaps

    v = np.asarray(values, dtype=float)
    finite = v[np.isfinite(v)]
    lo = float(finite.min()) if lo is None and finite.size else (0.0 if lo is None else lo)
    hi = float(finite.max()) if hi is None and finite.size else (1.0 if hi is None else hi)
    t = np.clip((v - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.full(v.shape, 0.5)
    rgba = colormaps[COLORMAP](np.nan_to_num(t, nan=0.0))
    rgba[~np.isfinite(v)] = (0.6, 0.6, 0.6, 1.0)
    return rgba, lo, hi


@dataclass
class Bars:
    """A bar chart of named values: ``values`` (K,) shown in ``unit`` (already scaled).

    The recording draws the bars at abscissa 0, 1, ... and, beside them, a table of
    the numbered names and values (:meth:`table`); the names in ``marked`` carry a
    dagger there, explained by ``mark`` (the calibration marks the parameters of the
    combinations it cannot identify)."""

    title: str
    unit: str
    names: tuple
    values: np.ndarray
    marked: tuple = ()
    mark: str = ""

    def table(self):
        """The bars as a markdown table: bar number, name (daggered when marked), value."""
        unit = "" if self.unit in ("", "1") else f" / {self.unit}"
        rows = [f"| {k} | {name}{' †' if name in self.marked else ''} | {value:.4g} |" for k, (name, value) in enumerate(zip(self.names, self.values))]
        foot = f"\n\n† {self.mark}" if self.marked and self.mark else ""
        return f"**{self.title}**\n\n| bar | name | value{unit} |\n|---:|---|---:|\n" + "\n".join(rows) + foot


@dataclass
class RunView:
    """What the recording shows at the end of a run.

    Attributes
    ----------
    geometry : Geometry or None
        The manipulator drawn (the nominal one).
    pose : (7,) array or None
        The pose it is drawn at, mm; ``pose_title`` says which pose it is.
    overlay : Geometry or None
        A second geometry drawn at ``pose`` (the calibrated one).
    points : (M, 3) array or None
        End-effector positions, mm (workspace sample or measured poses).
    values : (M,) array or None
        The value that colours each point; ``value_label`` names it, ``value_unit``
        is its unit (on the colour scale).
    ellipsoids : ((K, 3) centres mm, (K, 3, 3) covariances mm^2) or None
        Linear-model position error covariances, drawn as 95 % ellipsoids.
    bars : dict of str to Bars
        Bar charts by entity name.
    predicted : (M, 3) array or None
        Points a model predicts for ``points``, mm, drawn small and white; ``predicted_label``
        says what they are.
    frame : ((3, 3) array, (3,) array, str) or None
        Another frame's axes (columns, unit) and origin (mm), both in the base frame, and its
        name: drawn as a triad at the base origin pointing its axes, and an arrow toward its origin.
    notes : str
        Markdown shown beside the views (what is drawn, projections made).
    headline : str
        Markdown shown first, above what is drawn (a calibration's verdict).
    """

    geometry: Any = None
    pose: np.ndarray | None = None
    pose_title: str = ""
    overlay: Any = None
    points: np.ndarray | None = None
    values: np.ndarray | None = None
    value_label: str = ""
    value_unit: str = ""
    ellipsoids: tuple | None = None
    bars: dict = field(default_factory=dict)
    predicted: np.ndarray | None = None
    predicted_label: str = ""
    frame: tuple | None = None
    notes: str = ""
    headline: str = ""

    def colors(self):
        return colormap(self.values)[0]

    def ellipsoid_axes(self, level=CHI3_95):
        """``(centres (K, 3) mm, half-axes (K, 3) mm, quaternions (K, 4) xyzw)`` of the ellipsoids."""
        if self.ellipsoids is None:
            raise ValueError("this view has no ellipsoids")
        centers, cov = self.ellipsoids
        w, V = np.linalg.eigh(np.asarray(cov, dtype=float))
        V = V * np.where(np.linalg.det(V) < 0, -1.0, 1.0)[:, None, None]  # proper rotations
        q = quaternion_from_matrix(V)
        return np.asarray(centers, dtype=float), level * np.sqrt(np.maximum(w, 0.0)), quaternion_xyzw_from_wxyz(q)
