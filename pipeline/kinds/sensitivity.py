"""The sensitivity kind: the statistical sensitivity of eq. (20)-(21) over a
workspace sample, integrated in chunks (one iteration record each); its
section is ``[sensitivity]``."""

from dataclasses import dataclass
from typing import Any

import numpy as np

from ucr3core import (
    DEFINITIONS,
    PARAM_NAMES,
    Definition,
    Interval,
    Layout,
    jackknife_interval,
    local_sensitivity,
    pose_error_std,
    pose_mean_rows,
    pose_share_rows,
    sensitivity_coefficients,
)

from ..io.units import CI, TEXT, MetricRow, Unit
from ..tracking.blueprints import series_view
from ..tracking.logger import part_colors
from ..tracking.rerun_merge import Compared
from ..tracking.view import Bars, RunView
from .base import Kind, NullObserver, Observer, Plot, RunOutput, SectionChecker, default_of, section_of, show_scene
from .build import build_geometry, pose_set
from .constraints import POSITIVE, Choice, Number, check_section, checked
from .metrics import N_POSES, NOTES, PERCENTAGES, REACH, VOLUME

CHUNKS = Interval(1, 1000, integer=True)


@dataclass(frozen=True)
class SensitivityConfig:
    """The ``[sensitivity]`` table: the definition of eq. (20), the orientation length, the chunks."""

    definition: Definition = checked(default_of(sensitivity_coefficients, "definition"), Choice(DEFINITIONS))
    orientation_length: float | None = checked(None, Number(POSITIVE, allow_none=True))
    chunks: int = checked(8, Number(CHUNKS))


class SensitivityKind(Kind):
    name = "sensitivity"
    section = "sensitivity"
    config = SensitivityConfig
    legacy_identity = True
    topic = "/sensitivity/chunk"
    scene_title = "workspace (scene in m): end effector coloured by the local percentage of the top parameter / %"
    bars = (("percentages", "sensitivity percentages (eq. 21) / %, running per chunk"),)
    default_metric = "mean_eq19_std"
    #: The metrics its runs report, one row each (:mod:`.metrics`: the rows other kinds report too).
    metrics = (
        MetricRow(
            "mean_eq19_std",
            rf"mean_eq19_std{CI}",
            Unit("mm (eq. 19 total)"),
            "eq. (19) total standard deviation, mean over the poses, with its interval over their sampling",
        ),
        MetricRow(
            "max_eq19_std",
            r"max_eq19_std",
            Unit("mm (eq. 19 total)"),
            "eq. (19) total standard deviation, largest over the poses",
            no_interval="the largest value of the sample of poses, not a statistic of the population",
        ),
        MetricRow(
            "top_parameter",
            r"top_parameter",
            TEXT,
            "the parameter with the largest eq. (21) percentage",
            no_interval="a name; its percentage has the interval",
        ),
        PERCENTAGES,
        N_POSES,
        REACH,
        VOLUME,
        NOTES,
    )
    columns = ("volume", "mean_eq19_std", "top_parameter")
    plots = (
        Plot("percentages", "sensitivity percentages (eq. 21, Fig. 4)", "sensitivity percentage", tuple(f"percentage_{n}" for n in PARAM_NAMES)),
        Plot("volume", "workspace volume", "volume", ("volume",)),
    )
    #: A comparison overlays the 3 percentages that are largest on average over its runs.
    compared = (Compared("/running/", "sensitivity percentage of {field}", "%", top=3),)

    def check(self, c: SectionChecker, s: dict) -> SensitivityConfig:
        return SensitivityConfig(**check_section(c, "sensitivity", SensitivityConfig, s))

    def expected_iterations(self, cfg: Any) -> int:
        return max(1, min(section_of(cfg, SensitivityConfig).chunks, cfg.workspace.n_poses))

    def run(self, spec: Any, rng: np.random.Generator, observer: Observer | None = None) -> RunOutput:
        """Eq. (20)-(21) over a workspace sample, integrated in chunks (one history record each)."""
        observer = observer or NullObserver()
        cfg = spec.config
        geometry = build_geometry(cfg.geometry)
        poses = pose_set(spec, geometry, rng)
        sample = poses.sample
        scene = show_scene(geometry, sample.poses, observer)
        s = section_of(cfg, SensitivityConfig)
        chunks = np.array_split(np.arange(len(sample)), min(s.chunks, len(sample)))
        tau = np.zeros(len(PARAM_NAMES))
        history = []
        done = 0
        for i, rows in enumerate(chunks):
            tau += sensitivity_coefficients(
                geometry, sample.poses[rows], sample.weights[rows], definition=s.definition, orientation_length=s.orientation_length
            )
            done += len(rows)
            history.append({"iteration": i, "n_poses": done, "percentages": tau / tau.sum(), "tau": tau.copy()})
            observer.record(history[-1])
        shares = tau / tau.sum()
        std = pose_error_std(geometry, sample.poses, total=True)
        local = local_sensitivity(geometry, sample.poses, definition=s.definition, orientation_length=s.orientation_length)
        # the intervals over the sampling of the poses: the jackknife over the pose groups (none for a task)
        layout = Layout()
        share_lo, share_hi, _ = jackknife_interval(pose_share_rows(sample.weights[:, None] * local, sample.index, layout), layout, poses.pose_variance)
        std_lo, std_hi, _ = jackknife_interval(pose_mean_rows(std, sample.index, layout), layout, poses.pose_variance)
        metrics = {
            **poses.metrics(),
            "mean_eq19_std": float(np.mean(std)),
            "mean_eq19_std_ci_low": float(std_lo),
            "mean_eq19_std_ci_high": float(std_hi),
            "max_eq19_std": float(np.max(std)),
            "top_parameter": PARAM_NAMES[int(np.argmax(shares))],
        }
        for n, v, lo, hi in zip(PARAM_NAMES, shares, share_lo, share_hi):
            metrics[f"percentage_{n}"] = float(v)
            metrics[f"percentage_{n}_ci_low"], metrics[f"percentage_{n}_ci_high"] = max(float(lo), 0.0), float(hi)  # a task: zero width
        if poses.notes():
            metrics["notes"] = "\n".join(poses.notes())
        top = int(np.argmax(shares))
        local_percentage = 100 * local[:, top] / local.sum(axis=1)
        shown = int(np.argmax(local_percentage))
        view = RunView(
            geometry=geometry,
            pose=sample.poses[shown],
            pose_title=f"the nominal robot at the pose where {PARAM_NAMES[top]} weighs most (pose {shown}, local percentage {local_percentage[shown]:.3g} %)",
            points=sample.poses[:, :3],
            values=local_percentage,
            value_label=(
                f"end-effector positions of the workspace sample; colour: local eq. (20) percentage of {PARAM_NAMES[top]} (the top parameter) at that pose / %"
            ),
            value_unit="%",
            bars={"percentages": Bars("sensitivity percentages (eq. 21)", "%", PARAM_NAMES, 100 * shares)},
            notes=f"{len(sample)} workspace poses in {len(chunks)} chunks; the bars are the running eq. (21) percentages after each chunk.",
        )
        return RunOutput(metrics, history, {"percentages": shares, "poses": sample.poses, "eq19_std": std}, scene, view)

    def log_record(self, rr: Any, record: dict, points: np.ndarray | None) -> None:
        """The running eq. (21) percentages: the bars and one series per parameter."""
        if "percentages" in record:
            pct = 100 * np.asarray(record["percentages"], dtype=float)
            rr.bars("percentages", Bars("sensitivity percentages (eq. 21), running", "%", PARAM_NAMES, pct), colors=part_colors())
            for name, v in zip(PARAM_NAMES, pct):
                rr.scalar(f"running/{name}", v, name=f"{name} / %")

    def views(self) -> list:
        return [
            series_view(origin="running", name="sensitivity percentages per chunk / %"),
        ]
