"""``ucr3 workspace`` (issue 42, part 3): what a geometry reaches, what its ``[workspace]`` keeps,
and a ``[workspace]`` that keeps a stated fraction, measured; a ``[workspace]`` that reaches
nothing is refused with that suggestion."""

import pathlib
import re

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign

SWEEP = str(pathlib.Path(__file__).resolve().parents[1] / "experiments" / "tolerance_sweep.toml")

#: A user's own robot (R_m 80, eta 1.25, L_O'E 150, stroke 300-500) whose first guess of the
#: workspace reaches nothing.
MINE = """
[experiment]
name = "mine"
kind = "tolerance"

[geometry]
platform_radius = 80.0
eta = 1.25
end_effector_length = 150.0

[workspace]
stroke = [300.0, 500.0]
z_range = [200.0, 280.0]
n_poses = 32

[tolerance]
n_samples = 16
"""


def _fragment(out: str) -> dict:
    z0, z1 = (float(v) for v in re.search(r"z_range = \[([\d.]+), ([\d.]+)\]", out.split("that keeps at least")[1]).groups())
    tilt = float(re.search(r"max_tilt = ([\d.]+)", out.split("that keeps at least")[1]).group(1))
    return {"z_range": [z0, z1], "max_tilt": tilt}


def test_the_paper_robot_its_workspace_and_a_better_one(tmp_path, capsys):
    from ucr3core import Geometry, Workspace

    assert main(["workspace", SWEEP, "--fraction", "0.5", "--logs", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "reachable: z_E" in out and "its [workspace] (z_range = [300, 400], max_tilt = 85) keeps 11." in out
    box = _fragment(out)
    s = Workspace(z_range=tuple(box["z_range"]), max_tilt=box["max_tilt"], stroke=(250.0, 400.0)).sample(Geometry.paper(1.36), 4000, rng=5, method="random")
    kept = len(s) / s.n_candidates
    assert kept >= 0.5 - 3 * np.sqrt(0.25 / s.n_candidates)  # an independent measurement: at least the stated share, to its sampling error
    png = tmp_path / "workspace" / "tolerance_sweep.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_workspace_that_reaches_nothing_is_refused_with_a_suggestion_that_reaches(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text(MINE)
    with pytest.raises(ConfigError, match=r"0 of 65536 candidates were reachable; for this geometry and stroke ucr3 workspace suggests \[workspace\] z_range"):
        load_campaign(path)
    assert main(["run", str(path), "--logs", str(tmp_path / "logs")]) == 2
    capsys.readouterr()
    assert main(["workspace", str(path), "--fraction", "0.6", "--logs", str(tmp_path / "logs")]) == 0
    out = capsys.readouterr().out
    assert "keeps 0.0%" in out  # its own [workspace]
    box = _fragment(out)
    fixed = load_campaign(path, [f"workspace.z_range=[{box['z_range'][0]}, {box['z_range'][1]}]", f"workspace.max_tilt={box['max_tilt']}"])
    spec = fixed.runs()[0]
    from pipeline.kinds.build import build_geometry, build_workspace

    s = build_workspace(spec.config.workspace).sample(build_geometry(spec.config.geometry), 4000, rng=9, method="random")
    assert len(s) / s.n_candidates >= 0.6 - 3 * np.sqrt(0.24 / s.n_candidates)


def test_a_geometry_file_and_bad_arguments(tmp_path, capsys):
    import json

    from ucr3core import Geometry

    geometry = tmp_path / "robot.json"
    geometry.write_text(json.dumps(Geometry.paper(1.5).to_dict()))
    assert main(["workspace", "--geometry", str(geometry), "--fraction", "0.4", "--logs", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "eta 1.5" in out and "(a geometry file)" in out and (tmp_path / "workspace" / "robot.png").is_file()
    assert main(["workspace", "--fraction", "0.9", SWEEP, "--logs", str(tmp_path)]) == 2
    assert "'--fraction' option must be in (0, 0.785)" in capsys.readouterr().err
    assert main(["workspace", "--logs", str(tmp_path)]) == 2
    assert "give an experiment file, or --geometry FILE" in capsys.readouterr().err
    (tmp_path / "taken.png").write_text("mine")
    assert main(["workspace", SWEEP, "--out", str(tmp_path / "taken.png"), "--logs", str(tmp_path)]) == 2
    assert "existing file" in capsys.readouterr().err and (tmp_path / "taken.png").read_text() == "mine"


def test_the_grids_prediction_is_the_measured_share_and_the_interval_halves_at_four_times_the_candidates():
    """``ReachMap.fraction`` (the grid's reachable area in a box) against the share of the core's
    own uniform candidates, at the paper's workspace and at a box of mostly reachable poses; the
    grid's cells err by about a percentage point, the measurement by its binomial interval. And
    the binomial interval of a share halves (to 10 %) as the candidates grow fourfold."""
    from ucr3core import Geometry, Workspace, binomial_interval, reach_map

    g = Geometry.paper(1.36)
    reach = reach_map(g, (250.0, 400.0), 0.05)
    for z_range, tilt in [((300.0, 400.0), 85.0), ((428.0, 560.0), 59.7)]:
        box = Workspace(z_range=z_range, max_tilt=tilt, stroke=(250.0, 400.0))
        n = 2**15
        kept = len(box.candidates(g, n, rng=3, method="random"))
        lo, hi = binomial_interval(kept, n)
        assert lo - 0.02 <= reach.fraction(z_range, tilt) <= hi + 0.02, (z_range, tilt, reach.fraction(z_range, tilt), kept / n)
    small, large = binomial_interval(500, 1000), binomial_interval(2000, 4000)
    assert (large[1] - large[0]) / (small[1] - small[0]) == pytest.approx(0.5, rel=0.1)
    assert binomial_interval(0, 100)[0] == 0.0 and binomial_interval(100, 100)[1] == 1.0
