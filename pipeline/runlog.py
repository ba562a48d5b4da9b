"""Per-iteration run logs: one logger interface, two sinks (MCAP and rerun).

The core returns data (each study's ``history``, one record per iteration)
and hands each record to an optional ``callback`` as soon as it is made; the
runner passes a :class:`RunLogger`'s :meth:`~RunLogger.record`, which fans the
record out to its sinks while the run computes, so a run killed part-way
leaves temporary log files holding all but the last few iterations. Sinks are context managers with an idempotent ``finish()`` that
always runs (also when logging raises), write to a temporary file renamed into
place when whole, and flush every ``FLUSH_EVERY`` iterations.

Message time is simulated: iteration ``i`` is logged at
``T0_NS + i * STEP_NS`` and carries ``iteration`` as a field, so two runs of
one config give the same files: byte-identical MCAP, and recordings that
``rerun rrd compare`` finds equal. For the latter the rerun batcher never
flushes on its own clock (``ChunkBatcherConfig.NEVER``): chunks are cut only at
the sink's own flushes, every ``FLUSH_EVERY`` iterations, so they do not depend
on how fast the run went. (The ``.rrd`` bytes still differ: rerun gives every
chunk and row a fresh id.)
"""

import contextlib
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile

import numpy as np

from . import foxglove

#: Simulated clock: 2011-01-01T00:00:00Z (the paper's year), one second per iteration.
T0_NS = 1_293_840_000 * 1_000_000_000
STEP_NS = 1_000_000_000
FLUSH_EVERY = 8
MCAP_NAME = "run.mcap"
RRD_NAME = "run.rrd"

TOPICS = {"calibration": "/calibration/iteration", "tolerance": "/tolerance/batch", "sensitivity": "/sensitivity/chunk"}
SCENE_TOPIC = "/manipulator/scene"
TF_TOPIC = "/tf"
SUMMARY_TOPIC = "/run/summary"


def iteration_time(i):
    return T0_NS + int(i) * STEP_NS


def plain(value):
    """JSON-able form of a record value (arrays as lists, numpy scalars as Python)."""
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()] if value.ndim else plain(value.item())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if np.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    return value


def schema_of(record, title):
    """A JSON Schema for records shaped like ``record`` (after :func:`plain`)."""

    def of(v):
        if isinstance(v, bool):
            return {"type": "boolean"}
        if isinstance(v, int):
            return {"type": "integer"}
        if isinstance(v, float) or v is None:
            return {"type": ["number", "null"]}
        if isinstance(v, str):
            return {"type": "string"}
        if isinstance(v, list):
            return {"type": "array", "items": of(v[0]) if v else {}}
        if isinstance(v, dict):
            return {"type": "object", "properties": {k: of(x) for k, x in v.items()}}
        return {}

    props = {k: of(v) for k, v in record.items()}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object", "properties": props, "required": sorted(props)}


# --------------------------------------------------------------------------- sinks
class _FileSink:
    """A sink that writes to a temporary file beside ``path`` and renames it into
    place in :meth:`finish` (idempotent; on failure the temporary is removed)."""

    def _open_tmp(self, path):
        self.path = pathlib.Path(path)
        fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        self._count = 0
        self._done = False
        return fd

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.finish(success=exc_type is None)

    def end_iteration(self):
        self._count += 1
        if self._count % FLUSH_EVERY == 0:
            self._flush()

    def _flush(self):
        raise NotImplementedError

    def _close(self):
        raise NotImplementedError

    def finish(self, success=True):
        """Close the sink; rename the file into place when ``success`` (idempotent)."""
        if self._done:
            return
        self._done = True
        try:
            self._close()
        finally:
            if success:
                os.chmod(self._tmp, 0o644)
                os.replace(self._tmp, self.path)
            else:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self._tmp)


class McapSink(_FileSink):
    """JSON messages with JSON Schema in an MCAP file (zstd chunks, summary with
    statistics, metadata, the resolved config as an attachment)."""

    def __init__(self, path, metadata, config_json):
        from mcap.writer import CompressionType, Writer

        self._file = os.fdopen(self._open_tmp(path), "wb")
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="ucr3")
        self._writer.add_metadata("run", {k: str(v) for k, v in metadata.items()})
        self._writer.add_attachment(T0_NS, T0_NS, "config.json", "application/json", config_json.encode())
        self._channels = {}

    def channel(self, topic, schema_name, schema):
        if topic not in self._channels:
            sid = self._writer.register_schema(schema_name, "jsonschema", json.dumps(schema, sort_keys=True).encode())
            self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        return self._channels[topic]

    def write(self, topic, schema_name, schema, message, ns, sequence):
        ch = self.channel(topic, schema_name, schema)
        data = json.dumps(message, sort_keys=True, separators=(",", ":")).encode()
        self._writer.add_message(ch, log_time=ns, data=data, publish_time=ns, sequence=sequence)

    def _flush(self):
        self._writer.flush()

    def _close(self):
        try:
            self._writer.finish()
        finally:
            self._file.close()


class RerunSink(_FileSink):
    """One ``RecordingStream`` per run (never the global one), saved to an ``.rrd``."""

    def __init__(self, path, run_id, name, params, kind):
        import rerun as rr

        self.rr = rr
        os.close(self._open_tmp(path))
        self.rec = rr.RecordingStream("ucr3", recording_id=run_id, send_properties=False, batcher_config=rr.ChunkBatcherConfig.NEVER())
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.rec.save(self._tmp, default_blueprint=blueprint(kind))
        # name and start time in one chunk (send_recording_name and
        # send_recording_start_time_nanos make two, flushed in either order)
        self.rec.log("/__properties", rr.archetypes.RecordingInfo(start_time=T0_NS, name=name), static=True)
        if params:
            self.rec.send_property("parameters", rr.AnyValues(**{re.sub(r"\W", "_", k): v for k, v in params.items()}))
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def time(self, i):
        self.rec.set_time("iteration", sequence=int(i))

    def scalars(self, prefix, values):
        for k, v in values.items():
            if isinstance(v, (bool, np.bool_)) or v is None:
                continue
            if isinstance(v, (int, float, np.integer, np.floating)) and np.isfinite(v):
                self.rec.log(f"{prefix}/{k}", self.rr.Scalars([float(v)]))

    def bars(self, path, values):
        self.rec.log(path, self.rr.BarChart(np.asarray(values, dtype=float)))

    def text(self, message):
        self.rec.log("log", self.rr.TextLog(message))

    def manipulator(self, geometry, pose):
        rr = self.rr
        A, a, origin, E = foxglove.manipulator_points(geometry, pose)
        self.rec.log("world/base", rr.LineStrips3D([np.vstack([A, A[:1]])], colors=[[90, 90, 100]]), rr.Points3D(A, radii=4.0))
        self.rec.log("world/platform", rr.Transform3D(translation=origin, quaternion=rr.Quaternion(xyzw=foxglove.xyzw(pose[3:]))))
        pj = geometry.platform_joints
        self.rec.log("world/platform/joints", rr.Points3D(pj, radii=3.0, colors=[[40, 115, 215]]))
        self.rec.log("world/platform/triangle", rr.LineStrips3D([np.vstack([pj, pj[:1]])], colors=[[40, 115, 215]]))
        self.rec.log("world/limbs", rr.LineStrips3D([[A[i], a[i]] for i in range(3)], colors=[[240, 140, 25]]))
        self.rec.log("world/end_effector", rr.Points3D([E], radii=4.0, colors=[[215, 40, 40]]), rr.LineStrips3D([[origin, E]], colors=[[215, 40, 40]]))

    def _flush(self):
        self.rec.flush()

    def _close(self):
        try:
            self.rec.flush()
        finally:
            self.rec.disconnect()


def blueprint(kind):
    """The default viewer layout: the manipulator in 3D, the time series, the bar chart, the log."""
    import rerun.blueprint as rrb

    side = [rrb.TimeSeriesView(origin="metrics", name="metrics")]
    if kind == "calibration":
        side.append(rrb.TimeSeriesView(origin="parameters", name="parameter errors"))
    side.append(rrb.BarChartView(origin="sensitivity", name="sensitivity percentages"))
    side.append(rrb.TextLogView(origin="log", name="log"))
    return rrb.Blueprint(rrb.Horizontal(rrb.Spatial3DView(origin="world", name="manipulator"), rrb.Vertical(*side), column_shares=[3, 2]), collapse_panels=True)


# --------------------------------------------------------------------------- the logger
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
            self.rerun.scalars("parameters", dict(zip(_param_names(), np.asarray(record["dE"], dtype=float))))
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


def _param_names():
    from ucr3core import PARAM_NAMES

    return PARAM_NAMES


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


# --------------------------------------------------------------------------- reading back
def rerun_executable():
    """The ``rerun`` command that ships with the SDK (beside this Python), or on PATH."""
    here = pathlib.Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


def rerun_cli(*args, timeout=120):
    """Run the rerun CLI (analytics off); returns the CompletedProcess."""
    exe = rerun_executable()
    if not exe:
        raise RuntimeError("the 'rerun' command of rerun-sdk was not found (pip install rerun-sdk)")
    env = {**os.environ, "CI": "1"}  # the rerun CLI sends no analytics on CI
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=timeout, env=env)


def rrd_verify(path):
    r = rerun_cli("rrd", "verify", str(path))
    return r.returncode == 0


def rrd_compare(a, b, unordered=False):
    """``rerun rrd compare [--unordered] A B``: ``(equal, what rerun printed)``.
    ``unordered`` ignores the order of the chunks, for recordings written by
    other tools whose batcher cut them on a timer."""
    r = rerun_cli("rrd", "compare", *(["--unordered"] if unordered else []), str(a), str(b))
    return r.returncode == 0, (r.stdout + r.stderr).strip()


def read_mcap(path):
    """``(summary, metadata, {topic: [decoded JSON messages]}, attachments)`` with mcap's reader."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        messages = {}
        schemas = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            messages.setdefault(channel.topic, []).append(json.loads(message.data))
            schemas[channel.topic] = (schema.name, json.loads(schema.data))
    return summary, metadata, messages, attachments, schemas


def mcap_ok(path):
    try:
        from mcap.reader import make_reader

        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        return summary is not None and summary.statistics is not None and summary.statistics.message_count > 0
    except Exception:
        return False


def logs_complete(run_dir):
    """Both logs present and readable: the MCAP summary reads back and ``rerun rrd verify`` passes."""
    run_dir = pathlib.Path(run_dir)
    return mcap_ok(run_dir / MCAP_NAME) and (run_dir / RRD_NAME).exists() and rrd_verify(run_dir / RRD_NAME)


def read_rrd_scalars(path):
    """``{entity path: (iterations, values)}`` of the scalar series of an ``.rrd`` (``RrdReader``)."""
    import rerun.chunk as rc

    out = {}
    for chunk in rc.RrdReader(str(path)).store().stream():
        batch = chunk.to_record_batch().to_pydict()
        col = next((k for k in batch if k.endswith("Scalars:scalars")), None)
        if col is None or "iteration" not in batch:
            continue
        it, vals = out.setdefault(chunk.entity_path, ([], []))
        it.extend(batch["iteration"])
        vals.extend(v[0] if isinstance(v, list) else v for v in batch[col])
    return {k: (np.array(i), np.array(v)) for k, (i, v) in out.items()}
