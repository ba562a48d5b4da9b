"""The compiled batch updates of the streaming statistics against the NumPy expressions."""

import numpy as np
import pytest

from ucr3core import stats


def _batches(rng, shape, n=4):
    for _ in range(n):
        x = rng.gamma(2.0, 1.5, size=shape)
        mask = rng.random(shape) > 0.2
        yield x, mask


@pytest.mark.parametrize("shape", [(50, 7), (40, 5, 6), (30,)])
def test_compiled_moments_equal_the_numpy_ones(shape, monkeypatch):
    compiled, plain = stats.Moments(shape[1:]), stats.Moments(shape[1:])
    for x, mask in _batches(np.random.default_rng(0), shape):
        compiled.add(x, mask)
        with monkeypatch.context() as m:
            m.setattr(stats, "batch_kernels", lambda: None)
            plain.add(x, mask)
    for name in ("n", "mean", "m2", "m3", "m4"):
        np.testing.assert_allclose(getattr(compiled, name), getattr(plain, name), rtol=1e-12, atol=1e-12, err_msg=name)
    assert stats.batch_kernels() is not None  # numba is there: the comparison compared two paths


def test_compiled_histograms_equal_the_numpy_ones_overflow_included(monkeypatch):
    compiled, plain = stats.Quantiles(9, 6.0, n_bins=64), stats.Quantiles(9, 6.0, n_bins=64)
    for x, mask in _batches(np.random.default_rng(1), (70, 9)):  # gamma values: some above 6.0, the range
        compiled.add(x, mask)
        with monkeypatch.context() as m:
            m.setattr(stats, "batch_kernels", lambda: None)
            plain.add(x, mask)
    np.testing.assert_array_equal(compiled.counts, plain.counts)
    np.testing.assert_array_equal(compiled.max, plain.max)
    pose_c, value_c = compiled._overflow()
    pose_p, value_p = plain._overflow()
    assert len(pose_c) > 10
    np.testing.assert_array_equal(pose_c, pose_p)
    np.testing.assert_array_equal(value_c, value_p)
    np.testing.assert_array_equal(compiled.workspace, plain.workspace)
    np.testing.assert_array_equal(compiled.workspace, compiled.counts.sum(axis=0))
    np.testing.assert_array_equal(compiled.inside, compiled.counts.sum(axis=1))
    with monkeypatch.context() as m:
        m.setattr(stats, "batch_kernels", lambda: None)
        plain_per_pose, plain_workspace = plain.percentiles()
    per_pose, workspace = compiled.percentiles()
    assert workspace == plain_workspace
    for q in (50, 95, 99):
        np.testing.assert_array_equal(per_pose[q], plain_per_pose[q])
    # the ranks of empty rows, of rank 0 and of rows whose ranks fall in the overflow
    counts = np.zeros((3, 8), dtype=np.int64)
    counts[1, 2], counts[2, 7] = 5, 1
    ranks = np.array([[0.0, 0.0], [2.5, 9.0], [1.0, 4.0]])
    first, before, here = stats.batch_kernels().histogram_ranks(counts, ranks)
    cum = np.cumsum(counts, axis=1)
    expect = np.argmax(cum[:, None, :] >= ranks[:, :, None], axis=2)
    np.testing.assert_array_equal(first, expect)
    np.testing.assert_array_equal(here, np.take_along_axis(counts, expect, axis=1))
    np.testing.assert_array_equal(before, np.where(expect > 0, np.take_along_axis(cum, np.maximum(expect - 1, 0), axis=1), 0))


def test_compiled_pose_errors_equal_the_numpy_ones():
    from ucr3core import Geometry, Workspace
    from ucr3core.quaternions import quaternion_conjugate, quaternion_product, rotation_angle

    nominal = Workspace().sample(Geometry(), 12, rng=0).poses
    rng = np.random.default_rng(2)
    poses = np.broadcast_to(nominal, (5, 12, 7)).copy()
    poses[..., :3] += rng.normal(scale=0.5, size=(5, 12, 3))
    q = poses[..., 3:] + rng.normal(scale=1e-3, size=(5, 12, 4))
    poses[..., 3:] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    ok = rng.random((5, 12)) > 0.3
    comp, pos, ang = stats.batch_kernels().pose_errors(poses, ok, nominal)
    dp = np.where(ok[..., None], poses[..., :3] - nominal[:, :3], 0.0)
    dq = np.where(ok[..., None], poses[..., 4:] - nominal[:, 4:], 0.0)
    angle = np.degrees(rotation_angle(quaternion_product(quaternion_conjugate(nominal[:, 3:]), poses[..., 3:])))
    np.testing.assert_allclose(comp, np.concatenate([dp, dq], axis=-1), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pos, np.linalg.norm(dp, axis=-1), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ang, np.where(ok, angle, 0.0), rtol=1e-12, atol=1e-12)
    assert np.all(pos[~ok] == 0) and np.all(pos[ok] > 0)


def test_per_pose_ranges_resolve_each_pose_to_its_own_scale(monkeypatch):
    """Issue 21, part 3: pose m's histogram spans [0, upper[m]), so a pose whose errors are
    100 x smaller than another's is resolved 100 x finer; the workspace histogram keeps its
    own range. Compiled and NumPy paths agree exactly; the percentiles agree with the exact
    ones of the stored values to within a bin (interpolation inside it), and the workspace
    percentiles with those of all values."""
    rng = np.random.default_rng(3)
    scale = np.array([0.01, 0.1, 1.0, 1.0, 0.05])
    upper = 12 * scale
    compiled = stats.Quantiles(5, upper, n_bins=256, workspace_upper=12.0)
    plain = stats.Quantiles(5, upper, n_bins=256, workspace_upper=12.0)
    values, masks = [], []
    for _ in range(4):
        x = np.abs(rng.standard_normal((400, 5))) * scale * rng.choice([1.0, 20.0], size=(400, 5), p=[0.99, 0.01])  # a tail beyond 12 sigma
        mask = rng.random((400, 5)) > 0.1
        compiled.add(x, mask)
        with monkeypatch.context() as m:
            m.setattr(stats, "batch_kernels", lambda: None)
            plain.add(x, mask)
        values.append(x)
        masks.append(mask)
    np.testing.assert_array_equal(compiled.counts, plain.counts)
    np.testing.assert_array_equal(compiled.workspace, plain.workspace)
    np.testing.assert_array_equal(compiled.inside, plain.inside)
    per_pose, workspace = compiled.percentiles()
    with monkeypatch.context() as m:
        m.setattr(stats, "batch_kernels", lambda: None)
        plain_per_pose, plain_workspace = plain.percentiles()
    assert workspace == plain_workspace
    x, mask = np.concatenate(values), np.concatenate(masks)
    for q in (50, 95, 99):
        np.testing.assert_array_equal(per_pose[q], plain_per_pose[q])
        exact = np.array([np.percentile(x[mask[:, m], m], q, method="inverted_cdf") for m in range(5)])
        assert np.all(np.abs(per_pose[q] - exact) <= upper / 256 * 1.0001), (q, per_pose[q] - exact, upper / 256)
        assert abs(workspace[q] - np.percentile(x[mask], q, method="inverted_cdf")) <= 12.0 / 256
    assert np.max(np.abs(per_pose[95][0] - np.percentile(x[mask[:, 0], 0], 95))) < 12 * 0.01 / 256 * 2  # the small pose: to 1e-3 mm, not 0.05


def test_quantiles_refuse_a_range_that_cannot_hold_values():
    with pytest.raises(ValueError, match="'upper' argument must be positive"):
        stats.Quantiles(3, [1.0, 0.0, 2.0])
    with pytest.raises(ValueError, match="'workspace_upper' argument must be at least the largest 'upper'"):
        stats.Quantiles(3, [1.0, 3.0, 2.0], workspace_upper=2.5)
