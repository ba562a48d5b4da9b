import numpy as np
import pytest

from ucr3core import (
    PARAM_NAMES,
    Geometry,
    Workspace,
    error_jacobian,
    forward_kinematics,
    pose_error_std,
    sensitivity_coefficients,
    sensitivity_percentages,
    sensitivity_vs_eta,
)
from ucr3core.mechanism.quaternions import angle_from_quaternion_error, quaternion_conjugate, quaternion_product

IDX = {n: i for i, n in enumerate(PARAM_NAMES)}


def test_percentages_are_eq20_eq21(paper_sample):
    g = Geometry.paper()
    shares = sensitivity_percentages(g, paper_sample.poses, paper_sample.weights)
    T = error_jacobian(g, paper_sample.poses)
    tau = paper_sample.weights @ np.sqrt(np.sum(T**2, axis=1))  # eq. (20)
    np.testing.assert_allclose(shares, tau / tau.sum(), rtol=1e-13)
    np.testing.assert_allclose(sensitivity_coefficients(g, paper_sample.poses, paper_sample.weights), tau, rtol=1e-13)
    assert shares.shape == (23,) and np.all(shares > 0) and shares.sum() == pytest.approx(1.0, abs=1e-14)


def test_eq19_total_and_components(paper_sample):
    g = Geometry.paper()
    comp = pose_error_std(g, paper_sample.poses[:20])
    total = pose_error_std(g, paper_sample.poses[:20], total=True)
    np.testing.assert_allclose(total, np.sqrt(np.sum(comp**2, axis=-1)), rtol=1e-14)
    np.testing.assert_allclose(pose_error_std(g, paper_sample.poses[:20], 2 * g.tolerances), 2 * comp, rtol=1e-14)


def test_linear_std_against_monte_carlo():
    """Eq. (19) per component against Monte Carlo at tolerances / 100 (nearly linear).

    With N samples the relative standard error of a standard deviation is
    1/sqrt(2N); the check is at 4 standard errors.
    """
    g = Geometry.paper()
    poses = Workspace(min_conditioning=0.2).sample(g, 4, rng=5).poses
    lengths = Workspace().reachable(g, poses[:, [2, 4, 5]])[2]
    sigma = g.tolerances / 100
    n = 2000
    rng = np.random.default_rng(11)
    errors = []
    for dE in sigma * rng.standard_normal((n, 23)):
        moved, ok = forward_kinematics(g.perturbed(dE), lengths, poses)
        assert ok.all()
        d = moved - poses
        errors.append(np.c_[d[:, :3], d[:, 4:]])
    mc = np.std(np.array(errors), axis=0, ddof=1)
    linear = pose_error_std(g, poses, sigma)
    rel = np.abs(mc / linear - 1)
    assert np.all(rel[:, :5] < 4 / np.sqrt(2 * n))  # q3 is ~0 at q3 = 0 poses: compared apart
    np.testing.assert_allclose(mc[:, 5], linear[:, 5], rtol=4 / np.sqrt(2 * n), atol=1e-12)


def test_unit_definition_converts_orientation_rows(paper_sample):
    g = Geometry.paper()
    poses = paper_sample.poses[:5]
    T = error_jacobian(g, poses)
    dE = 1e-7 * np.ones(23)
    moved = forward_kinematics(g.perturbed(dE), inverse_kinematics_of(g, poses), poses)[0]
    theta = 2 * quaternion_product(moved[:, 3:], quaternion_conjugate(poses[:, 3:]))[:, 1:]
    np.testing.assert_allclose(angle_from_quaternion_error(poses[:, 3:], (T @ dE)[:, 3:]), theta, rtol=1e-5, atol=1e-15)
    unit = sensitivity_percentages(g, paper_sample.poses, definition="unit", orientation_length=1e-9)
    # with a negligible length only the position rows remain
    pos_only = np.mean(np.linalg.norm(error_jacobian(g, paper_sample.poses)[:, :3], axis=1), axis=0)
    np.testing.assert_allclose(unit, pos_only / pos_only.sum(), rtol=1e-6)


def inverse_kinematics_of(g, poses):
    from ucr3core import inverse_kinematics

    return inverse_kinematics(g, poses)


def test_mirror_symmetry_of_limbs_2_and_3():
    """A workspace grid symmetric under x -> -x gives equal shares to limbs 2 and 3."""
    g = Geometry.paper()
    grid = Workspace().grid(g, n_z=6, n_q=24)
    shares = sensitivity_percentages(g, grid.poses, grid.weights)
    for part in ("r", "a_x", "a_y", "a_z", "A_x", "A_y", "A_z"):
        n2 = part.replace("_", "2_") if "_" in part else part + "2"
        n3 = part.replace("_", "3_") if "_" in part else part + "3"
        assert shares[IDX[n2]] == pytest.approx(shares[IDX[n3]], rel=1e-9), part


def test_paper_claims(paper_sample):
    """Section 3.1: drive limbs and A_iz dominate; platform joints and L_OE have less."""
    g = Geometry.paper()
    shares = dict(zip(PARAM_NAMES, sensitivity_percentages(g, paper_sample.poses, paper_sample.weights)))
    big = [shares[n] for n in ("r1", "r2", "r3", "A1_z", "A2_z", "A3_z")]
    small = [shares[n] for n in ("L_OE", "a1_z", "a2_z", "a3_z")]
    assert min(big) > max(small)
    assert shares["L_OE"] == min(shares.values())


def test_eta_scan_changes_little():
    scan = sensitivity_vs_eta([1.1, 1.36, 1.8], n_poses=256)
    assert scan.percentages.shape == (3, 23)
    np.testing.assert_allclose(scan.percentages.sum(axis=1), 1.0)
    assert np.max(np.abs(scan.percentages - scan.percentages[1])) < 0.02  # shares move by < 2 points
    assert np.all(scan.volume > 0) and np.all(scan.mean_std > 0)


def test_bad_arguments(paper_sample):
    g = Geometry.paper()
    with pytest.raises(ValueError, match="'definition' parameter must be one of"):
        sensitivity_percentages(g, paper_sample.poses, definition="si")
    with pytest.raises(ValueError, match="'weights' argument must be 512"):
        sensitivity_percentages(g, paper_sample.poses, np.ones(3))
    with pytest.raises(ValueError, match=r"'poses' argument must have shape \(M, 7\)"):
        sensitivity_percentages(g, paper_sample.poses[0])
    with pytest.raises(ValueError, match="'tolerances' argument must have shape"):
        pose_error_std(g, paper_sample.poses, np.ones(5))
