import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.factory import WELL_CONDITIONED, random_errors
from ucr3core import (
    FK_STATUS,
    Geometry,
    Workspace,
    constraint_residuals,
    forward_kinematics,
    inverse_kinematics,
    pose_from_tilt,
    tilt_from_pose,
)
from ucr3core.paper_tables import PAPER_TABLE2

BACKENDS = ["numba", "numpy"]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("start", ["home", "nominal pose"])
def test_reference_cases(reference_cases, backend, start):
    """shared/reference/forward_kinematics.csv: 1e-9 mm in position, 1e-11 in q."""
    etas, errors, lengths, expected = reference_cases
    for eta, dE, r, pose in zip(etas, errors, lengths, expected):
        nominal = Geometry.paper(eta)
        guess = None if start == "home" else forward_kinematics(nominal, r, backend=backend)[0]
        got, ok = forward_kinematics(nominal.perturbed(dE), r, guess, backend=backend)
        assert ok
        np.testing.assert_allclose(got[:3], pose[:3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(got[3:], pose[3:], rtol=0, atol=1e-11)


def test_reference_cases_batched(reference_cases):
    etas, errors, lengths, expected = reference_cases
    for eta in np.unique(etas):
        rows = etas == eta
        nominal_rows = rows & ~errors.any(axis=1)
        got, ok = forward_kinematics(Geometry.paper(eta), lengths[nominal_rows])
        assert ok.all()
        np.testing.assert_allclose(got, expected[nominal_rows], rtol=0, atol=1e-9)


def test_pose_from_tilt_closed_form():
    g = Geometry.paper()
    rng = np.random.default_rng(0)
    z, q1, q2 = rng.uniform(300, 400, 50), rng.uniform(-0.4, 0.4, 50), rng.uniform(-0.4, 0.4, 50)
    P = pose_from_tilt(g, z, q1, q2)
    q0 = np.sqrt(1 - q1**2 - q2**2)
    np.testing.assert_allclose(P[:, 0], 2 * q2 * (q0 * 220 - 50 * q1), atol=1e-12)
    np.testing.assert_allclose(P[:, 1], 50 * (q2**2 - q1**2) - 2 * q0 * q1 * 220, atol=1e-12)
    np.testing.assert_array_equal(P[:, 6], 0.0)
    np.testing.assert_allclose(tilt_from_pose(P), np.c_[z, q1, q2], atol=1e-15)
    # the plane constraints hold, for any eta
    for eta in (0.8, 1.36, 3.0):
        ge = Geometry.paper(eta)
        Pe = pose_from_tilt(ge, z, q1, q2)
        res = constraint_residuals(ge, Pe, inverse_kinematics(ge, Pe))
        assert np.max(np.abs(res)) < 1e-10


@pytest.mark.parametrize("eta", [0.8, 1.36, 2.5])
@pytest.mark.parametrize("perturb", [False, True])
def test_round_trips(eta, perturb):
    rng = np.random.default_rng(int(eta * 100) + perturb)
    nominal = Geometry.paper(eta)
    sample = WELL_CONDITIONED.sample(nominal, 300, rng=rng)
    g = nominal.perturbed(random_errors(rng, 2.0)) if perturb else nominal
    # FK then IK recovers the lengths, and the constraints hold
    poses, ok = forward_kinematics(g, sample.lengths, sample.poses)
    assert ok.all()
    np.testing.assert_allclose(inverse_kinematics(g, poses), sample.lengths, rtol=0, atol=1e-10)
    assert np.max(np.abs(constraint_residuals(g, poses, sample.lengths))) < 1e-10
    np.testing.assert_allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-15)
    # IK then FK (from the home pose) recovers the pose
    back, ok = forward_kinematics(g, inverse_kinematics(g, poses))
    assert ok.all()
    np.testing.assert_allclose(back, poses, rtol=0, atol=1e-9)


def test_batch_shapes_and_single_item():
    g = Geometry.paper().perturbed(random_errors(np.random.default_rng(5)))
    sample = Workspace().sample(Geometry.paper(), 24, rng=1)
    L = sample.lengths.reshape(2, 3, 4, 3)
    P, ok = forward_kinematics(g, L)
    assert P.shape == (2, 3, 4, 7) and ok.shape == (2, 3, 4)
    for idx in [(0, 0, 0), (1, 2, 3), (0, 1, 2)]:
        single, ok1 = forward_kinematics(g, L[idx])
        assert single.shape == (7,) and ok1.shape == () and ok1
        np.testing.assert_allclose(single, P[idx], rtol=0, atol=1e-12)
    np.testing.assert_allclose(inverse_kinematics(g, P)[1, 2], inverse_kinematics(g, P[1, 2]), rtol=0, atol=1e-12)


def test_backends_agree():
    rng = np.random.default_rng(7)
    nominal = Geometry.paper()
    sample = Workspace().sample(nominal, 2000, rng=rng)
    g = nominal.perturbed(random_errors(rng, 3.0))
    lengths = np.concatenate([sample.lengths, [[1.0, 1.0, 1.0], [100.0, 100.0, 900.0]]])
    a = forward_kinematics(g, lengths, return_info=True, backend="numba")
    b = forward_kinematics(g, lengths, return_info=True, backend="numpy")
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[2].status, b[2].status)
    np.testing.assert_allclose(a[0][a[1]], b[0][b[1]], rtol=0, atol=1e-9)


def test_unreachable_lengths_are_flagged_not_silent():
    g = Geometry.paper()
    lengths = np.array([[1.0, 1.0, 1.0], [100.0, 100.0, 900.0], [300.0, 300.0, 300.0]])
    P, ok, info = forward_kinematics(g, lengths, return_info=True)
    np.testing.assert_array_equal(ok, [False, False, True])
    assert np.isnan(P[:2]).all() and np.isfinite(P[2]).all()
    assert all(reason != FK_STATUS[0] for reason in info.reason[:2])
    assert info.residual[2] < 1e-11


def test_other_assembly_mode_is_not_the_home_branch():
    """Table 2's group 1 (tilt 89 deg) lies beyond the forward singularity: on the
    home branch the guess only speeds the solve up, it never chooses the branch, so
    a guess on the other mode gives the home-aspect pose, as no guess does."""
    g = Geometry.paper()
    _, _, z, _, q1, q2 = PAPER_TABLE2[0, [0, 1, 5, 6, 7, 8]]
    pose = pose_from_tilt(g, z, q1, q2)
    lengths = inverse_kinematics(g, pose)
    home, ok = forward_kinematics(g, lengths)  # the home-branch solution is another pose
    assert ok and np.max(np.abs(home - pose)) > 10
    for backend in BACKENDS:
        from_guess, ok = forward_kinematics(g, lengths, guess=pose, backend=backend)
        assert ok
        np.testing.assert_allclose(from_guess, home, rtol=0, atol=1e-9)
    for backend in BACKENDS:  # accepted on request, on the branch of the guess
        other, ok = forward_kinematics(g, lengths, guess=pose, branch="any", backend=backend)
        assert ok
        np.testing.assert_allclose(other, pose, rtol=0, atol=1e-9)


def _mirror(poses):
    """x -> -x: the pose (x, y, z, q0, q1, -q2, -q3)."""
    return poses * np.array([-1, 1, 1, 1, 1, -1, -1])


@settings(max_examples=60, deadline=None)
@given(
    z=st.floats(300, 400),
    q1=st.floats(-0.45, 0.45),
    q2=st.floats(-0.45, 0.45),
    eta=st.sampled_from([0.9, 1.36, 2.0]),
)
def test_workspace_properties(z, q1, q2, eta):
    g = Geometry.paper(eta)
    ws = Workspace(stroke=(50, 600))
    ok, poses, lengths = ws.reachable(g, [z, q1, q2])
    if not ok:
        return
    P, conv = forward_kinematics(g, lengths)
    assert conv
    assert abs(np.linalg.norm(P[3:]) - 1) < 1e-14 and P[3] > 0
    assert abs(P[6]) < 1e-12  # q3 = 0 for the nominal geometry (eq. 10)
    np.testing.assert_allclose(P, poses, rtol=0, atol=1e-9)
    # mirror symmetry x -> -x swaps limbs 2 and 3
    np.testing.assert_allclose(inverse_kinematics(g, _mirror(P)), lengths[[0, 2, 1]], rtol=0, atol=1e-10)
    Pm, conv = forward_kinematics(g, lengths[[0, 2, 1]])
    assert conv
    np.testing.assert_allclose(Pm, _mirror(P), rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "lengths, message",
    [
        (np.ones(4), r"'lengths' argument must have shape \(\.\.\., 3\)"),
        ([300.0, np.nan, 300.0], "'lengths' argument must be finite"),
        ([300.0, -1.0, 300.0], "'lengths' argument must be positive"),
    ],
)
def test_bad_lengths(lengths, message):
    with pytest.raises(ValueError, match=message):
        forward_kinematics(Geometry.paper(), lengths)


def test_lengths_outside_the_stroke():
    g = Geometry.paper()
    with pytest.raises(ValueError, match=r"'lengths' argument must be within the stroke \[250, 400\] mm; got 420.0 at index \(1, 2\)"):
        forward_kinematics(g, [[300.0, 300, 300], [300, 300, 420]], stroke=Workspace().stroke)
    assert forward_kinematics(g, [300.0, 300, 300], stroke=(250, 400))[1]


def test_bad_poses():
    g = Geometry.paper()
    with pytest.raises(ValueError, match=r"'poses\[\.\.\., 3:7\]' argument must hold unit quaternions"):
        inverse_kinematics(g, [0, 0, 300, 1, 0.2, 0, 0])
    with pytest.raises(ValueError, match=r"'poses' argument must have shape \(\.\.\., 7\)"):
        inverse_kinematics(g, np.zeros((5, 6)))
    with pytest.raises(ValueError, match="'guess'"):
        forward_kinematics(g, [300.0, 300, 300], guess=[0, 0, 1])
    with pytest.raises(ValueError, match="'backend' parameter must be one of"):
        forward_kinematics(g, [300.0, 300, 300], backend="cuda")
    with pytest.raises(ValueError, match="q1\\^2 \\+ q2\\^2 < 1"):
        pose_from_tilt(g, 300, 0.8, 0.8)
