import numpy as np
import pytest

from ucr3core import PAPER_ERRORS, PARAM_NAMES, TOLERANCES, Geometry, vector_from_names

S3 = np.sqrt(3)


def test_param_names_follow_eq13():
    assert len(PARAM_NAMES) == 23
    assert PARAM_NAMES[:9] == ("L_OE", "L_m", "r1", "a1_x", "a1_y", "a1_z", "A1_x", "A1_y", "A1_z")
    assert PARAM_NAMES[9] == "r2" and PARAM_NAMES[16] == "r3" and PARAM_NAMES[-1] == "A3_z"
    np.testing.assert_array_equal(TOLERANCES[[0, 1, 2, 9, 16]], [0.1, 0.1, 0.05, 0.05, 0.05])
    assert np.all(np.delete(TOLERANCES, [0, 1, 2, 9, 16]) == 0.08)


def test_table1_nominal_geometry():
    g = Geometry.paper()
    assert g.eta == pytest.approx(1.36) and g.is_nominal
    np.testing.assert_allclose(g.base_joints, [[0, 68, 0], [34 * S3, -34, 0], [-34 * S3, -34, 0]], atol=1e-13)
    np.testing.assert_allclose(g.platform_joints, [[0, 50, 0], [25 * S3, -25, 0], [-25 * S3, -25, 0]], atol=1e-13)
    np.testing.assert_allclose(g.axes, [[-1, 0, 0], [0.5, S3 / 2, 0], [0.5, -S3 / 2, 0]], atol=1e-15)
    assert g.L_OE == 220.0
    # eta scales the base, keeps the platform
    g2 = Geometry.paper(2.0)
    np.testing.assert_allclose(np.linalg.norm(g2.base_joints, axis=1), 100.0)
    np.testing.assert_allclose(g2.platform_joints, g.platform_joints)


def test_perturbed_places_every_error():
    g = Geometry.paper()
    for k, name in enumerate(PARAM_NAMES):
        dE = np.zeros(23)
        dE[k] = 0.01
        p = g.perturbed(dE)
        dA, da = p.base_joints - g.base_joints, p.platform_joints - g.platform_joints
        dr, dL = p.length_offsets - g.length_offsets, p.L_OE - g.L_OE
        if name == "L_OE":
            assert dL == pytest.approx(0.01) and not dA.any() and not da.any()
        elif name == "L_m":  # side error: radius changes by 0.01 / sqrt(3), radially
            np.testing.assert_allclose(np.linalg.norm(p.platform_joints, axis=1), 50 + 0.01 / S3)
        elif name[0] == "r":
            assert dr[int(name[1]) - 1] == pytest.approx(0.01) and np.count_nonzero(dr) == 1
        else:
            limb, axis = int(name[1]) - 1, "xyz".index(name[-1])
            moved = dA if name[0] == "A" else da
            expected = np.zeros((3, 3))
            expected[limb, axis] = 0.01
            np.testing.assert_allclose(moved, expected, atol=1e-14)
    # perturbed accumulates, nominal() resets
    p = g.perturbed(PAPER_ERRORS).perturbed(PAPER_ERRORS)
    np.testing.assert_allclose(p.errors, 2 * PAPER_ERRORS)
    assert p.nominal() == g


def test_dict_round_trip_and_names():
    g = Geometry.paper(1.8).perturbed(PAPER_ERRORS)
    assert Geometry.from_dict(g.to_dict()) == g
    assert vector_from_names({"r1": 0.5}, default=np.zeros(23))[2] == 0.5
    with pytest.raises(ValueError, match="unknown parameter names \\['r9'\\]"):
        vector_from_names({"r9": 1.0}, default=np.zeros(23))


@pytest.mark.parametrize("eta", [0.2, 7.0, np.nan, "big"])
def test_eta_out_of_range(eta):
    with pytest.raises(ValueError, match="'eta' parameter must be"):
        Geometry.paper(eta)


def test_bad_error_vector():
    with pytest.raises(ValueError, match=r"'dE' argument must have shape \(23,\).*got \(22,\)"):
        Geometry.paper().perturbed(np.zeros(22))
    with pytest.raises(ValueError, match="'dE' argument must be finite"):
        Geometry.paper().perturbed(np.full(23, np.inf))
