"""Issue 21, part 1: runs of a campaign that differ only in design keys share their random
streams (the same standardized error draws, the same workspace candidates); a task pose file
scores every design on exactly its poses; ``common_random_numbers = false`` restores
independent streams, and the setting is part of every run's identity."""

import json

import numpy as np
import pandas as pd
import pytest

from pipeline.config import ConfigError, load_campaign
from pipeline.execution.runner import run_campaign
from pipeline.io.measurements import write_measurements
from pipeline.kinds.build import build_geometry, pose_set
from ucr3core import Geometry, Workspace, inverse_kinematics

CAMPAIGN = """
[experiment]
name = "{name}"
kind = "tolerance"
seed = 3

[workspace]
n_poses = 24
{workspace}

[tolerance]
n_samples = 64
batch_size = 32
sobol_samples = 0

[sweep]
grid = {{ {grid} }}
seeds = [0, 1]
{sweep}
"""


def write(tmp_path, name="crn", grid='"geometry.eta" = [1.3, 1.42]', workspace="", sweep=""):
    path = tmp_path / f"{name}.toml"
    path.write_text(CAMPAIGN.format(name=name, grid=grid, workspace=workspace, sweep=sweep))
    return path


def results(tmp_path, path):
    assert run_campaign(path, logs_root=tmp_path / "logs", progress=False, n_jobs=1).ok
    return pd.read_parquet(tmp_path / "logs" / path.stem / "results.parquet")


def arrays(tmp_path, name, run_id):
    with np.load(tmp_path / "logs" / name / run_id / "arrays.npz") as f:
        return {k: f[k] for k in f.files}


def test_designs_share_their_draws_and_candidates_and_seeds_stay_replicates(tmp_path):
    specs = load_campaign(write(tmp_path)).runs()
    by = {(s.params_dict["geometry.eta"], s.seed): s for s in specs}
    for seed in (0, 1):
        a, b = by[(1.3, seed)], by[(1.42, seed)]
        assert a.run_id != b.run_id and a.stream_index == b.stream_index
        ra, rb = (np.random.default_rng(s.seed_sequence()) for s in (a, b))
        np.testing.assert_array_equal(ra.random(100), rb.random(100))  # the same stream: the same standardized draws
        # the same candidates: the reference (eta 1.3) has its 24 poses, eta 1.42 those it reaches of the same candidates
        pa = pose_set(a, build_geometry(a.config.geometry), np.random.default_rng(a.seed_sequence()).spawn(2)[0])
        pb = pose_set(b, build_geometry(b.config.geometry), np.random.default_rng(b.seed_sequence()).spawn(2)[0])
        assert len(pa.sample) == 24 and pa.source == pb.source == "common" and pa.sample.n_candidates == pb.sample.n_candidates
        common = np.intersect1d(pa.sample.index, pb.sample.index)
        assert len(common) >= 12
        np.testing.assert_allclose(pa.sample.coords[np.isin(pa.sample.index, common)], pb.sample.coords[np.isin(pb.sample.index, common)])
    assert by[(1.3, 0)].stream_index == by[(1.3, 1)].stream_index and by[(1.3, 0)].seed_sequence().entropy != by[(1.3, 1)].seed_sequence().entropy
    independent = load_campaign(write(tmp_path, sweep="common_random_numbers = false")).runs()
    assert len({s.stream_index for s in independent}) == 2 and not {s.run_id for s in independent} & {s.run_id for s in specs}
    with pytest.raises(ConfigError, match="'sweep.common_random_numbers' must be true or false; got 'yes'"):
        load_campaign(write(tmp_path, sweep='common_random_numbers = "yes"'))


def test_a_tolerance_scale_sweep_with_shared_draws_scales_every_error(tmp_path):
    """At small tolerances the pose error is linear in the parameter errors: with shared draws,
    doubling the scale doubles every per-pose p95 (to the second-order term); with independent
    draws the ratio scatters by the sampling error of 64 samples."""
    grid = '"tolerances.scale" = [0.01, 0.02]'
    for crn, close in ((True, True), (False, False)):
        name = f"scale_{crn}".lower()
        table = results(tmp_path, write(tmp_path, name=name, grid=grid, sweep=f"common_random_numbers = {str(crn).lower()}"))
        seed0 = table[table["seed"] == 0].set_index("param_tolerances.scale")
        p = {s: arrays(tmp_path, name, seed0.loc[s, "run_id"])["position_p95"] for s in (0.01, 0.02)}
        ratio = p[0.02] / p[0.01]
        if close:
            np.testing.assert_allclose(ratio, 2.0, rtol=5e-3)
        else:
            assert np.std(ratio) > 0.02


def test_a_task_pose_file_scores_every_design_on_its_poses_and_names_the_ones_left_out(tmp_path):
    geometry = Geometry(eta=1.3)
    task = Workspace(min_conditioning=0.02).sample(geometry, 30, rng=4, method="random").poses
    path = tmp_path / "task.csv"
    write_measurements(path, inverse_kinematics(geometry, task), task)  # the measurement file's pose convention
    grid = '"geometry.eta" = [1.3, 2.5]'
    table = results(tmp_path, write(tmp_path, name="task", grid=grid, workspace='poses = "task.csv"\nmin_conditioning = 0.02'))
    for _, row in table.iterrows():
        a = arrays(tmp_path, "task", row["run_id"])
        np.testing.assert_allclose(a["poses"], task[a["pose_index"]], atol=1e-9)  # exactly the task's poses
        assert row["n_poses"] + row["n_poses_unreachable"] == 30 and row["n_candidates"] == 30
        if row["n_poses_unreachable"]:
            assert f"cannot reach {row['n_poses_unreachable']} of the 30 task poses" in row["notes"] and "row " in row["notes"]
    at = table.set_index("param_geometry.eta")
    assert (at.loc[1.3, "n_poses_unreachable"] == 0).all() and (at.loc[2.5, "n_poses_unreachable"] > 0).all()
    # the poses are the population: the seeds differ only in the errors, and the intervals are narrower for it
    result = json.loads((tmp_path / "logs" / "task" / at.loc[1.3, "run_id"].iloc[0] / "result.json").read_text())
    assert result["metrics"]["n_poses"] == 30


def test_a_bad_task_pose_file_is_refused_naming_file_and_row(tmp_path):
    geometry = Geometry(eta=1.3)
    task = Workspace().sample(geometry, 5, rng=4).poses
    task[3, 0] += 1.0  # x_E not the one (z_E, q1, q2) constrain
    write_measurements(tmp_path / "task.csv", inverse_kinematics(geometry, task), task)
    path = write(tmp_path, name="bad", workspace='poses = "task.csv"')
    with pytest.raises(ConfigError, match=r"'workspace' must be a workspace with reachable poses.*task.csv: row 4 is not a pose of this mechanism"):
        load_campaign(path)
    (tmp_path / "missing.toml").write_text(CAMPAIGN.format(name="m", grid='"geometry.eta" = [1.3]', workspace='poses = "nope.csv"', sweep=""))
    with pytest.raises(ConfigError, match="'workspace.poses' must be a readable task pose file.*no such task pose file"):
        load_campaign(tmp_path / "missing.toml")


def test_stop_rse_is_refused_with_what_replaces_it(tmp_path):
    path = write(tmp_path, name="old")
    path.write_text(path.read_text().replace("sobol_samples = 0", "sobol_samples = 0\nstop_rse = 0.01"))
    with pytest.raises(ConfigError, match="'tolerance.stop_rse' must be no value: it is replaced by 'stop_metric' and 'stop_half_width'"):
        load_campaign(path)
