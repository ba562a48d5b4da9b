"""What a user sees of a campaign: comparisons that never pool a swept key, the
recording of each run kind (blueprint, labelled bars, identifiable estimate,
metres), Foxglove-native MCAP, and live streaming to a viewer."""

import contextlib
import json
import os
import signal
import socket
import subprocess
import textwrap
import time

import numpy as np
import pandas as pd
import pytest
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from pipeline.cli import main
from pipeline.config import load_campaign
from pipeline.execution.runner import run_campaign
from pipeline.kinds import get as kind_of
from pipeline.tracking.logger import SCENE_TOPIC, TF_TOPIC
from pipeline.tracking.mcap_sink import read_mcap
from pipeline.tracking.rerun_merge import RUN_COLORS
from pipeline.tracking.rrd import blueprint_views, read_rrd_column, read_rrd_scalars, rerun_cli, rerun_executable, views_without_data
from pipeline.views.compare import compare, recording_order
from tests.factory import CONFIGS, campaign
from ucr3core import PARAM_NAMES
from ucr3core.calibration.measurement import structural_null_space

SWEEP = """
    [experiment]
    name = "grid"
    kind = "tolerance"
    [workspace]
    n_poses = 12
    [tolerance]
    n_samples = 40
    batch_size = 20
    sobol_samples = 0
    [sweep]
    grid = { "tolerances.scale" = [0.5, 2.0], "geometry.eta" = [1.2, 1.6] }
    seeds = [0, 1]
    """


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("grid")
    cfg = tmp / "grid.toml"
    cfg.write_text(textwrap.dedent(SWEEP))
    assert run_campaign(cfg, logs_root=tmp / "logs", progress=False).ok
    return tmp / "logs"


@pytest.fixture(scope="module")
def by_eta(grid):
    """The comparison of the grid by eta (its tables, figures and recording), made once."""
    return compare(grid, campaign="grid", by="geometry.eta")


def test_a_comparison_never_pools_a_swept_key(grid, by_eta):
    result = by_eta
    runs = pd.read_csv(result.folder / "runs.csv")
    assert result.folder == grid / "grid" / "compare" / "by_geometry.eta" and len(runs) == 8
    for png, values in result.plotted.items():
        on_disk = pd.read_csv(result.folder / png.replace(".png", ".csv"))
        assert len(on_disk) == len(values) and set(on_disk.columns) >= {
            "param_geometry.eta",
            "param_tolerances.scale",
            "series",
            "mean",
            "sd",
            "min",
            "max",
            "n_seeds",
            "unit",
        }
        for _, row in on_disk.iterrows():  # each value is the mean over the seeds of its own (x, other keys) group
            group = runs[(runs["param_geometry.eta"] == row["param_geometry.eta"]) & (runs["param_tolerances.scale"] == row["param_tolerances.scale"])]
            scale = 100.0 if row["unit"] == "%" else 1.0
            values_ = group[row["series"]] * scale
            assert len(group) == row["n_seeds"] == 2 and group["seed"].tolist() == [0, 1]
            assert row["mean"] == pytest.approx(values_.mean(), rel=1e-7) and row["min"] == pytest.approx(values_.min(), rel=1e-7)
            assert row["max"] == pytest.approx(values_.max(), rel=1e-7) and row["sd"] == pytest.approx(values_.std(), rel=1e-7)
        assert not on_disk.duplicated(["param_geometry.eta", "param_tolerances.scale", "series"]).any()
    p95 = pd.read_csv(result.folder / "tolerance_position_p95.csv")
    assert len(p95) == 4 and (p95["unit"] == "mm").all()
    assert (result.folder / "tolerance_p_no_assembly.csv").exists() and set(pd.read_csv(result.folder / "tolerance_p_no_assembly.csv")["unit"]) == {"%"}
    other = compare(grid, campaign="grid", by="tolerances.scale", metric="orientation_p95")
    assert other.folder.name == "by_tolerances.scale_orientation_p95" and (result.folder / "runs.csv").exists()


def test_an_unknown_metric_lists_the_available_ones(grid, capsys):
    assert main(["compare", "--campaign", "grid", "--by", "geometry.eta", "--metric", "p95", "--logs", str(grid)]) == 2
    err = capsys.readouterr().err
    assert "'--metric' option must be one of the metrics" in err and "'position_p95'" in err and "got 'p95'" in err


def test_the_comparison_recording_overlays_runs_labelled_by_their_values(by_eta):
    result = by_eta
    rrd = result.folder / "runs.rrd"
    views = blueprint_views(rrd)
    assert views_without_data(rrd) == []
    assert views["position p95 / mm, band: 95 % interval"] == views["position rms / mm, band: 95 % interval"] == "TimeSeries"
    assert views["does not assemble / %"] == views["position p99 / mm"] == "TimeSeries"  # no interval recorded: no band named
    labels = {n for n, c in views.items() if c == "3D"}
    assert len(labels) == 8 and "eta=1.2, scale=0.5, seed=0" in labels
    names = read_rrd_column(rrd, "/runs/0_eta_1.2__scale_0.5__seed_0/history/position_p95", "SeriesLines:names")
    assert names[-1][1] == ["eta=1.2, scale=0.5, seed=0"]
    # the runs in the order of their values (eta, then scale, then seed), numbered so that the viewer keeps it
    assert sorted(p.split("/")[2] for p in read_rrd_scalars(rrd) if p.endswith("/history/position_p95")) == [
        f"{k}_eta_{eta}__scale_{scale}__seed_{seed}" for k, (eta, scale, seed) in enumerate((e, c, s) for e in (1.2, 1.6) for c in (0.5, 2.0) for s in (0, 1))
    ]
    series = read_rrd_scalars(rrd)
    assert sum(p.endswith("/history/position_p95") for p in series) == 8
    # each run's 95 % interval of p95 beside its line, in its colour, below and above its estimate
    run = "/runs/0_eta_1.2__scale_0.5__seed_0"
    colour = read_rrd_column(rrd, f"{run}/history/position_p95", "SeriesLines:colors")[-1][1]
    for bound in ("upper", "lower"):
        assert read_rrd_column(rrd, f"{run}/derived/position_p95/{bound}", "SeriesLines:colors")[-1][1] == colour
        assert read_rrd_column(rrd, f"{run}/derived/position_p95/{bound}", "SeriesLines:names")[-1][1] == ["eta=1.2, scale=0.5, seed=0"]
    lo, est, hi = (series[f"{run}/{p}"][1] for p in ("derived/position_p95/lower", "history/position_p95", "derived/position_p95/upper"))
    assert len(lo) == len(est) == len(hi) and np.all(lo < est) and np.all(est < hi)


def test_the_comparison_recording_sorts_swept_values_as_numbers_one_colour_each():
    """eta 1.0, 1.2, 1.36, 1.6, 2.0 in that order (as text 1.36 would come before 1.6 and 2.0 after
    1.0 only by luck), within each kind; one eta one colour in the tolerance and the sensitivity views."""
    etas = [1.6, 1.0, 2.0, 1.36, 1.2]
    table = pd.DataFrame(
        [{"run_id": f"{kind[0]}{k}", "kind": kind, "param_geometry.eta": eta, "seed": 0} for kind in ("tolerance", "sensitivity") for k, eta in enumerate(etas)]
    )
    values = {row["run_id"]: f"eta={row['param_geometry.eta']}" for _, row in table.iterrows()}
    order, colors = recording_order(table, values)
    eta = dict(zip(table["run_id"], table["param_geometry.eta"]))
    assert [eta[r] for r in order] == sorted(etas) * 2 and [r[0] for r in order] == ["s"] * 5 + ["t"] * 5
    for k in range(5):
        assert colors[f"s{k}"] == colors[f"t{k}"]
    assert len({colors[f"t{k}"] for k in range(5)}) == 5
    assert [colors[r] for r in order[:5]] == [RUN_COLORS[k] for k in range(5)]  # the colours in the order of the values


@pytest.fixture(scope="module")
def kinds(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("kinds")
    return {kind: campaign(tmp, kind)[1][-1] for kind in CONFIGS}


EXPECTED_VIEWS = {
    "tolerance": {
        "running RMS position error / mm": "TimeSeries",
        "position error percentiles / mm": "TimeSeries",
        "orientation error percentiles / deg": "TimeSeries",
        "does not assemble / % of (robot, pose) pairs": "TimeSeries",
        "importance: share of the position error variance / %": "BarChart",
        "importance: the bars by number": "TextDocument",
    },
    "calibration": {
        "log10 of the residual norm / mm (eq. 28 scaling)": "TimeSeries",
        "log10 of the held-out RMS position error / mm": "TimeSeries",
        "final errors (true - estimate), identifiable part / mm": "BarChart",
        "final_errors: the bars by number": "TextDocument",
    },
    "sensitivity": {
        "sensitivity percentages (eq. 21) / %, running per chunk": "BarChart",
        "percentages: the bars by number": "TextDocument",
        "sensitivity percentages per chunk / %": "TimeSeries",
    },
}
BARS = {"tolerance": "importance", "calibration": "final_errors", "sensitivity": "percentages"}


@pytest.mark.parametrize("kind", sorted(CONFIGS))
def test_each_kind_opens_on_its_named_views_with_labelled_bars_in_metres(kinds, kind):
    _spec, run_dir = kinds[kind]
    rrd = run_dir / "run.rrd"
    views = blueprint_views(rrd)
    assert EXPECTED_VIEWS[kind].items() <= views.items()
    assert sum(c == "3D" for c in views.values()) == 1 and views["notes and colour legend"] == "TextDocument" and views["colour scale of the points"] == "2D"
    # the bar chart carries the 23 parameter names, one bar each, and its table names bar k as the k-th parameter
    for name in PARAM_NAMES:
        assert read_rrd_column(rrd, f"/bars/{BARS[kind]}/{name}", "BarChart:values"), name
    table = read_rrd_column(rrd, f"/tables/{BARS[kind]}", "TextDocument:text")[-1][1][0]
    rows = [line.split("|")[1:4] for line in table.splitlines() if line.startswith("| ") and line.split("|")[1].strip().isdigit()]
    assert [int(k) for k, _, _ in rows] == list(range(23)) and [n.strip().removesuffix(" †") for _, n, _ in rows] == list(PARAM_NAMES)
    final = {n: read_rrd_column(rrd, f"/bars/{BARS[kind]}/{n}", "BarChart:values")[-1][1] for n in PARAM_NAMES}
    for _, n, v in rows:  # the table's value is the bar's (4 significant digits)
        assert float(v) == pytest.approx(final[n.strip().removesuffix(" †")][0]["buffer"][0], rel=1e-3, abs=1e-12)
    marked = {n.strip().removesuffix(" †") for _, n, _ in rows if n.strip().endswith("†")}
    if kind == "calibration":  # the parameters of the two unidentifiable combinations, each named
        N = structural_null_space()
        in_null = {n for n, row in zip(PARAM_NAMES, N) if np.abs(row).max() > 1e-12}
        assert marked == in_null == {"L_OE", "L_m", *(f"a{i}_{c}" for i in (1, 2, 3) for c in "xyz")} - {"a1_x"}  # a1 sits on the y axis
        assert "† no finite standard error: it lies in a combination these poses cannot identify" in table
    else:
        assert not marked
    # 3D in metres: the points are the poses' end-effector positions / 1000
    arrays = np.load(run_dir / "arrays.npz")
    positions = (arrays["measured"] if kind == "calibration" else arrays["poses"])[:, :3]
    points = np.array(read_rrd_column(rrd, "/world/points", "Points3D:positions")[-1][1])
    np.testing.assert_allclose(points, positions / 1000, rtol=1e-6)
    assert 0.1 < np.median(points[:, 2]) < 1.0  # hundreds of mm above the base, in m
    scene = next(n for n, c in views.items() if c == "3D")
    assert "(scene in m)" in scene and (" / %" if kind == "sensitivity" else " / mm") in scene  # the scene's unit and the colour's, each named
    # a colour scale: the gradient, and its ends labelled with the values and the unit
    assert read_rrd_column(rrd, "/legend/gradient", "Image:buffer")
    ticks = read_rrd_column(rrd, "/legend/ticks", "Points2D:labels")[-1][1]
    unit = "%" if kind == "sensitivity" else "mm"
    lo, mid, hi = (float(t.split()[0]) for t in ticks)
    assert all(t.endswith(f" {unit}") for t in ticks) and lo < mid < hi
    if kind == "tolerance":
        p95 = arrays["position_p95"]
        assert (lo, hi) == (float(f"{p95.min():.3g}"), float(f"{p95.max():.3g}"))
    # the robot drawn once, at one meaningful pose (static), not per iteration
    limbs = read_rrd_column(rrd, "/world/robot/limbs", "LineStrips3D:strips")
    assert len(limbs) == 1 and limbs[0][0] is None


@pytest.mark.parametrize("kind", sorted(CONFIGS))
def test_every_view_of_each_kinds_recording_has_data(kinds, kind, tmp_path):
    """No view of a recording is "No data available" in the viewer; and the check sees one that is."""
    import rerun as rr
    import rerun.blueprint as rrb

    _spec, run_dir = kinds[kind]
    assert views_without_data(run_dir / "run.rrd") == []
    planted = tmp_path / "planted.rrd"
    rec = rr.RecordingStream("ucr3", recording_id="planted")
    rec.save(
        str(planted), default_blueprint=rrb.Blueprint(rrb.Vertical(rrb.TimeSeriesView(name="full", origin="a"), rrb.BarChartView(name="empty", origin="b")))
    )
    rec.log("a/x", rr.Scalars([1.0]))
    rec.flush()
    rec.disconnect()
    assert views_without_data(planted) == ["empty"]


def test_the_calibration_converges_on_a_log10_axis(kinds):
    """The errors fall by decades: the recording's convergence series are their log10, point for
    point the history's (a linear axis would show zero after the first iteration)."""
    _spec, run_dir = kinds["calibration"]
    series = read_rrd_scalars(run_dir / "run.rrd")
    history = json.loads((run_dir / "history.json").read_text())
    for field in ("residual_norm", "position_rms", "validation_rms_position"):
        values = [h[field] for h in history]
        its, logged = series[f"/convergence/{field}"]
        assert list(its) == [h["iteration"] for h in history if h[field] > 0]
        np.testing.assert_allclose(logged, np.log10([v for v in values if v > 0]), rtol=1e-6)
    residual = [h["residual_norm"] for h in history]
    assert residual[0] / residual[-1] > 30  # one and a half decades or more: the reason for the log axis


def test_the_calibration_estimate_is_logged_off_the_null_combinations(kinds):
    _spec, run_dir = kinds["calibration"]
    series = read_rrd_scalars(run_dir / "run.rrd")
    history = json.loads((run_dir / "history.json").read_text())
    E = np.stack([series[f"/estimate/{n}"][1] for n in PARAM_NAMES], axis=1)  # (iterations, 23)
    assert E.shape == (len(history), 23)
    N = structural_null_space()
    raw = np.array([h["dE"] for h in history])
    assert np.abs(raw @ N).max() > 1e-3  # the raw estimate does move along N (0.06 mm here): the projection is not vacuous
    np.testing.assert_allclose(E @ N, 0.0, atol=1e-5)  # float32 in the recording
    np.testing.assert_allclose(E, raw - (raw @ N) @ N.T, atol=1e-5 * max(1.0, np.abs(raw).max()))
    held_out = series["/history/validation_rms_position"][1]
    assert len(held_out) == len(history) and held_out[-1] < held_out[0]


@pytest.mark.parametrize("kind", ["tolerance", "calibration"])
def test_the_mcap_scene_is_foxglove_protobuf_in_metres_and_rerun_converts_it(kinds, kind, tmp_path):
    _spec, run_dir = kinds[kind]
    _summary, _meta, messages, _att, schemas = read_mcap(run_dir / "run.mcap")
    assert schemas[SCENE_TOPIC] == ("foxglove.SceneUpdate", "protobuf") and schemas[TF_TOPIC] == ("foxglove.FrameTransform", "protobuf")
    raw = _raw_messages(run_dir / "run.mcap")
    assert len(raw[SCENE_TOPIC]) == len(raw[TF_TOPIC]) == 1
    scene, tf = SceneUpdate.FromString(raw[SCENE_TOPIC][0]), FrameTransform.FromString(raw[TF_TOPIC][0])  # Foxglove's own classes
    assert scene.SerializeToString(deterministic=True) == raw[SCENE_TOPIC][0] and str(scene) == str(messages[SCENE_TOPIC][0])
    assert tf.parent_frame_id == "base" and tf.child_frame_id == "platform" and 0.15 < tf.translation.z < 0.5
    ids = {e.id for e in scene.entities}
    assert {"base", "platform", "limbs", "end_effector", "points"} <= ids
    assert ("ellipsoids" in ids) == (kind == "tolerance") and ("calibrated/platform" in ids) == (kind == "calibration")
    base = next(e for e in scene.entities if e.id == "base")
    radius = np.hypot(base.spheres[0].pose.position.x, base.spheres[0].pose.position.y)
    assert 0.05 < radius < 1.0  # the base radius, hundreds of mm, in metres
    assert isinstance(messages[kind_of(kind).topic][0], dict)  # the project's topics stay JSON
    out = tmp_path / "converted.rrd"
    r = rerun_cli("mcap", "convert", str(run_dir / "run.mcap"), "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert read_rrd_column(out, TF_TOPIC, "Transform3D:translation")
    assert read_rrd_column(out, SCENE_TOPIC, "foxglove.SceneUpdate:message")
    for topic in (TF_TOPIC, SCENE_TOPIC):
        assert not read_rrd_column(out, topic, "McapMessage:data"), topic
    stats = rerun_cli("rrd", "stats", str(out))
    assert stats.returncode == 0 and "Transform3D:translation" in stats.stdout


def _raw_messages(path):
    from mcap.reader import make_reader

    out = {}
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append(message.data)
    return out


def test_the_shipped_foxglove_layout_names_topics_and_fields_that_exist(kinds):
    from pathlib import Path

    layout = json.loads((Path(__file__).parents[1] / "docs" / "foxglove-layout.json").read_text())
    fields = {}
    for kind, (_spec, run_dir) in kinds.items():
        _s, _m, messages, _a, _sc = read_mcap(run_dir / "run.mcap")
        fields[kind_of(kind).topic] = set(messages[kind_of(kind).topic][0])
        fields[SCENE_TOPIC] = set()
    panels = layout["configById"]
    assert any(k.startswith("3D!") and SCENE_TOPIC in v["topics"] for k, v in panels.items())
    plotted = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    assert plotted
    for path in plotted:
        topic, field = path.rsplit(".", 1)
        assert field in fields[topic], path

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert set(leaves(layout["layout"])) == set(panels)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _saving_server(path):
    """``rerun --serve-grpc --save PATH`` on loopback: a headless viewer that writes what it
    receives to PATH as it comes. Its whole group is ended with SIGKILL when the test leaves,
    having read back from PATH what it needs: asked to exit with SIGINT, the server could take
    longer than two minutes on a loaded machine (seen twice in the suite beside 2 busy processes)."""
    port = _free_port()
    proc = subprocess.Popen(
        [rerun_executable(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port), "--save", str(path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={"CI": "1", "PATH": "/usr/bin:/bin"},
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300  # readiness, not a fixed wait: a loaded machine starts it slowly
        while True:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            if proc.poll() is not None:
                raise RuntimeError(f"rerun --serve-grpc exited with {proc.returncode} before it listened on port {port}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"rerun --serve-grpc did not listen on port {port} within 300 s")
            time.sleep(0.05)
        yield f"127.0.0.1:{port}"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _rows_received(path):
    """``({recording id: rows}, None)`` of the ``.rrd`` a server is still writing, or ``({}, why)``
    while it cannot be read (not there yet, a chunk half-written)."""
    import warnings

    import rerun.chunk as rc

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # no footer yet: rerun reads the file by a whole scan, and says so
            reader = rc.RrdReader(str(path))
            return {e.recording_id: sum(c.num_rows for c in reader.stream(store=e)) for e in reader.recordings()}, None
    except Exception as exc:  # noqa: BLE001 - whatever rerun raises on a partial file; named if the wait times out
        return {}, f"{type(exc).__name__}: {exc}"


def test_live_streams_every_row_and_leaves_the_files_unchanged(tmp_path):
    import rerun.chunk as rc

    cfg = tmp_path / "live.toml"
    cfg.write_text(textwrap.dedent(CONFIGS["tolerance"]))
    received = tmp_path / "received.rrd"
    specs = load_campaign(cfg).runs()
    with _saving_server(received) as addr:
        assert main(["run", str(cfg), "--live", addr, "--quiet", "--logs", str(tmp_path / "live")]) == 0
        in_files = {s.run_id: sum(c.num_rows for c in rc.RrdReader(str(tmp_path / "live" / s.campaign / s.run_id / "run.rrd")).store().stream()) for s in specs}
        assert min(in_files.values()) > 50
        deadline = time.monotonic() + 300  # readiness: every row of every run has reached the server's file
        while (got := _rows_received(received))[0] != in_files:
            assert time.monotonic() < deadline, f"the server's file holds {got[0]} rows ({got[1] or 'read whole'}), the runs' files {in_files}"
            time.sleep(0.1)
    assert run_campaign(cfg, logs_root=tmp_path / "files", progress=False).ok
    for spec in specs:
        live_dir, plain_dir = tmp_path / "live" / spec.campaign / spec.run_id, tmp_path / "files" / spec.campaign / spec.run_id
        assert (live_dir / "run.mcap").read_bytes() == (plain_dir / "run.mcap").read_bytes()
    assert main(["run", str(cfg), "--live", "not an address", "--logs", str(tmp_path / "bad")]) == 2


def test_the_foxglove_scene_draws_at_most_scene_points_spheres_with_the_worst_among_them():
    """A real-data calibration of 12,000 poses: 5,000 spheres (not one protobuf object per pose),
    evenly spaced, the point of the largest error among them, and the scene says how many of how many."""
    from pipeline.tracking import foxglove
    from pipeline.tracking.view import RunView

    rng = np.random.default_rng(0)
    points = rng.uniform(-100, 100, (12000, 3))
    values = rng.uniform(0, 1, 12000)
    values[7777] = 5.0  # the worst, off the even spacing
    scene = foxglove.scene_update(RunView(points=points, values=values), 0)
    entity = next(e for e in scene.entities if e.id == "points")
    assert len(entity.spheres) == foxglove.SCENE_POINTS
    drawn = np.array([[s.pose.position.x, s.pose.position.y, s.pose.position.z] for s in entity.spheres]) * 1000
    assert np.min(np.linalg.norm(drawn - points[7777], axis=1)) < 1e-9
    assert {(kv.key, kv.value) for kv in entity.metadata} == {("shown", f"{foxglove.SCENE_POINTS} of 12000 points")}
    small = foxglove.scene_update(RunView(points=points[:300], values=values[:300]), 0)
    assert len(next(e for e in small.entities if e.id == "points").spheres) == 300  # all of them


def test_live_on_a_complete_campaign_starts_no_viewer(tmp_path, capsys, monkeypatch):
    """`ucr3 run CONFIG --live` when every run is complete: nothing would stream, so it says so
    and spawns no viewer (one would outlive the command)."""
    from pipeline.tracking import live

    cfg = tmp_path / "live.toml"
    cfg.write_text(textwrap.dedent(CONFIGS["tolerance"]))
    logs = str(tmp_path / "logs")
    assert main(["run", str(cfg), "--quiet", "--logs", logs]) == 0
    spawned = []
    monkeypatch.setattr(live, "spawn_viewer", lambda *a, **k: spawned.append(1) or ("rerun+http://127.0.0.1:1/proxy", "spawned"))
    capsys.readouterr()
    assert main(["run", str(cfg), "--live", "--quiet", "--logs", logs]) == 0
    assert "live: nothing to run (all" in capsys.readouterr().out and spawned == []
