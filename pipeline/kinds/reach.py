"""What a geometry's ``[workspace]`` keeps of its candidates and a ``[workspace]`` that keeps a
stated fraction (:func:`suggest`), measured with the core's own sampling: what ``ucr3 workspace``
reports and what a ``[workspace]`` that reaches nothing is told (:func:`suggestion_text`)."""

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..options import DEFAULT_FRACTION

#: Candidates drawn to measure what a ``[workspace]`` keeps (at least this many reachable).
MEASURED_POINTS = 2000


def exact_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of ``k`` successes in ``n`` independent trials: the
    candidates are uniform random points, each reachable or not on its own."""
    from scipy import special

    tail = (1.0 - level) / 2.0
    low = float(special.betaincinv(k, n - k + 1.0, tail)) if k > 0 else 0.0
    high = float(special.betaincinv(k + 1.0, n - k, 1.0 - tail)) if k < n else 1.0
    return low, high


@dataclass(frozen=True)
class Suggestion:
    """A ``[workspace]`` box that keeps ``fraction`` of its candidates (measured: ``kept`` of
    ``candidates`` uniform random ones), and its reachable volume, mm."""

    z_range: tuple[float, float]
    max_tilt: float
    stroke: tuple[float, float]
    min_conditioning: float
    kept: int
    candidates: int
    volume: float

    @property
    def fraction(self) -> float:
        return self.kept / self.candidates

    def interval(self) -> tuple[float, float]:
        """The 95 % interval of the kept fraction (:func:`exact_interval`)."""
        return exact_interval(self.kept, self.candidates)

    def fragment(self) -> str:
        """The ``[workspace]`` table, TOML."""
        return (
            "[workspace]\n"
            f"z_range = [{self.z_range[0]:.1f}, {self.z_range[1]:.1f}]\n"
            f"max_tilt = {self.max_tilt:.1f}\n"
            f"stroke = [{self.stroke[0]:.1f}, {self.stroke[1]:.1f}]\n"
            f"min_conditioning = {self.min_conditioning:g}\n"
        )


def measure(geometry: Any, workspace: Any, rng: int = 0) -> tuple[int, int, float]:
    """``(reachable, candidates, volume)`` of uniform random candidates of a core ``Workspace``
    until :data:`MEASURED_POINTS` are reachable ((0, n, 0) when none is)."""
    try:
        s = workspace.sample(geometry, MEASURED_POINTS, rng=rng, method="random")
    except ValueError:
        return 0, 65536, 0.0
    return len(s), int(s.n_candidates), float(s.volume)


def suggest(geometry: Any, stroke: tuple, min_conditioning: float, fraction: float = DEFAULT_FRACTION, reach: Any = None) -> Suggestion:
    """The ``[workspace]`` of largest reachable volume that keeps at least ``fraction`` of its
    candidates (:meth:`ucr3core.ReachMap.suggest`, its limits rounded inwards to 1 mm and 0.1
    degree), measured with the core's own sampling."""
    from ucr3core import Workspace, reach_map

    reach = reach if reach is not None else reach_map(geometry, stroke, min_conditioning)
    target = fraction
    while True:  # the grid's prediction a little low or the rounding costing a share: ask for a little more
        (z0, z1), tilt, _predicted = reach.suggest(target)
        z_range, max_tilt = (float(np.ceil(z0)), float(np.floor(z1))), float(np.floor(tilt * 10) / 10)
        kept, candidates, volume = measure(geometry, Workspace(z_range=z_range, max_tilt=max_tilt, stroke=stroke, min_conditioning=min_conditioning))
        if kept >= fraction * candidates or target + 0.01 >= np.pi / 4:
            return Suggestion(z_range, max_tilt, tuple(stroke), float(min_conditioning), kept, candidates, volume)
        target += 0.01


def suggestion_text(gc: Any, wc: Any) -> str:
    """What a refused ``[workspace]`` is told: the fragment ``ucr3 workspace`` suggests (empty when
    the geometry reaches nothing within its stroke)."""
    from .build import build_geometry

    try:
        s = suggest(build_geometry(gc), tuple(wc.stroke), wc.min_conditioning)
    except ValueError:
        return ""
    return (
        f"; for this geometry and stroke ucr3 workspace suggests [workspace] z_range = [{s.z_range[0]:g}, {s.z_range[1]:g}], "
        f"max_tilt = {s.max_tilt:g}, which keeps {s.fraction:.0%} of its candidates (ucr3 workspace FILE shows what it reaches)"
    )
