"""The paper's claims and the report's findings are predicates over evidence:
each is fed evidence that makes it hold and evidence that makes it fail."""

import numpy as np
import pandas as pd
import pytest

from pipeline.paper import claims as C
from ucr3core import PARAM_NAMES


def shares(**overrides):
    """Shares (23,) summing to 1: every parameter equal, then the overrides (as weights)."""
    w = pd.Series(1.0, index=list(PARAM_NAMES))
    for name, value in overrides.items():
        w[name] = value
    return w / w.sum()


def frames(s, grid=None, fig4=None):
    fig3 = pd.DataFrame({"paper": s})
    fig3_grid = pd.DataFrame({"paper": s if grid is None else grid})
    fig4 = pd.DataFrame([s, s], index=pd.Index([1.0, 2.0], name="eta")) if fig4 is None else fig4
    return fig3, fig3_grid, fig4


LEADERS = {n: 3.0 for n in ("L_m", "r1", "r2", "r3", "A1_z", "A2_z", "A3_z")}


def by_text(claims, start):
    return next(c for c in claims if c.text.startswith(start))


def test_the_paper_shape_of_shares_makes_every_claim_hold():
    s = shares(**LEADERS, L_OE=0.2, **{n: 0.5 for n in PARAM_NAMES if n[0] == "a"})
    claims = C.check_claims(*frames(s))
    assert [c.verdict for c in claims] == ["holds"] * 5
    assert all(c.criterion and c.evidence for c in claims)


def test_symmetry_fails_when_twins_differ_on_the_symmetric_grid():
    s = shares(**LEADERS)
    grid = shares(**LEADERS, A2_x=1.3)
    claim = by_text(C.check_claims(*frames(s, grid=grid)), "Parameters of the symmetrical limbs")
    assert claim.verdict == "does not hold"
    assert C.symmetric_limbs(0.0) == "holds" and C.symmetric_limbs(1e-6) == "does not hold"


@pytest.mark.parametrize(
    "overrides, verdict",
    [
        ({**LEADERS}, "holds"),
        ({**LEADERS, "r1": 0.5}, "partly"),  # r1 falls out of the top 7
        ({**LEADERS, "r1": 0.5, "r2": 0.5, "r3": 0.5}, "does not hold"),
    ],
)
def test_drive_limbs_lead(overrides, verdict):
    claim = by_text(C.check_claims(*frames(shares(**overrides))), "The drive limbs")
    assert claim.verdict == verdict, claim


def test_base_z_errors_lead():
    assert by_text(C.check_claims(*frames(shares(**LEADERS))), "The base-joint errors").verdict == "holds"
    low = {**LEADERS, "A1_z": 0.5, "A2_z": 0.5, "A3_z": 0.5}
    assert by_text(C.check_claims(*frames(shares(**low))), "The base-joint errors").verdict == "does not hold"


def test_platform_errors_trail():
    small = {n: 0.5 for n in PARAM_NAMES if n[0] == "a"}
    assert by_text(C.check_claims(*frames(shares(**LEADERS, L_OE=0.2, **small))), "The platform-joint").verdict == "holds"
    some = {**small, "a1_y": 2.0}
    assert by_text(C.check_claims(*frames(shares(**LEADERS, L_OE=0.2, **some))), "The platform-joint").verdict == "partly"
    big = {n: 5.0 for n in PARAM_NAMES if n[0] == "a"}
    assert by_text(C.check_claims(*frames(shares(L_OE=5.0, **big))), "The platform-joint").verdict == "does not hold"


def test_eta_claim_fails_when_shares_move_and_leaders_change():
    lead = {n: 1.3 for n in LEADERS}
    a = shares(**lead)
    swapped = shares(**{**lead, "r1": 0.95, "a1_x": 1.05})  # r1 leaves the leaders, a1_x joins; nothing moves by 5 points
    moved = shares(**{**lead, "L_m": 8.0})  # the same leaders, but L_m grows by far more than 5 points

    def claim(*rows):
        return by_text(C.check_claims(*frames(a, fig4=pd.DataFrame(list(rows), index=[1.0, 2.0]))), "With the structure scale")

    assert claim(a, a).verdict == "holds"
    assert claim(a, swapped).verdict == "partly" and "not the same parameters" in claim(a, swapped).evidence
    assert claim(a, moved).verdict == "partly"
    assert C.insensitive_to_eta(12.0, False) == "does not hold"


def test_reproduces_is_half_a_unit_of_the_last_printed_decimal():
    assert C.reproduces([1.234], [1.2344], 3)
    assert not C.reproduces([1.234], [1.2346], 3)
    assert not C.reproduces([300.042, 265.307], [278.29, 265.307], 3)


def test_rounding_explains_q0():
    q1, q2 = np.array([-0.15, 0.0]), np.array([0.55, 0.7])
    exact = np.sqrt(1 - q1**2 - q2**2)
    assert C.rounding_explains_q0(np.round(exact, 3), q1, q2).all()
    assert C.rounding_explains_q0(np.array([0.823, 0.714]), q1, q2).all()  # Table 2 groups 2 and 1
    assert not C.rounding_explains_q0(np.array([0.80, 0.60]), q1, q2).any()


def test_grown_parameters_and_the_null_combinations():
    before = pd.Series({"L_OE": 0.1, "a1_z": 0.05, "r1": 0.05})
    combos = [{"L_OE": 0.5, "a1_z": 0.5}]
    grown, explained = C.grown_are_unidentifiable(before, pd.Series({"L_OE": 0.0, "a1_z": 0.2, "r1": 0.0}), combos)
    assert grown == ["a1_z"] and explained
    grown, explained = C.grown_are_unidentifiable(before, pd.Series({"L_OE": 0.0, "a1_z": 0.0, "r1": 0.3}), combos)
    assert grown == ["r1"] and not explained


def test_all_or_some():
    assert C.all_or_some([True, True]) == "holds"
    assert C.all_or_some([True, False]) == "partly"
    assert C.all_or_some([False, False]) == "does not hold"
