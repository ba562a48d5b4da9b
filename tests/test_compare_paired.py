"""Issue 21, part 4: ``ucr3 compare`` shows each point's interval and each design minus a
baseline with the interval of the paired difference, computed over the poses every design
reaches; its CSV carries both, and the paired interval is the one computed by hand from the
two runs' per-sample errors."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from pipeline.cli import main
from pipeline.execution.runner import run_campaign
from pipeline.tracking.rrd import rrd_complete
from pipeline.views import compare as compare_module
from pipeline.views.compare import compare

CAMPAIGN = """
[experiment]
name = "pair"
kind = "tolerance"
seed = 11

[workspace]
n_poses = 40

[tolerance]
n_samples = 96
batch_size = 48
sobol_samples = 0

[sweep]
grid = {{ "geometry.eta" = [1.3, 1.42, 2.2] }}
{sweep}
"""


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("pair")
    for name, sweep in (("pair", ""), ("indep", "common_random_numbers = false")):
        path = root / f"{name}.toml"
        path.write_text(CAMPAIGN.format(sweep=sweep).replace('name = "pair"', f'name = "{name}"'))
        assert run_campaign(path, logs_root=root / "logs", progress=False, n_jobs=2).ok
    return root / "logs"


def _by_hand(errors_a, ids_a, errors_b, ids_b, q=95, sample_groups=16, pose_groups=32):
    """The paired difference of the workspace p95 over the common poses and its 95 % interval,
    from the kept (sample, pose) errors, without the package's jackknife."""
    common = np.intersect1d(ids_a, ids_b)
    ea, eb = errors_a[:, np.isin(ids_a, common)], errors_b[:, np.isin(ids_b, common)]
    ids = ids_a[np.isin(ids_a, common)]
    assert np.array_equal(ids, ids_b[np.isin(ids_b, common)])

    def p(e):
        v = e[np.isfinite(e)]
        return np.percentile(v, q)

    d0 = p(ea) - p(eb)
    parts = []
    sample_group = np.arange(len(ea)) % sample_groups
    by_samples = [p(ea[sample_group != g]) - p(eb[sample_group != g]) for g in range(sample_groups)]
    by_poses = [p(ea[:, ids % pose_groups != h]) - p(eb[:, ids % pose_groups != h]) for h in np.unique(ids % pose_groups)]
    for rows in (np.array(by_samples), np.array(by_poses)):
        g = len(rows)
        parts.append(((g - 1) / g * np.sum((rows - rows.mean()) ** 2), g - 1))
    var = sum(v for v, _ in parts)
    df = var**2 / sum(v**2 / k for v, k in parts)
    half = sps.t.ppf(0.975, df) * np.sqrt(var)
    return d0, d0 - half, d0 + half, len(common)


def test_the_paired_interval_is_the_one_computed_by_hand(logs):
    result = compare(logs, campaign="pair", by="geometry.eta", baseline="1.3")
    csv = pd.read_csv(result.folder / "tolerance_position_p95.csv").set_index("param_geometry.eta")
    assert result.baseline == 1.3 and (csv["paired"]).all() and (csv["over"] == "common poses").all()
    table = result.table.set_index("param_geometry.eta")
    arrays = {}
    for eta in (1.3, 1.42, 2.2):
        with np.load(logs / "pair" / table.loc[eta, "run_id"] / "arrays.npz") as f:
            arrays[eta] = (f["position_errors"].astype(float), f["pose_index"])
    common = np.intersect1d(np.intersect1d(arrays[1.3][1], arrays[1.42][1]), arrays[2.2][1])  # every design's
    for eta in (1.42, 2.2):
        ea, ia = arrays[eta]
        eb, ib = arrays[1.3]
        keep_a, keep_b = np.isin(ia, common), np.isin(ib, common)
        d, lo, hi, n = _by_hand(ea[:, keep_a], ia[keep_a], eb[:, keep_b], ib[keep_b])
        row = csv.loc[eta]
        assert row["n_common_poses"] == n == len(common) and row["n_poses_lost"] == len(ia) - n
        np.testing.assert_allclose([row["diff"], row["diff_ci_low"], row["diff_ci_high"]], [d, lo, hi], rtol=1e-9)
        assert row["distinguishable"] == (not lo <= 0 <= hi)
        # each point carries its run's own interval
        np.testing.assert_allclose([row["ci_low"], row["ci_high"]], table.loc[eta, ["position_p95_ci_low", "position_p95_ci_high"]].to_numpy(float), rtol=1e-9)
    assert csv.loc[1.3, "diff"] == 0 and csv.loc[1.3, "diff_ci_low"] == csv.loc[1.3, "diff_ci_high"] == 0


def test_shared_streams_narrow_the_difference_and_the_figure_says_how_it_was_paired(logs):
    paired = pd.read_csv(compare(logs, campaign="pair", by="geometry.eta").folder / "tolerance_position_p95.csv").set_index("param_geometry.eta")
    indep = pd.read_csv(compare(logs, campaign="indep", by="geometry.eta").folder / "tolerance_position_p95.csv").set_index("param_geometry.eta")
    assert not indep["paired"].any() and (indep["over"] == "own poses").all()  # independent candidates: no common poses to pair
    width = lambda f, eta: f.loc[eta, "diff_ci_high"] - f.loc[eta, "diff_ci_low"]  # noqa: E731
    assert width(paired, 1.42) < 0.6 * width(indep, 1.42)


def test_the_command_prints_each_difference_with_its_interval(logs, capsys):
    assert main(["compare", "--campaign", "pair", "--by", "geometry.eta", "--baseline", "1.42", "--logs", str(logs)]) == 0
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if s.startswith("tolerance_position_p95: minus geometry.eta=1.42"))
    csv = pd.read_csv(logs / "pair" / "compare" / "by_geometry.eta_baseline_1.42" / "tolerance_position_p95.csv").set_index("param_geometry.eta")
    for eta in (1.3, 2.2):
        r = csv.loc[eta]
        assert f"{eta}: {r['diff']:+.3g} [{r['diff_ci_low']:+.3g}, {r['diff_ci_high']:+.3g}]{'*' if r['distinguishable'] else ''}" in line
    assert "position_p95 [mm] (95 % interval)" in out  # the table's numbers carry their intervals


def test_a_baseline_that_is_not_a_value_is_refused(logs, capsys):
    assert main(["compare", "--campaign", "pair", "--by", "geometry.eta", "--baseline", "3", "--logs", str(logs)]) == 2
    err = capsys.readouterr().err
    assert "'--baseline' option must be one of the values of geometry.eta ['1.3', '1.42', '2.2']; got '3'" in err
    assert not (logs / "pair" / "compare" / "by_geometry.eta_baseline_3").exists()  # checked before anything is written


def test_the_figure_titles_say_what_each_panel_shows(logs, monkeypatch):
    """The top panels show each design over its own poses: the figure's title says what the band
    is; the caption under the differences says over which poses they are taken and how paired."""
    from pipeline.views import figures

    drawn = {}
    real = figures.panel_chart

    def recording(path, *args, **options):  # draws as before, and keeps what each figure was given
        drawn[path.name] = (args, options)
        return real(path, *args, **options)

    monkeypatch.setattr(figures, "panel_chart", recording)
    monkeypatch.setattr(compare_module, "helper", lambda: ThreadPoolExecutor(max_workers=1))  # every figure drawn here, where it is recorded
    compare(logs, campaign="pair", by="geometry.eta")
    (_, _, _, title), options = drawn["tolerance_position_p95.png"]
    assert title == "position_p95 against geometry.eta (tolerance; band: 95 % interval)", title
    caption = options["differences"][2]
    assert caption.startswith("each design minus geometry.eta=1.3 over the ") and "poses every design reaches" in caption, caption
    assert "paired: shared random streams" in caption


def test_the_command_makes_what_the_function_makes_and_ends_with_its_output(logs, tmp_path):
    """``python -m pipeline compare`` as a user runs it: the recording and some figures are made
    in a forked helper process and the process ends at once after its output (cli.entry); its
    figures and tables are byte for byte those of compare() made in this process alone, and an
    error still exits 2 with its message."""
    import subprocess
    import sys

    here = compare(logs, campaign="pair", by="geometry.eta", out=tmp_path / "here")
    cmd = [sys.executable, "-m", "pipeline", "compare", "--campaign", "pair", "--by", "geometry.eta", "--logs", str(logs)]
    done = subprocess.run([*cmd, "--out", str(tmp_path / "there")], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout.rstrip().endswith(str(tmp_path / "there" / here.files[-1].name))  # the whole output, flushed
    for f in here.files:
        if f.suffix in (".png", ".csv"):
            assert (tmp_path / "there" / f.name).read_bytes() == f.read_bytes(), f.name
    assert rrd_complete(tmp_path / "there" / "runs.rrd", "compare-there")
    bad = subprocess.run([*cmd, "--baseline", "9.9", "--out", str(tmp_path / "bad")], capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "'--baseline' option must be one of the values" in bad.stderr


def test_figures_are_made_heaviest_first_by_the_helper_and_here():
    """The drawer hands out the heaviest waiting figure (its panels), the first given among
    equals, so that the last figure to begin is a light one and neither process waits long for
    the other. Here a thread stands in for the helper process; it is given work only after
    ``after`` (the merge it does first)."""
    import threading
    from concurrent.futures import Future

    from pipeline.views.drawer import Drawer

    figures = [("a", 1), ("b", 6), ("c", 2), ("d", 6), ("e", 2)]
    made = []
    drawer = Drawer()  # no helper: every figure here, at finish
    for name, weight in figures:
        drawer(lambda name=name: made.append(name), weight=weight)
    assert made == []
    drawer.finish()
    assert made == list("bdcea")

    helper_made, gate, begun, release = [], Future(), threading.Event(), threading.Event()
    with ThreadPoolExecutor(max_workers=1) as pool:
        drawer = Drawer(pool, after=gate)
        for name, weight in figures:
            drawer(lambda name=name: (helper_made.append(name), begun.set(), release.wait(60)), weight=weight)
        assert helper_made == []  # busy merging until the gate opens
        gate.set_result(None)
        assert begun.wait(60)
        assert helper_made == ["b"]  # the helper began the heaviest
        release.set()
        drawer.finish()
    assert sorted(helper_made) == list("abcde")


def test_each_caption_names_only_figures_and_panels_that_exist(logs, monkeypatch):
    """A comparison figure's caption states only what is drawn (issue 42: the design trade-off's
    caption pointed to paired differences that design_cost.png does not draw): the trade-off names
    another figure's paired comparison only when that figure has its row of differences, and a
    differences caption belongs to a figure that draws that row."""
    import re

    from pipeline.views import figures

    panels, tradeoffs = {}, {}
    real_panels, real_tradeoff = figures.panel_chart, figures.tradeoff_chart

    def panel_chart(path, *args, **options):
        panels[path.name] = options.get("differences")
        return real_panels(path, *args, **options)

    def tradeoff_chart(path, *args, **options):
        tradeoffs[path.name] = options.get("caption") or ""
        return real_tradeoff(path, *args, **options)

    monkeypatch.setattr(figures, "panel_chart", panel_chart)
    monkeypatch.setattr(figures, "tradeoff_chart", tradeoff_chart)
    monkeypatch.setattr(compare_module, "helper", lambda: ThreadPoolExecutor(max_workers=1))
    compare(logs, campaign="pair", by="geometry.eta", out=logs.parent / "captions", force=True)
    compare(logs, campaign="pair", by="geometry.eta", metric="volume", out=logs.parent / "captions_volume", force=True)
    assert tradeoffs and panels
    for name, caption in tradeoffs.items():
        for named in re.findall(r"(\w+\.png) compares them paired", caption):
            assert named in panels and panels[named] is not None, (name, caption)
    for name, below in panels.items():
        if below is not None:
            diff_panels, _label, caption = below
            assert caption.startswith("each design minus") and any(lines for _, lines in diff_panels), name
    assert "tolerance_position_p95.png compares them paired" in tradeoffs["tolerance_tradeoff.png"]

    # a main metric drawn without differences (a count, no interval): the trade-off points to no figure
    tradeoffs.clear()
    panels.clear()
    compare(logs, campaign="pair", by="geometry.eta", metric="n_failed", out=logs.parent / "captions_count", force=True)
    assert panels["tolerance_n_failed.png"] is None and "compares them paired" not in tradeoffs["tolerance_tradeoff.png"]
