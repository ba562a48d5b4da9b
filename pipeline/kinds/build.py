"""The core's objects of the sections every kind shares: the geometry, the workspace and
the poses a run is scored on."""

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ucr3core import PARAM_NAMES, Geometry, Layout, Workspace, WorkspaceSample, jackknife_interval, vector_from_names, volume_rows

from ..io.measurements import load_geometry, read_task_poses


def build_geometry(gc: Any) -> Geometry:
    """The geometry of a :class:`~pipeline.config.GeometryConfig` (file, then fixed errors)."""
    if gc.file:
        base = load_geometry(gc.file)
    else:
        base = Geometry(eta=gc.eta, platform_radius=gc.platform_radius, end_effector_length=gc.end_effector_length)
    if gc.errors:
        base = base.perturbed(vector_from_names(gc.errors, "geometry.errors", default=np.zeros(len(PARAM_NAMES))))
    return base


def build_workspace(wc: Any) -> Workspace:
    return Workspace(z_range=wc.z_range, max_tilt=wc.max_tilt, stroke=wc.stroke, min_conditioning=wc.min_conditioning)


_REACHABLE: dict = {}  # (repr of the geometry config, of the workspace config): the core's message or None


def unreachable(gc: Any, wc: Any) -> str | None:
    """Why the workspace ``wc`` holds no reachable pose for the geometry ``gc`` (the core's
    message; for a task pose file also why a row is not a pose of the mechanism), or None
    when it holds some (one sample of uniform random points: milliseconds, and numpy alone, for
    every command that loads a file reads it, the read-only ones too; kept per pair)."""
    key = (repr(gc), repr(wc))
    if key not in _REACHABLE:
        try:
            if wc.poses:  # a task: its poses must be the mechanism's, and the design must reach one
                geometry = build_geometry(gc)
                sample, _ = build_workspace(wc).task(geometry.nominal(), read_task_poses(wc.poses))
                if not len(sample):
                    raise ValueError(f"this design (eta={geometry.eta:g}) reaches none of the {sample.n_candidates} task poses")
            else:
                build_workspace(wc).sample(build_geometry(gc), 1, rng=0, method="random")
            _REACHABLE[key] = None
        except ValueError as exc:
            _REACHABLE[key] = f"{wc.poses}: {exc}" if wc.poses else str(exc)
    return _REACHABLE[key]


@dataclass(frozen=True)
class PoseSet:
    """The poses a run is scored on (:func:`pose_set`).

    ``sample``: the core's ``WorkspaceSample`` (``index``: each pose's candidate index, or
    its row in the task file); ``source``: ``"task"`` (a pose file: the poses are the
    population), ``"common"`` (the candidates common to the run's stream group) or
    ``"own"`` (its own first ``n_poses`` reachable candidates); ``unreachable``: the task
    rows the design cannot reach, with why."""

    sample: WorkspaceSample
    source: str
    unreachable: list = field(default_factory=list)

    @property
    def pose_variance(self) -> bool:
        """Whether the poses are a sample of the workspace (their sampling enters the intervals)."""
        return self.source != "task"

    def metrics(self) -> dict:
        """The table's columns of the pose set: the volume with its 95 % interval (the jackknife over
        the candidate groups, :func:`ucr3core.volume_rows`; none for a task)."""
        out = {"volume": float(self.sample.volume), "n_poses": len(self.sample), "n_candidates": int(self.sample.n_candidates)}
        rows = volume_rows(self.sample)
        if np.isfinite(rows[0]):
            lo, hi, _ = jackknife_interval(rows, Layout())
            out["volume_ci_low"], out["volume_ci_high"] = float(max(lo, 0.0)), float(hi)
        if self.source == "task":
            out["n_poses_unreachable"] = len(self.unreachable)
        return out

    def notes(self) -> list:
        """What a reader of the results must know about the poses: the task poses left out."""
        if not self.unreachable:
            return []
        rows = ", ".join(f"row {r + 1} ({why})" for r, why in self.unreachable[:10])
        more = f" and {len(self.unreachable) - 10} more" if len(self.unreachable) > 10 else ""
        return [f"this design cannot reach {len(self.unreachable)} of the {self.sample.n_candidates} task poses, left out of every statistic: {rows}{more}"]


def pose_set(spec: Any, geometry: Geometry, rng: np.random.Generator, n_poses: int | None = None) -> PoseSet:
    """The poses of a run of ``geometry`` (its nominal), drawn with ``rng``.

    With a task pose file (``[workspace] poses``), its poses; else with common random
    numbers, the reachable ones among the candidates of the run's stream group: the first
    candidates up to the ``n_poses``-th that the group's reference design reaches (so every
    design of the group is scored on the same candidates and drops those it cannot reach);
    else its own first ``n_poses`` reachable candidates.
    """
    wc = spec.config.workspace
    nominal = geometry.nominal()
    ws = build_workspace(wc)
    if wc.poses:
        sample, unreachable = ws.task(nominal, read_task_poses(wc.poses))
        if not len(sample):
            raise ValueError(f"{wc.poses}: this design (eta={geometry.eta:g}) reaches none of its {sample.n_candidates} task poses")
        return PoseSet(sample, "task", unreachable)
    n = wc.n_poses if n_poses is None else n_poses
    ref = spec.reference
    if ref is None or tuple(spec.reference_params) == tuple(spec.params):  # the reference itself: its own first n_poses
        sample = ws.sample(nominal, n, rng=rng, method=wc.sampling)
        return PoseSet(sample, "own" if ref is None else "common")
    n_candidates = build_workspace(ref.workspace).sample(build_geometry(ref.geometry).nominal(), n, rng=copy.deepcopy(rng), method=wc.sampling).n_candidates
    return PoseSet(ws.candidates(nominal, n_candidates, rng=rng, method=wc.sampling), "common")
