import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ucr3core.mechanism import quaternions as Q


def random_quaternions(rng, n):
    q = rng.standard_normal((n, 4))
    return Q.canonical_quaternion(q / np.linalg.norm(q, axis=1, keepdims=True))


def test_matrix_matches_scipy_and_fixes_eq3_misprint():
    rng = np.random.default_rng(0)
    q = random_quaternions(rng, 200)
    expected = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(Q.matrix_from_quaternion(q), expected, atol=1e-14)
    # element (2, 3) is 2 (q2 q3 - q0 q1), not the printed 2 (q1 q3 - q0 q1)
    D = Q.matrix_from_quaternion(q)
    np.testing.assert_allclose(D[:, 1, 2], 2 * (q[:, 2] * q[:, 3] - q[:, 0] * q[:, 1]), atol=1e-15)
    assert np.max(np.abs(D[:, 1, 2] - 2 * (q[:, 1] * q[:, 3] - q[:, 0] * q[:, 1]))) > 0.1


def test_rotation_identities():
    rng = np.random.default_rng(1)
    q = random_quaternions(rng, 100)
    D = Q.matrix_from_quaternion(q)
    np.testing.assert_allclose(D @ np.swapaxes(D, -1, -2), np.broadcast_to(np.eye(3), D.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(D), 1.0, atol=1e-14)
    np.testing.assert_allclose(Q.matrix_from_quaternion(-q), D, atol=1e-15)  # q and -q
    p = random_quaternions(rng, 100)
    np.testing.assert_allclose(Q.matrix_from_quaternion(Q.quaternion_product(p, q)), Q.matrix_from_quaternion(p) @ D, atol=1e-14)
    np.testing.assert_allclose(Q.quaternion_product(Q.quaternion_inverse(q), q), np.tile([1.0, 0, 0, 0], (100, 1)), atol=1e-15)


def test_matrix_round_trip_including_large_angles():
    rng = np.random.default_rng(2)
    q = random_quaternions(rng, 500)
    q[:5] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0.0, 0.6, 0.8, 0.0]]
    back = Q.quaternion_from_matrix(Q.matrix_from_quaternion(q))
    # canonical q0 >= 0; for q0 == 0 the sign is ambiguous: compare rotations there
    np.testing.assert_allclose(Q.matrix_from_quaternion(back), Q.matrix_from_quaternion(q), atol=1e-14)
    np.testing.assert_allclose(back[5:], q[5:], atol=1e-14)


def test_exp_log_round_trip_and_small_angle_errors():
    rng = np.random.default_rng(3)
    theta = rng.uniform(-1.5, 1.5, (300, 3))
    theta[0] = 0.0
    theta[1] = [1e-10, -2e-10, 0.0]
    np.testing.assert_allclose(Q.rotation_vector_from_quaternion(Q.quaternion_from_rotation_vector(theta)), theta, atol=1e-14)
    np.testing.assert_allclose(Q.rotation_angle(Q.quaternion_from_rotation_vector(theta)), np.linalg.norm(theta, axis=1), atol=1e-14)
    q = random_quaternions(rng, 300)
    small = 1e-6 * rng.standard_normal((300, 3))
    dq = Q.quaternion_error_from_angle(q, small)
    exact = Q.quaternion_product(Q.quaternion_from_rotation_vector(small), q) - q
    np.testing.assert_allclose(dq, exact, rtol=0, atol=5e-12)  # second order: |theta|^2 / 8 ~ 1e-12
    np.testing.assert_allclose(Q.angle_from_quaternion_error(q, dq[:, 1:]), small, rtol=1e-10, atol=1e-20)
    G = Q.angle_jacobian_from_quaternion_error(q)
    np.testing.assert_allclose(G @ dq[:, 1:, None], small[:, :, None], rtol=1e-10, atol=1e-20)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1))
def test_batch_equals_single_item(v):
    q = np.asarray(v) / np.linalg.norm(v)
    batch = np.stack([q, -q, q[[1, 0, 3, 2]]])
    for i in range(3):
        np.testing.assert_array_equal(Q.matrix_from_quaternion(batch)[i], Q.matrix_from_quaternion(batch[i]))
        np.testing.assert_array_equal(
            Q.quaternion_from_matrix(Q.matrix_from_quaternion(batch))[i], Q.quaternion_from_matrix(Q.matrix_from_quaternion(batch[i]))
        )


@pytest.mark.parametrize(
    "value, message",
    [([1.0, 0, 0], r"shape \(\.\.\., 4\); got \(3,\)"), ([1.0, 0, 0, np.nan], "finite"), ([1.0, 0.1, 0, 0], "unit quaternions")],
)
def test_check_quaternion_names_argument(value, message):
    with pytest.raises(ValueError, match="'q'.*" + message):
        Q.check_quaternion(value)
