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
from . import foxglove
from .mcap_sink import MCAP_NAME, McapSink, mcap_ok, schema_of
from .rerun_sink import RRD_NAME, RerunSink, rrd_verify
from .sink import iteration_time

TOPICS = {"calibration": "/calibration/iteration", "tolerance": "/tolerance/batch", "sensitivity": "/sensitivity/chunk"}
SCENE_TOPIC = "/manipulator/scene"
TF_TOPIC = "/tf"
SUMMARY_TOPIC = "/run/summary"


class RunLogger:
    """Fans per-iteration records out to the MCAP and rerun sinks of one run."""

    def __init__(self, run_dir, spec, code_version):
        run_dir = pathlib.Path(run_dir)
        self.spec = spec
        self.kind = spec.config.kind
        self.topic = TOPICS[self.kind]
        metadata = {"run_id": spec.run_id, "config_hash": spec.config_hash, "code_version": code_version, "campaign": spec.campaign, "kind": self.kind}
        config_json = json.dumps(spec.resolved(), sort_keys=True, indent=1, default=plain)
        self.sinks = []
        try:
            self.mcap = McapSink(run_dir / MCAP_NAME, metadata, config_json)
            self.sinks.append(self.mcap)
            self.rerun = RerunSink(run_dir / RRD_NAME, spec.run_id, recording_name(spec), spec.params_dict, self.kind)
            self.sinks.append(self.rerun)
        except BaseException:
            self.finish(success=False)
            raise
        self._schema = None
        self._done = False
        self._geometry = None
        self._poses = None
        self._last = 0

    def __enter__(self):
        return self

    def scene(self, geometry, poses):
        """The geometry and poses that the 3D views show, one pose per iteration in turn."""
        self._geometry, self._poses = geometry, (None if poses is None else np.asarray(poses))

    def record(self, record):
        """Log a history record as it is made (the core's ``callback``)."""
        i = int(record.get("iteration", self._last))
        self._last = i
        g = self._geometry
        if g is not None and self.kind == "calibration" and "dE" in record:
            g = g.replace(errors=np.asarray(record["dE"], dtype=float))  # the estimate of this step
        pose = self._poses[i % len(self._poses)] if self._poses is not None and len(self._poses) else None
        self.iteration(i, record, g, pose)

    def __exit__(self, exc_type, exc, tb):
        self.finish(success=exc_type is None)

    def iteration(self, i, record, geometry=None, pose=None):
        """Log one iteration record (and the manipulator at ``pose``)."""
        message = {"iteration": int(i), **{k: plain(v) for k, v in record.items() if k != "iteration"}}
        if self._schema is None:
            self._schema = schema_of(message, f"ucr3{self.topic.replace('/', '.')}")
        ns = iteration_time(i)
        self.mcap.write(self.topic, self._schema["title"], self._schema, message, ns, i)
        self.rerun.time(i)
        scalars = {k: v for k, v in message.items() if k != "iteration" and not isinstance(v, (list, dict, str))}
        self.rerun.scalars("metrics", scalars)
        if "dE" in record:  # calibration: each parameter's error estimate
            self.rerun.scalars("parameters", dict(zip(PARAM_NAMES, np.asarray(record["dE"], dtype=float))))
        if "percentages" in record:
            self.rerun.bars("sensitivity/percentages", record["percentages"])
        if geometry is not None and pose is not None:
            self.mcap.write(SCENE_TOPIC, "foxglove.SceneUpdate", foxglove.SCENE_UPDATE, foxglove.scene_update(geometry, pose, ns), ns, i)
            self.mcap.write(TF_TOPIC, "foxglove.FrameTransform", foxglove.FRAME_TRANSFORM, foxglove.frame_transform(geometry, pose, ns), ns, i)
            self.rerun.manipulator(geometry, pose)
        for s in self.sinks:
            s.end_iteration()

    def summary(self, i, metrics, percentages=None):
        """The final metrics, at the time of the last iteration."""
        message = {"iteration": int(i), **{k: plain(v) for k, v in metrics.items()}}
        ns = iteration_time(i)
        self.mcap.write(SUMMARY_TOPIC, "ucr3.run.summary", schema_of(message, "ucr3.run.summary"), message, ns, i)
        self.rerun.time(i)
        if percentages is not None:
            self.rerun.bars("sensitivity/percentages", percentages)
        text = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in list(metrics.items())[:12])
        self.rerun.text(f"{self.spec.run_id} done: {text}")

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


def recording_name(spec):
    """``<campaign>: key=value, ...`` (the swept parameters) and the seed."""
    params = ", ".join(f"{k}={v}" for k, v in spec.params)
    return f"{spec.campaign}: {params + ', ' if params else ''}seed={spec.seed}"


def write_run_logs(run_dir, spec, output, code_version):
    """Write ``run.mcap`` and ``run.rrd`` from a finished run's output (the runner
    logs while the run computes; this replays a history, for benchmarks)."""
    scene = output.scene or {}
    with RunLogger(run_dir, spec, code_version) as log:
        log.scene(scene.get("geometry"), scene.get("poses"))
        for record in output.history:
            log.record(record)
        last = int(output.history[-1]["iteration"]) if output.history else 0
        log.summary(last, output.metrics, output.arrays.get("percentages"))


def logs_complete(run_dir):
    """Both logs present and readable: the MCAP summary reads back and ``rerun rrd verify`` passes."""
    run_dir = pathlib.Path(run_dir)
    return mcap_ok(run_dir / MCAP_NAME) and (run_dir / RRD_NAME).exists() and rrd_verify(run_dir / RRD_NAME)
