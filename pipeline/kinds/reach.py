"""What a geometry's ``[workspace]`` keeps of its candidates and a ``[workspace]`` that keeps a
stated fraction (:func:`suggest`), measured with the core's own sampling: what ``ucr3 workspace``
reports and what a ``[workspace]`` that reaches nothing is told (:func:`suggestion_text`)."""

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..options import DEFAULT_FRACTION

#: Uniform random candidates a ``[workspace]`` is measured on: the share it keeps has a
#: binomial interval of at most +-0.8 percentage points (95 %).
MEASURED_CANDIDATES = 2**14


@dataclass(frozen=True)
class Suggestion:
    """A ``[workspace]`` box that keeps ``fraction`` of its candidates (measured: ``kept`` of
    ``candidates`` uniform random ones) and the volume of its box, mm (its reachable volume is
    ``box_volume * fraction``)."""

    z_range: tuple[float, float]
    max_tilt: float
    stroke: tuple[float, float]
    min_conditioning: float
    kept: int
    candidates: int
    box_volume: float

    @property
    def fraction(self) -> float:
        return self.kept / self.candidates

    def fragment(self) -> str:
        """The ``[workspace]`` table, TOML."""
        return (
            "[workspace]\n"
            f"z_range = [{self.z_range[0]:.1f}, {self.z_range[1]:.1f}]\n"
            f"max_tilt = {self.max_tilt:.1f}\n"
            f"stroke = [{self.stroke[0]:.1f}, {self.stroke[1]:.1f}]\n"
            f"min_conditioning = {self.min_conditioning:g}\n"
        )


def measure(geometry: Any, workspace: Any, rng: int = 0) -> tuple[int, int]:
    """``(reachable, candidates)`` of :data:`MEASURED_CANDIDATES` uniform random candidates of a
    core ``Workspace`` (its box, its tilt limit, the geometry's stroke and conditioning)."""
    try:
        return len(workspace.candidates(geometry, MEASURED_CANDIDATES, rng=rng, method="random")), MEASURED_CANDIDATES
    except ValueError:  # none of them reachable
        return 0, MEASURED_CANDIDATES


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
        box = Workspace(z_range=z_range, max_tilt=max_tilt, stroke=stroke, min_conditioning=min_conditioning)
        kept, candidates = measure(geometry, box)
        if kept >= fraction * candidates or target + 0.01 >= np.pi / 4:
            return Suggestion(z_range, max_tilt, tuple(stroke), float(min_conditioning), kept, candidates, box.box_volume)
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
