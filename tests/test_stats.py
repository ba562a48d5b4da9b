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
    for q in (50, 95, 99):
        np.testing.assert_array_equal(compiled.percentiles()[0][q], plain.percentiles()[0][q])
