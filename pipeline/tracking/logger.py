"""Per-iteration run logs: one logger, two sinks (MCAP and rerun).

The core returns data (each study's ``history``, one record per iteration)
and hands each record to an optional ``callback`` as soon as it is made; the
runner passes a :class:`RunLogger`'s :meth:`~RunLogger.record`, which fans the
record out to its sinks (:mod:`.mcap_sink`, :mod:`.rerun_sink`) while the run
computes. Sinks are context managers with an idempotent ``finish()`` that
always runs (also when logging raises); see :mod:`.sink` for the temporary
files and the simulated clock.
"""

import json
import pathlib

import numpy as np

from ucr3core import PARAM_NAMES

from ..io.jsonio import plain
from ..io.units import CI_SUFFIXES, rules_of, unit_of
from . import foxglove
from .blueprints import run_blueprint
from .mcap_sink import MCAP_NAME, McapSink, mcap_ok, schema_of
from .rerun_sink import RRD_NAME, RerunSink
from .rrd import rrd_verify
from .sink import Sink, iteration_time
from .view import COLORMAP, colormap

SCENE_TOPIC = "/manipulator/scene"
TF_TOPIC = "/tf"
SUMMARY_TOPIC = "/run/summary"
#: Colours of the percentile series (light to dark: p50, p95, p99) and the RMS.
SERIES_COLORS = {"p50": (120, 190, 230), "p95": (30, 110, 190), "p99": (10, 40, 100), "position": (215, 40, 40)}
#: Colours of the 23 parameters' bars, by part (base, platform, limbs, end effector).
PART_COLORS = {"base": (90, 90, 100), "platform": (40, 115, 215), "limb": (240, 140, 25), "end effector": (215, 40, 40)}


class RunLogger:
    """Fans per-iteration records out to the MCAP and rerun sinks of one run.

    Every scalar field of a record but the bounds of intervals (``*_ci_low``,
    ``*_ci_high``: the kind draws them as bands where it shows the statistic) goes
    to ``history/<field>`` in the recording (with its unit in the legend) and the
    whole record to the kind's MCAP topic; the kind (a :class:`pipeline.kinds.RunKind`) draws the rest of
    each record (``kind.log_record``) and lays out the recording
    (``kind.scene_title``, ``kind.views_for(config)``, :func:`.blueprints.run_blueprint`).
    With ``live`` (a ``rerun+http://`` URL) the recording also streams to that
    viewer; the files are the same.
    """

    def __init__(self, run_dir, spec, code_version, kind, live=None):
        run_dir = pathlib.Path(run_dir)
        self.spec = spec
        self.kind = kind
        self.topic = kind.topic
        metadata = {"run_id": spec.run_id, "config_hash": spec.config_hash, "code_version": code_version, "campaign": spec.campaign, "kind": kind.name}
        config_json = json.dumps(spec.resolved(), sort_keys=True, indent=1, default=plain)
        self.sinks: list[Sink] = []
        try:
            self.mcap = McapSink(run_dir / MCAP_NAME, metadata, config_json)
            self.sinks.append(self.mcap)
            self.rerun = RerunSink(
                run_dir / RRD_NAME,
                spec.run_id,
                recording_name(spec),
                spec.params_dict,
                run_blueprint(kind.scene_title, kind.views_for(spec.config), kind.bars_for(spec.config)),
                live=live,
            )
            self.sinks.append(self.rerun)
        except BaseException:
            self.finish(success=False)
            raise
        self._schema = None
        self._done = False
        self._points = None
        self._last = 0
        self._legends: dict = {}  # field: (legend, colour) of its history series, worked out once

    def __enter__(self):
        return self

    def scene(self, geometry, poses):
        """The workspace sample (or the measured poses) whose end-effector positions
        the 3D view shows as points, coloured as the run goes."""
        if poses is not None and len(poses):
            self._points = np.asarray(poses, dtype=float)[:, :3]
            self.rerun.time(0)
            self.rerun.points("world/points", self._points, [[150, 150, 150]])

    def record(self, record):
        """Log a history record as it is made (the core's ``callback``)."""
        i = int(record.get("iteration", self._last))
        self._last = i
        self.iteration(i, record)

    def __exit__(self, exc_type, exc, tb):
        self.finish(success=exc_type is None)

    def iteration(self, i, record):
        """Log one iteration record: the MCAP message, the history series and the kind's views."""
        message = {"iteration": int(i), **{k: plain(v) for k, v in record.items() if k != "iteration"}}
        if self._schema is None:
            self._schema = schema_of(message, f"ucr3{self.topic.replace('/', '.')}")
        ns = iteration_time(i)
        self.mcap.write(self.topic, self._schema["title"], self._schema, message, ns, i)
        rr = self.rerun
        rr.time(i)
        for k, v in message.items():
            if k != "iteration" and isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and not k.endswith(CI_SUFFIXES):
                name, color = self._legends.get(k) or self._legends.setdefault(k, self._legend(k))
                rr.scalar(f"history/{k}", v, name=name, color=color)
        self.kind.log_record(rr, record, self._points)
        for s in self.sinks:
            s.end_iteration()

    def _legend(self, field):
        """The legend (with its unit) and colour of the history series of ``field``."""
        unit = unit_of(field, rules_of(self.kind))
        label = field.removesuffix(f"_{unit.label}") if unit.label else field  # "rms_mm" is "rms / mm", not "rms mm / mm"
        return unit.axis(label.replace("_", " ")), SERIES_COLORS.get(field.rsplit("_", 1)[-1])

    def summary(self, i, metrics, view=None):
        """The final metrics, at the time of the last iteration, and what the
        run's :class:`~.view.RunView` shows (the MCAP scene at the first iteration's
        time, so that Foxglove shows it over the whole run)."""
        message = {"iteration": int(i), **{k: plain(v) for k, v in metrics.items()}}
        ns = iteration_time(i)
        self.mcap.write(SUMMARY_TOPIC, "ucr3.run.summary", schema_of(message, "ucr3.run.summary"), message, ns, i)
        rr = self.rerun
        rr.time(i)
        if view is not None:
            self._view(view)
        text = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in list(metrics.items())[:12])
        rr.text(f"{self.spec.run_id} done: {text}")

    def _view(self, view):
        rr = self.rerun
        t0 = iteration_time(0)
        if view.geometry is not None and view.pose is not None:
            rr.manipulator("world/robot", view.geometry, view.pose)
            if view.overlay is not None:
                rr.manipulator("world/calibrated", view.overlay, view.pose, platform_color=(30, 180, 90))
            self.mcap.write_protobuf(TF_TOPIC, foxglove.frame_transform(view.geometry, view.pose, t0), t0, 0)
        notes = [view.headline, f"**Robot**: {view.pose_title}." if view.pose_title else ""]
        if view.points is not None and view.values is not None:
            colors, lo, hi = colormap(view.values)
            rr.points("world/points", view.points, colors)
            rr.colorbar("legend", lo, hi, view.value_unit)
            notes.append(f"**Points**: {view.value_label}, coloured ({COLORMAP}): dark purple = {lo:.3g}, yellow = {hi:.3g}.")
        if view.predicted is not None:
            rr.points("world/predicted", view.predicted, np.tile([255, 255, 255], (len(view.predicted), 1)), radius_mm=1.2)
            notes.append(f"**White points**: {view.predicted_label}.")
        if view.frame is not None:
            axes, origin, name = view.frame
            away = np.linalg.norm(origin)
            triad = 60.0 * np.asarray(axes).T  # each axis as a row, 60 mm long
            rr.arrows(
                "world/frame",
                np.zeros((4, 3)),
                np.vstack([triad, 150.0 * np.asarray(origin) / away]),
                [[230, 60, 60], [60, 200, 60], [60, 100, 240], [240, 200, 40]],
                [f"{name} x", f"{name} y", f"{name} z", f"toward the {name}: {away / 1000:.2f} m"],
            )
            notes.append(f"**Arrows** at the base origin: the {name} frame's axes (red x, green y, blue z) and the way to its origin, {away:.0f} mm off.")
        if view.ellipsoids is not None:
            rr.ellipsoids("world/ellipsoids", *view.ellipsoid_axes())
        for name, bars in view.bars.items():
            rr.bars(name, bars, colors=part_colors() if tuple(bars.names) == tuple(PARAM_NAMES) else None)
        notes += [view.notes, "Lengths in the 3D view are in metres (Z up); the core computes in mm."]
        rr.document("notes", "\n\n".join(n for n in notes if n))
        self.mcap.write_protobuf(SCENE_TOPIC, foxglove.scene_update(view, t0), t0, 0)

    def finish(self, success=True):
        """Finish every sink (idempotent); files appear only when all succeeded."""
        if getattr(self, "_done", False):
            return
        self._done = True
        errors = []
        for s in self.sinks:
            try:
                s.finish(success=success)
            except Exception as exc:
                errors.append(exc)
        if errors and success:
            raise errors[0]


def part_of(name):
    """Where a parameter sits: base joints ``A``, platform ``a`` and ``L_m``, limbs ``r``, end effector ``L_OE``."""
    return {"A": "base", "a": "platform", "r": "limb"}.get(name[0], "end effector" if name == "L_OE" else "platform")


def part_colors():
    return [PART_COLORS[part_of(n)] for n in PARAM_NAMES]


def recording_name(spec):
    """``<campaign>: key=value, ...`` (the swept parameters and the command line's overrides) and the seed."""
    params = ", ".join(f"{k}={v}" for k, v in spec.shown_params.items())
    return f"{spec.campaign}: {params + ', ' if params else ''}seed={spec.seed}"


def write_run_logs(run_dir, spec, output, code_version, kind):
    """Write ``run.mcap`` and ``run.rrd`` from a finished run's output (the runner
    logs while the run computes; this replays a history, for benchmarks)."""
    scene = output.scene or {}
    with RunLogger(run_dir, spec, code_version, kind) as log:
        log.scene(scene.get("geometry"), scene.get("poses"))
        for record in output.history:
            log.record(record)
        last = int(output.history[-1]["iteration"]) if output.history else 0
        log.summary(last, output.metrics, output.view)


def logs_complete(run_dir):
    """Both logs present and readable: the MCAP summary reads back and ``rerun rrd verify`` passes."""
    run_dir = pathlib.Path(run_dir)
    return mcap_ok(run_dir / MCAP_NAME) and (run_dir / RRD_NAME).exists() and rrd_verify(run_dir / RRD_NAME)
