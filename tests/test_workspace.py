import numpy as np
import pytest

from ucr3core import Geometry, Workspace, pose_from_tilt
from ucr3core.paper_tables import PAPER_TABLE2, PAPER_TABLE3


def test_sample_is_reachable_and_within_limits():
    g = Geometry.paper()
    ws = Workspace()
    s = ws.sample(g, 1000, rng=1)
    assert len(s) == 1000 and s.poses.shape == (1000, 7) and s.lengths.shape == (1000, 3)
    assert ws.reachable(g, s.coords)[0].all()
    assert np.all((s.lengths >= 250) & (s.lengths <= 400))
    tilt = 2 * np.degrees(np.arcsin(np.hypot(s.coords[:, 1], s.coords[:, 2])))
    assert tilt.max() <= 85
    np.testing.assert_allclose(s.weights.sum(), s.volume)
    # reproducible from the seed
    np.testing.assert_array_equal(ws.sample(g, 1000, rng=1).coords, s.coords)


def test_volume_estimates_agree():
    """Grid and two Sobol estimates of the volume agree within their sampling error."""
    g = Geometry.paper()
    ws = Workspace()
    grid = ws.grid(g, n_z=21, n_q=61)
    v1, v2 = ws.volume(g, 8192, rng=0), ws.volume(g, 8192, rng=1)
    frac = v1 / ws.box_volume
    se = ws.box_volume * np.sqrt(frac * (1 - frac) / (8192 / frac))  # binomial, Monte Carlo bound
    assert abs(v1 - v2) < 4 * np.sqrt(2) * se
    assert abs(grid.volume - v1) < 0.05 * v1
    assert 0 < v1 < ws.box_volume


def test_paper_table_poses():
    """Table 2's groups 2-6 and Table 3's groups 1, 3, 4 are inside the default
    workspace; Table 2's group 1 and Table 3's group 2 are beyond the forward
    singularity (det J < 0, another assembly mode) whatever the conditioning bound."""
    g = Geometry.paper()
    for table, cols, expected in ((PAPER_TABLE2, [5, 7, 8], [0, 1, 1, 1, 1, 1]), (PAPER_TABLE3, [5, 6, 7], [1, 0, 1, 1])):
        np.testing.assert_array_equal(Workspace().reachable(g, table[:, cols])[0], np.array(expected, bool))
        loose = Workspace(min_conditioning=0.0, max_tilt=89.9).reachable(g, table[:, cols])[0]
        np.testing.assert_array_equal(loose, np.array(expected, bool))


def test_stroke_limits_cut_the_workspace():
    g = Geometry.paper()
    wide = Workspace(stroke=(50, 500)).volume(g, 2048)
    narrow = Workspace(stroke=(270, 360)).volume(g, 2048)
    assert narrow < 0.5 * wide


def test_larger_eta_changes_the_workspace():
    vols = [Workspace().volume(Geometry.paper(eta), 2048) for eta in (1.0, 1.36, 2.0)]
    assert len(set(np.round(vols, 6))) == 3


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"z_range": (400, 300)}, "'z_range' parameter must be a pair"),
        ({"stroke": (0, 300)}, "'stroke' parameter must be a pair"),
        ({"max_tilt": 200}, "'max_tilt' parameter must be in \\(0, 180\\)"),
        ({"min_conditioning": 1.5}, "'min_conditioning' parameter must be in \\[0, 1\\)"),
        ({"stroke": "long"}, "'stroke' parameter must be a pair"),
    ],
)
def test_bad_limits(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Workspace(**kwargs)


def test_empty_workspace_is_an_error():
    with pytest.raises(ValueError, match="no reachable point"):
        Workspace(stroke=(1000, 1001)).sample(Geometry.paper(), 10)


def test_bad_sample_arguments():
    with pytest.raises(ValueError, match="'n' parameter must be a positive integer"):
        Workspace().sample(Geometry.paper(), 0)
    with pytest.raises(ValueError, match="'method' parameter"):
        Workspace().sample(Geometry.paper(), 10, method="lhs")


def test_pose_from_tilt_matches_reachable_poses():
    g = Geometry.paper()
    s = Workspace().sample(g, 20, rng=3)
    np.testing.assert_allclose(pose_from_tilt(g, *s.coords.T), s.poses, atol=1e-13)
