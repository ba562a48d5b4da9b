import numpy as np
import pytest

from tests.factory import WELL_CONDITIONED, random_errors
from ucr3core import Geometry, Workspace, error_jacobian, forward_kinematics


def finite_difference_jacobian(geometry, lengths, poses, h=1e-5):
    """Central differences of forward kinematics, (M, 6, 23)."""
    cols = []
    for k in range(23):
        e = np.zeros(23)
        e[k] = h
        plus, ok1 = forward_kinematics(geometry.perturbed(e), lengths, poses)
        minus, ok2 = forward_kinematics(geometry.perturbed(-e), lengths, poses)
        assert ok1.all() and ok2.all()
        diff = (plus - minus) / (2 * h)
        cols.append(np.concatenate([diff[:, :3], diff[:, 4:]], axis=1))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("eta", [0.8, 1.36, 2.5])
@pytest.mark.parametrize("perturb", [False, True])
def test_against_finite_differences(eta, perturb):
    rng = np.random.default_rng(int(eta * 10) + 100 * perturb)
    nominal = Geometry.paper(eta)
    sample = WELL_CONDITIONED.sample(nominal, 8, rng=rng)
    g = nominal.perturbed(random_errors(rng, 3.0)) if perturb else nominal
    poses, ok = forward_kinematics(g, sample.lengths, sample.poses)
    assert ok.all()
    analytic = error_jacobian(g, poses)
    numeric = finite_difference_jacobian(g, sample.lengths, poses)
    scale = np.max(np.abs(analytic), axis=(-2, -1), keepdims=True)
    assert np.max(np.abs(analytic - numeric) / scale) < 1e-6


def test_linear_prediction_is_first_order():
    """T_R dE predicts the pose change of a small error; the remainder is second order."""
    rng = np.random.default_rng(3)
    g = Geometry.paper()
    sample = WELL_CONDITIONED.sample(g, 50, rng=rng)
    dE = random_errors(rng, 0.1)
    predicted = error_jacobian(g, sample.poses) @ dE

    def remainder(scale):
        moved, ok = forward_kinematics(g.perturbed(scale * dE), sample.lengths, sample.poses)
        assert ok.all()
        change = moved - sample.poses
        return np.max(np.abs(np.concatenate([change[:, :3], change[:, 4:]], axis=1) - scale * predicted))

    r1, r2 = remainder(1.0), remainder(0.5)
    assert r1 < 1e-2 * np.max(np.abs(predicted))
    assert 3.5 < r1 / r2 < 4.5  # halving the error quarters the remainder


def test_batch_equals_single_item():
    g = Geometry.paper().perturbed(random_errors(np.random.default_rng(1)))
    poses = forward_kinematics(g, Workspace().sample(Geometry.paper(), 12, rng=2).lengths)[0].reshape(3, 4, 7)
    T = error_jacobian(g, poses)
    assert T.shape == (3, 4, 6, 23)
    np.testing.assert_allclose(T[2, 1], error_jacobian(g, poses[2, 1]), rtol=0, atol=1e-13)


def test_structure():
    """L_OE moves E along the platform normal; at the level pose q3 depends on no
    length error and the drive offsets act like a commanded-length change."""
    g = Geometry.paper()
    level = forward_kinematics(g, [300.0, 300.0, 300.0])[0]
    T = error_jacobian(g, level)
    np.testing.assert_allclose(T[:, 0], [0, 0, 1, 0, 0, 0], atol=1e-14)
    # equal drive offsets lift the level platform straight up
    np.testing.assert_allclose((T[:, [2, 9, 16]] @ np.ones(3))[[0, 1, 3, 4, 5]], 0, atol=1e-12)
