"""The core's objects of the sections every kind shares: the geometry and the workspace."""

import numpy as np

from ucr3core import PARAM_NAMES, Geometry, Workspace, vector_from_names

from ..io.measurements import load_geometry


def build_geometry(gc):
    """The geometry of a :class:`~pipeline.config.GeometryConfig` (file, then fixed errors)."""
    if gc.file:
        base = load_geometry(gc.file)
    else:
        base = Geometry(eta=gc.eta, platform_radius=gc.platform_radius, end_effector_length=gc.end_effector_length)
    if gc.errors:
        base = base.perturbed(vector_from_names(gc.errors, "geometry.errors", default=np.zeros(len(PARAM_NAMES))))
    return base


def build_workspace(wc):
    return Workspace(z_range=wc.z_range, max_tilt=wc.max_tilt, stroke=wc.stroke, min_conditioning=wc.min_conditioning)


_REACHABLE: dict = {}  # (repr of the geometry config, of the workspace config): the core's message or None


def unreachable(gc, wc) -> str | None:
    """Why the workspace ``wc`` holds no reachable pose for the geometry ``gc`` (the core's
    message), or None when it holds some (one Sobol sample: milliseconds; kept per pair)."""
    key = (repr(gc), repr(wc))
    if key not in _REACHABLE:
        try:
            build_workspace(wc).sample(build_geometry(gc), 1, rng=0)
            _REACHABLE[key] = None
        except ValueError as exc:
            _REACHABLE[key] = str(exc)
    return _REACHABLE[key]
