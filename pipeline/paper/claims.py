"""The paper's statements, checked: each verdict is what a predicate returns
for its evidence, never a literal.

Two kinds of check:

* the paper's five qualitative **claims** (Section 3.1 and the conclusions):
  :func:`check_claims` builds their evidence from Fig. 3 and Fig. 4 and
  returns :class:`Claim` objects whose ``verdict`` comes from one predicate
  each (:func:`symmetric_limbs`, :func:`leading`, :func:`trailing`,
  :func:`insensitive_to_eta`), with the criterion written beside it;
* **findings** of the reproduction that the report states as results
  (columns that reproduce, parameters that grow in the calibration, ...):
  small functions over the computed numbers, which the report's template
  turns into prose.

Every predicate has tests that feed it evidence that must fail.
"""

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pandas as pd

from ucr3core import N_PARAMS, PARAM_NAMES

Verdict = Literal["holds", "partly", "does not hold"]
HOLDS: Verdict = "holds"
PARTLY: Verdict = "partly"
FAILS: Verdict = "does not hold"

#: A share "leads" (the paper: "greater sensitivity percentages") when it ranks
#: in the top third of the 23 shares.
LEADING_RANK = N_PARAMS // 3
#: Largest relative difference between a limb-2 share and its limb-3 twin on a
#: grid symmetric under x -> -x that still counts as the exact symmetry (rounding).
SYMMETRY_TOL = 1e-9
#: Largest change of a share over the eta scan (percentage points) that is not
#: "obvious" (the paper: "do not change obviously").
OBVIOUS_CHANGE = 5.0


@dataclass(frozen=True)
class Claim:
    """One statement of the paper, checked.

    Attributes
    ----------
    text : str
        The statement.
    verdict : {"holds", "partly", "does not hold"}
        What the claim's predicate returned for ``evidence``.
    criterion : str
        The predicate, in words.
    evidence : str
        The numbers it was applied to.
    """

    text: str
    verdict: Verdict
    criterion: str
    evidence: str


def all_or_some(flags) -> Verdict:
    """``holds`` when every flag is true, ``partly`` when some are, ``does not hold`` when none."""
    flags = np.asarray(flags, dtype=bool)
    return HOLDS if flags.all() else PARTLY if flags.any() else FAILS


def ranks(shares: pd.Series) -> pd.Series:
    """Rank of each share, 1 the largest."""
    return shares.rank(ascending=False, method="min").astype(int)


def limb_pairs() -> list[tuple[str, str]]:
    """The limb-2 parameters and their limb-3 twins (mirror images under x -> -x)."""
    parts = ("r{}", "a{}_x", "a{}_y", "a{}_z", "A{}_x", "A{}_y", "A{}_z")
    return [(p.format(2), p.format(3)) for p in parts]


def asymmetry(shares: pd.Series) -> float:
    """Largest relative difference between a limb-2 share and its limb-3 twin."""
    return max(abs(shares[a] / shares[b] - 1) for a, b in limb_pairs())


# --------------------------------------------------------------------------- predicates
def symmetric_limbs(grid_asymmetry: float) -> Verdict:
    """Limbs 2 and 3 have the same effect when their shares agree to rounding on a symmetric grid."""
    return HOLDS if grid_asymmetry <= SYMMETRY_TOL else FAILS


def leading(shares: pd.Series, names) -> Verdict:
    """Every parameter of ``names`` ranks in the top :data:`LEADING_RANK` (holds), some do (partly), none (does not hold)."""
    return all_or_some(ranks(shares)[list(names)] <= LEADING_RANK)


def trailing(shares: pd.Series, names) -> Verdict:
    """Every parameter of ``names`` is below the mean share (holds), some are (partly), none (does not hold)."""
    return all_or_some(shares[list(names)] < 1.0 / len(shares))


def insensitive_to_eta(largest_change: float, same_leaders: bool) -> Verdict:
    """No share moves by :data:`OBVIOUS_CHANGE` points or more and the leading set stays
    the same (holds); one of the two (partly); neither (does not hold)."""
    return all_or_some([largest_change < OBVIOUS_CHANGE, same_leaders])


# --------------------------------------------------------------------------- the five claims
def _pct(values) -> str:
    return ", ".join(f"{v:.2%}" for v in values)


def check_claims(fig3: pd.DataFrame, fig3_grid: pd.DataFrame, fig4: pd.DataFrame) -> list[Claim]:
    """The qualitative statements of Section 3.1 and of the conclusions, checked.

    Parameters
    ----------
    fig3, fig3_grid : DataFrame
        Shares (column ``"paper"``, indexed by parameter) over the Sobol sample
        and over a grid symmetric under x -> -x.
    fig4 : DataFrame
        Shares (paper definition) against eta: one row per eta, one column per parameter.
    """
    s = fig3["paper"]
    mean = 1 / len(s)
    rank = ranks(s)
    top = f"the top {LEADING_RANK} of {len(s)} shares"
    claims = []

    grid_sym, sample_sym = asymmetry(fig3_grid["paper"]), asymmetry(s)
    claims.append(
        Claim(
            "Parameters of the symmetrical limbs 2 and 3 (A2, a2 against A3, a3) have similar effect",
            symmetric_limbs(grid_sym),
            f"on a grid symmetric under x -> -x every limb-2 share equals its limb-3 twin to {SYMMETRY_TOL:g} (relative)",
            f"largest relative difference between a limb-2 share and its limb-3 twin: {grid_sym:.1e} on the symmetric grid, "
            f"{sample_sym:.1%} on the Sobol sample (sampling noise)",
        )
    )

    r = ["r1", "r2", "r3"]
    claims.append(
        Claim(
            "The drive limbs (actuator errors r_i) have greater sensitivity percentages",
            leading(s, r),
            f"r1, r2 and r3 all rank in {top}",
            f"r1, r2, r3: {_pct(s[r])} against a mean share of {mean:.2%}; ranks {', '.join(str(rank[n]) for n in r)} of {len(s)}",
        )
    )

    az = ["A1_z", "A2_z", "A3_z"]
    in_plane = s[[n for n in PARAM_NAMES if n[0] == "A" and n[-1] != "z"]]
    claims.append(
        Claim(
            "The base-joint errors along Z (A_iz) have greater sensitivity percentages and must be controlled",
            leading(s, az),
            f"A1_z, A2_z and A3_z all rank in {top}",
            f"A1_z, A2_z, A3_z: {_pct(s[az])}; ranks {', '.join(str(rank[n]) for n in az)} of {len(s)} "
            f"(the in-plane base errors A_ix, A_iy: {in_plane.min():.2%} to {in_plane.max():.2%})",
        )
    )

    platform = [n for n in PARAM_NAMES if n[0] == "a"]
    small = ["L_OE", *platform]
    a = s[platform]
    above = [n for n in small if s[n] >= mean]
    largest = s.idxmax()
    claims.append(
        Claim(
            "The platform-joint errors (a_i) and the end-effector error (L_O'E) have less sensitivity percentages",
            trailing(s, small),
            f"L_O'E and all nine a_i components are below the mean share ({mean:.2%})",
            f"L_O'E: {s['L_OE']:.2%} (rank {rank['L_OE']}); a_iz: {a.filter(like='_z').min():.2%} to {a.filter(like='_z').max():.2%}; "
            f"in-plane a_ix, a_iy: {a.drop(a.filter(like='_z').index).min():.2%} to {a.drop(a.filter(like='_z').index).max():.2%}; "
            f"{len(above)} of {len(small)} at or above the mean ({', '.join(above) or 'none'}). "
            f"The largest share of all is {largest} ({s[largest]:.2%}, rank 1){', which the paper does not mention' if largest == 'L_m' else ''}",
        )
    )

    change = 100 * (fig4.max() - fig4.min())
    leaders = [frozenset(row.nlargest(LEADING_RANK).index) for _, row in fig4.iterrows()]
    same = all(t == leaders[0] for t in leaders)
    claims.append(
        Claim(
            "With the structure scale eta the sensitivity percentages do not change obviously (Fig. 4)",
            insensitive_to_eta(float(change.max()), same),
            f"no share moves by {OBVIOUS_CHANGE:g} percentage points or more over the scan, and the {LEADING_RANK} largest shares "
            "are the same parameters at every eta",
            f"over eta = {fig4.index.min():g} to {fig4.index.max():g}, each in its own reachable workspace, the largest change is "
            f"{change.max():.2f} points ({change.idxmax()}); the {LEADING_RANK} largest shares are "
            + (f"the same parameters at every eta ({', '.join(sorted(leaders[0]))})" if same else "not the same parameters at every eta"),
        )
    )
    return claims


# --------------------------------------------------------------------------- findings of the reproduction
def reproduces(printed, computed, decimals: int) -> bool:
    """Whether every computed value rounds to the printed one (within half a unit of the last printed decimal)."""
    return bool(np.all(np.abs(np.asarray(printed, float) - np.asarray(computed, float)) <= 0.5 * 10.0**-decimals + 1e-9))


def rounding_explains_q0(printed_q0, q1, q2, decimals_q=2, decimals_q0=3) -> np.ndarray:
    """Per group: whether some ``(q1, q2)`` that round to the printed ones give a
    ``q0 = sqrt(1 - q1^2 - q2^2)`` that rounds to the printed ``q0``."""
    h = 0.5 * 10.0**-decimals_q
    q1, q2 = np.abs(np.asarray(q1, float)), np.abs(np.asarray(q2, float))
    s_min = np.maximum(q1 - h, 0) ** 2 + np.maximum(q2 - h, 0) ** 2
    s_max = (q1 + h) ** 2 + (q2 + h) ** 2
    lo, hi = np.sqrt(np.clip(1 - s_max, 0, None)), np.sqrt(1 - s_min)
    tol = 0.5 * 10.0**-decimals_q0
    printed_q0 = np.asarray(printed_q0, float)
    return (printed_q0 >= lo - tol) & (printed_q0 <= hi + tol)


def in_null_combinations(null_combinations) -> list:
    """The parameters that take part in any of ``null_combinations`` (``[{name: coefficient}]``,
    :attr:`ucr3core.Identifiability.null_combinations`), in eq. (13) order."""
    involved = {n for combo in null_combinations for n, v in combo.items() if abs(v) > 1e-12}
    return [n for n in PARAM_NAMES if n in involved]


def grown_are_unidentifiable(before: pd.Series, after: pd.Series, null_combinations) -> tuple[list, bool]:
    """The parameters whose error grew in a calibration, and whether every one of
    them takes part in a combination that no pose set identifies."""
    grown = [n for n in before.index if abs(after[n]) > abs(before[n])]
    involved = set(in_null_combinations(null_combinations))
    return grown, all(n in involved for n in grown)


def same_ranking(a: pd.Series, b: pd.Series, top: int = LEADING_RANK) -> bool:
    """Whether two sets of shares have the same ``top`` parameters."""
    return set(a.nlargest(top).index) == set(b.nlargest(top).index)
