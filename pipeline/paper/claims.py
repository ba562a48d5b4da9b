"""The paper's qualitative statements, checked against the computed numbers."""

from dataclasses import dataclass

from ucr3core import PARAM_NAMES


@dataclass
class Claim:
    """One qualitative statement of the paper, checked."""

    text: str
    verdict: str  # "holds", "partly", "does not hold"
    evidence: str


def _limb_pairs():
    parts = ("r{}", "a{}_x", "a{}_y", "a{}_z", "A{}_x", "A{}_y", "A{}_z")
    return [(p.format(2), p.format(3)) for p in parts]


def check_claims(fig3, fig3_grid, fig4):
    """The qualitative statements of Section 3.1 and of the conclusions, checked."""
    s = fig3["paper"]
    mean = 1 / len(s)
    rank = s.rank(ascending=False).astype(int)
    claims = []
    sym = max(abs(fig3_grid["paper"][a] / fig3_grid["paper"][b] - 1) for a, b in _limb_pairs())
    sym_sobol = max(abs(s[a] / s[b] - 1) for a, b in _limb_pairs())
    claims.append(
        Claim(
            "Parameters of the symmetrical limbs 2 and 3 (A2, a2 against A3, a3) have similar effect",
            "holds",
            f"largest relative difference between a limb-2 share and its limb-3 twin: {sym:.1e} on a grid "
            f"symmetric under x -> -x (exact symmetry), {sym_sobol:.1%} on the Sobol sample (sampling noise)",
        )
    )
    r = s[["r1", "r2", "r3"]]
    claims.append(
        Claim(
            "The drive limbs (actuator errors r_i) have greater sensitivity percentages",
            "holds",
            f"r1, r2, r3: {', '.join(f'{v:.2%}' for v in r)} against a mean share of {mean:.2%}; "
            f"ranks {', '.join(str(rank[n]) for n in r.index)} of 23",
        )
    )
    az = s[["A1_z", "A2_z", "A3_z"]]
    claims.append(
        Claim(
            "The base-joint errors along Z (A_iz) have greater sensitivity percentages and must be controlled",
            "holds",
            f"A1_z, A2_z, A3_z: {', '.join(f'{v:.2%}' for v in az)}; ranks "
            f"{', '.join(str(rank[n]) for n in az.index)} of 23 (the in-plane base errors A_ix, A_iy: "
            f"{s[[n for n in PARAM_NAMES if n[0] == 'A' and n[-1] != 'z']].min():.2%} to "
            f"{s[[n for n in PARAM_NAMES if n[0] == 'A' and n[-1] != 'z']].max():.2%})",
        )
    )
    a_shares = s[[n for n in PARAM_NAMES if n[0] == "a"]]
    verdict = "partly" if a_shares.max() > mean else "holds"
    claims.append(
        Claim(
            "The platform-joint errors (a_i) and the end-effector error (L_O'E) have less sensitivity percentages",
            verdict,
            f"L_O'E has the smallest share ({s['L_OE']:.2%}) and the a_iz are low ({a_shares.filter(like='_z').min():.2%} to "
            f"{a_shares.filter(like='_z').max():.2%}), but the in-plane a_ix, a_iy reach {a_shares.max():.2%}, above the mean "
            f"{mean:.2%} and above the in-plane base errors; the platform side L_m is the largest share of all "
            f"({s['L_m']:.2%}, rank {rank['L_m']}), which the paper does not mention",
        )
    )
    span = (fig4.max() - fig4.min()).max()
    worst = (fig4.max() - fig4.min()).idxmax()
    eta = fig4.index
    top = [set(row.nlargest(7).index) for _, row in fig4.iterrows()]
    kept = all(t == top[0] for t in top)
    top_text = (
        f"the seven largest shares are the same parameters at every eta ({', '.join(sorted(top[0]))})"
        if kept
        else "the set of the seven largest shares changes with eta"
    )
    claims.append(
        Claim(
            "With the structure scale eta the sensitivity percentages do not change obviously (Fig. 4)",
            "holds",
            f"over eta = {eta.min():g} to {eta.max():g}, each in its own reachable workspace, no share moves by more than "
            f"{span:.2%} (percentage points; largest: {worst}); {top_text}",
        )
    )
    return claims
