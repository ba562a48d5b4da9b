"""The compiled batch updates of the streaming statistics against the NumPy expressions."""

import inspect

import numpy as np
import pytest

from ucr3core.uncertainty import accumulate, error_rows, intervals, stats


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
    np.testing.assert_array_equal(compiled.inside, compiled.counts.sum(axis=1))
    with monkeypatch.context() as m:
        m.setattr(stats, "batch_kernels", lambda: None)
        plain_per_pose = plain.percentiles()
    per_pose = compiled.percentiles()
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
    from ucr3core.mechanism.quaternions import quaternion_conjugate, quaternion_product, rotation_angle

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


def _tailed(rng, scale, shape):
    """Error magnitudes with a tail beyond 12 of their scale (values above a histogram's range)."""
    return np.abs(rng.standard_normal(shape)) * scale * rng.choice([1.0, 20.0], size=shape, p=[0.99, 0.01])


def test_per_pose_ranges_resolve_each_pose_to_its_own_scale(monkeypatch):
    """Issue 21, part 3: pose m's histogram spans [0, upper[m]), so a pose whose errors are
    100 x smaller than another's is resolved 100 x finer. Compiled and NumPy paths agree
    exactly; the percentiles agree with the exact ones of the stored values to within a bin
    (interpolation inside it)."""
    rng = np.random.default_rng(3)
    scale = np.array([0.01, 0.1, 1.0, 1.0, 0.05])
    upper = 12 * scale
    compiled = stats.Quantiles(5, upper, n_bins=256)
    plain = stats.Quantiles(5, upper, n_bins=256)
    values, masks = [], []
    for _ in range(4):
        x = _tailed(rng, scale, (400, 5))
        mask = rng.random((400, 5)) > 0.1
        compiled.add(x, mask)
        with monkeypatch.context() as m:
            m.setattr(stats, "batch_kernels", lambda: None)
            plain.add(x, mask)
        values.append(x)
        masks.append(mask)
    np.testing.assert_array_equal(compiled.counts, plain.counts)
    np.testing.assert_array_equal(compiled.inside, plain.inside)
    per_pose = compiled.percentiles()
    with monkeypatch.context() as m:
        m.setattr(stats, "batch_kernels", lambda: None)
        plain_per_pose = plain.percentiles()
    x, mask = np.concatenate(values), np.concatenate(masks)
    for q in (50, 95, 99):
        np.testing.assert_array_equal(per_pose[q], plain_per_pose[q])
        exact = np.array([np.percentile(x[mask[:, m], m], q, method="inverted_cdf") for m in range(5)])
        assert np.all(np.abs(per_pose[q] - exact) <= upper / 256 * 1.0001), (q, per_pose[q] - exact, upper / 256)
    assert np.max(np.abs(per_pose[95][0] - np.percentile(x[mask[:, 0], 0], 95))) < 12 * 0.01 / 256 * 2  # the small pose: to 1e-3 mm, not 0.05


def test_quantiles_refuse_a_range_that_cannot_hold_values():
    with pytest.raises(ValueError, match="'upper' argument must be positive"):
        stats.Quantiles(3, [1.0, 0.0, 2.0])
    with pytest.raises(ValueError, match="'upper' argument must be positive"):
        error_rows.WorkspaceErrors(0.0, [0, 1, 2])
    with pytest.raises(ValueError, match="'pose_group' argument must hold groups in"):
        error_rows.WorkspaceErrors(1.0, [0, 1, intervals.POSE_GROUPS])


def test_workspace_errors_leave_each_group_out_exactly(monkeypatch):
    """Issue 21, part 2: the workspace statistics by group. Compiled and NumPy paths agree
    exactly; row 0 holds the statistics of all values (percentiles to within a bin of the
    exact ones, values above the range exact), and the row of each left-out sample group
    and pose group equals the statistics of the values without that group, computed
    directly."""
    rng = np.random.default_rng(4)
    n, m, lay = 300, 40, intervals.Layout()
    pose_group = rng.permutation(np.arange(m) * 7) % lay.n_pose_groups  # candidate ids: not 0..M-1
    compiled, plain = error_rows.WorkspaceErrors(6.0, pose_group, n_bins=512), error_rows.WorkspaceErrors(6.0, pose_group, n_bins=512)
    x = _tailed(rng, 0.4, (n, m))
    mask = rng.random((n, m)) > 0.1
    for lo in range(0, n, 70):  # batches of uneven size: the groups follow the sample index
        compiled.add(x[lo : lo + 70], mask[lo : lo + 70], lo)
        with monkeypatch.context() as mp:
            mp.setattr(stats, "batch_kernels", lambda: None)
            plain.add(x[lo : lo + 70], mask[lo : lo + 70], lo)
    for name in ("counts_s", "counts_p", "sums_s", "sums_p"):
        np.testing.assert_allclose(getattr(compiled, name), getattr(plain, name), rtol=1e-13, err_msg=name)
    rows = compiled.replicates()
    sample_group = np.arange(n) % lay.n_sample_groups
    width = 6.0 / 512
    for row, keep in (
        [(0, mask)]
        + [(1 + g, mask & (sample_group[:, None] != g)) for g in (0, 5, lay.n_sample_groups - 1)]
        + [(1 + lay.n_sample_groups + h, mask & (pose_group[None, :] != h)) for h in np.unique(pose_group)[:3]]
    ):
        v = x[keep]
        assert rows["n"][row] == len(v)
        assert rows["mean"][row] == pytest.approx(v.mean(), rel=1e-12)
        assert rows["std"][row] == pytest.approx(v.std(ddof=1), rel=1e-10)
        assert rows["rms"][row] == pytest.approx(np.sqrt(np.mean(v * v)), rel=1e-12)
        for q in (50, 95, 99):
            exact = np.percentile(v, q, method="inverted_cdf")
            assert abs(rows[f"p{q}"][row] - exact) <= width * 1.0001 or (exact > 6.0 and rows[f"p{q}"][row] == exact), (row, q)
    assert (x[mask] > 6.0).sum() > 20  # the overflow was exercised
    values, ci = compiled.summary()
    assert values["max"] == x[mask].max()
    for s_ in intervals.STATISTICS:
        assert ci[s_][0] < values[s_] < ci[s_][1]


def test_jackknife_interval_of_a_mean_is_the_grouped_standard_error():
    """The delete-a-group jackknife of a mean over G equal groups is the batch-means standard
    error; the interval uses Student's t with G - 1 degrees of freedom (one source)."""
    from scipy import stats as sps

    rng = np.random.default_rng(5)
    lay = intervals.Layout()
    groups = rng.normal(size=lay.n_sample_groups) + 3.0  # the mean of each equal group
    est = groups.mean()
    rows = np.r_[est, (groups.sum() - groups) / (len(groups) - 1), np.full(lay.n_pose_groups, est)]
    low, high, se = intervals.jackknife_interval(rows, lay)
    assert se == pytest.approx(groups.std(ddof=1) / np.sqrt(len(groups)), rel=1e-12)
    assert high - est == pytest.approx(sps.t.ppf(0.975, len(groups) - 1) * se, rel=1e-9)
    assert est - low == pytest.approx(high - est, rel=1e-12)
    d_low, d_high, d_se = intervals.paired_interval(rows + 1.0, rows, lay)
    assert d_se == pytest.approx(0.0, abs=1e-12) and d_low == pytest.approx(1.0) and d_high == pytest.approx(1.0)


def test_a_study_without_the_compiled_statistics_gives_the_same_numbers(monkeypatch):
    """The NumPy paths of the grouped histograms, the control variate's sums and quadratic
    forms and the pose errors give the study the compiled paths give (to rounding)."""
    from ucr3core import Geometry, Workspace, tolerance_study

    g = Geometry()
    s = Workspace().sample(g, 20, rng=1)
    kw = dict(nominal_poses=s.poses, sobol_samples=0, rng=4, batch_size=40)
    compiled = tolerance_study(g, s.lengths, 120, **kw)
    with monkeypatch.context() as m:
        import ucr3core.uncertainty as wing

        calling = [mod for mod in vars(wing).values() if inspect.ismodule(mod) and "batch_kernels" in vars(mod)]
        assert {stats, error_rows, accumulate} <= set(calling)  # every module that calls the compiled updates
        for module in calling:
            m.setattr(module, "batch_kernels", lambda: None)
        plain = tolerance_study(g, s.lengths, 120, **kw)
    assert compiled.summary() == pytest.approx(plain.summary(), rel=1e-9, abs=1e-12)
    for name, rows in compiled.replicates.items():
        np.testing.assert_allclose(rows, plain.replicates[name], rtol=1e-9, atol=1e-12, err_msg=name)
