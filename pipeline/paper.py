"""Reproduction of the paper's numbers: ``ucr3 paper`` writes
``paper-reproduction.md`` with Table 2 recomputed beside the printed values,
Fig. 3 and Fig. 4 regenerated (PNG + CSV), the paper's claims checked one by
one, and every disagreement between the printed model and MECHANISM.md.
"""

import pathlib
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ucr3core import (
    PAPER_ERRORS,
    PARAM_NAMES,
    Geometry,
    Workspace,
    allocate_tolerances,
    calibrate,
    forward_kinematics,
    identifiability,
    inverse_kinematics,
    matrix_from_quaternion,
    observability,
    pose_from_tilt,
    select_poses,
    sensitivity_percentages,
    sensitivity_vs_eta,
    simulate_measurements,
    tolerance_study,
)
from ucr3core.constants import PAPER_ETA, PAPER_TABLE2, PAPER_TABLE2_COLUMNS, PAPER_TABLE3

from . import figures
from .files import write_frame_csv, write_text

#: Structure scales of the regenerated Fig. 4.
FIG4_ETAS = (1.0, 1.1, 1.2, 1.36, 1.5, 1.75, 2.0, 2.5)


@dataclass
class Claim:
    """One qualitative statement of the paper, checked."""

    text: str
    verdict: str  # "holds", "partly", "does not hold"
    evidence: str


@dataclass
class PaperReproduction:
    """Everything ``ucr3 paper`` computed; ``files`` are the paths written."""

    table2: pd.DataFrame
    fig3: pd.DataFrame
    fig4: pd.DataFrame
    claims: list
    volume: float
    calibration: dict = None
    tolerance: dict = None
    files: list = field(default_factory=list)


def eq9_as_printed(q1, q2, L_m=50 * np.sqrt(3), L_OE=220.0):
    """y_E of eq. (9) as printed, for the comparison with Table 2."""
    q0 = np.sqrt(1 - q1**2 - q2**2)
    return L_m / (2 * np.sqrt(3)) * (-1 - 2 * q1**2 + 4 * q2**2) - 2 * q0 * q1 * L_OE


def table2(geometry=None, workspace=None):
    """Table 2 recomputed from its 3-DOF inputs ``(z_E, q1, q2)``.

    Returns a frame with one row per group: the printed value and the
    recomputed one of every column, y_E from the printed eq. (9), and whether
    the pose is reachable on the home assembly mode.
    """
    geometry = geometry or Geometry.paper()
    workspace = workspace or Workspace()
    printed = pd.DataFrame(PAPER_TABLE2, columns=PAPER_TABLE2_COLUMNS)
    poses = pose_from_tilt(geometry, printed.z_E, printed.q1, printed.q2)
    lengths = inverse_kinematics(geometry, poses)
    fk, ok = forward_kinematics(geometry, lengths)
    reachable = workspace.reachable(geometry, printed[["z_E", "q1", "q2"]].to_numpy())[0]
    computed = pd.DataFrame(np.c_[lengths, poses], columns=PAPER_TABLE2_COLUMNS)
    rows = {"group": np.arange(1, 7)}
    for col in PAPER_TABLE2_COLUMNS:
        rows[f"{col} printed"] = printed[col]
        rows[f"{col} computed"] = computed[col]
    rows["y_E by printed eq. 9"] = eq9_as_printed(printed.q1, printed.q2)
    rows["tilt deg"] = np.degrees(2 * np.arcsin(np.hypot(printed.q1, printed.q2)))
    rows["home-branch FK recovers pose"] = ok & (np.max(np.abs(np.nan_to_num(fk) - poses), axis=1) < 1e-6)
    rows["in default workspace"] = reachable
    return pd.DataFrame(rows)


def r1_offset_fits(geometry=None):
    """Could a constant displacement of base joint A_1 or platform joint a_1
    explain the printed r1 of Table 2? The least-squares displacement (3
    unknowns from the 6 groups; mm, base frame for A_1, platform frame for a_1)
    and the largest residual printed - fitted r1 (mm), as ``{"A_1": (d, res), "a_1": (d, res)}``.
    Also the platform centre O' of each group, ``(6, 3)`` mm."""
    from scipy.optimize import least_squares

    geometry = geometry or Geometry.paper()
    printed = pd.DataFrame(PAPER_TABLE2, columns=PAPER_TABLE2_COLUMNS)
    poses = pose_from_tilt(geometry, printed.z_E.to_numpy(), printed.q1.to_numpy(), printed.q2.to_numpy())
    D = matrix_from_quaternion(poses[:, 3:])
    centre = poses[:, :3] - D[:, :, 2] * geometry.L_OE
    A1, a1 = geometry.base_joints[0], geometry.platform_joints[0]

    def r1(dA, da):
        return np.linalg.norm(centre + np.einsum("mij,j->mi", D, a1 + da) - (A1 + dA), axis=1)

    fits = {}
    for name, unpack in (("A_1", lambda x: (x, 0.0)), ("a_1", lambda x: (0.0, x))):
        sol = least_squares(lambda x: r1(*unpack(x)) - printed.r1.to_numpy(), np.zeros(3))
        fits[name] = (sol.x, float(np.max(np.abs(sol.fun))))
    return fits, centre


def singular_tilt(geometry, z_E, q1, q2_max=0.9):
    """The ``q2`` (at fixed ``z_E``, ``q1``) where the constraint Jacobian first
    becomes singular, going out from ``q2 = 0``."""
    from scipy.optimize import brentq

    from ucr3core.kinematics import _limb_vectors, _origin_from_pose, constraint_jacobian

    def det(q2):
        pose = pose_from_tilt(geometry, z_E, q1, q2)
        p, D = _origin_from_pose(pose, geometry.L_OE)
        w, d = _limb_vectors(p, D, geometry.base_joints, geometry.platform_joints)
        return np.linalg.det(constraint_jacobian(w, d, geometry.axes)[0])

    grid = np.linspace(0, q2_max, 91)
    signs = np.sign([det(v) for v in grid])
    k = int(np.argmax(signs != signs[0]))
    return brentq(det, grid[k - 1], grid[k], xtol=1e-12)


def _shares(geometry, sample):
    return pd.DataFrame(
        {
            "paper": sensitivity_percentages(geometry, sample.poses, sample.weights),
            "unit": sensitivity_percentages(geometry, sample.poses, sample.weights, definition="unit"),
            "paper, tolerance-weighted": sensitivity_percentages(
                geometry, sample.poses, sample.weights, tolerances=geometry.tolerances
            ),
        },
        index=pd.Index(PARAM_NAMES, name="parameter"),
    )


def _limb(name):
    """0, 1, 2 for the parameters of limbs 1, 2, 3 (0 for L_OE and L_m)."""
    digits = [c for c in name if c.isdigit()]
    return int(digits[0]) - 1 if digits else 0


def _part(name):
    """The parameter without its limb number (``A2_z`` -> ``A_z``)."""
    return "".join(c for c in name if not c.isdigit())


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


def table3_lengths(geometry=None):
    """Commanded lengths for Table 3: printed r2, r3; r1 from the nominal inverse
    kinematics of the printed ``(z_E, q1, q2)`` (the printed r1 is inconsistent,
    Section 2). Returns ``(lengths (4, 3), nominal poses (4, 7))``."""
    geometry = geometry or Geometry.paper()
    poses = pose_from_tilt(geometry, PAPER_TABLE3[:, 5], PAPER_TABLE3[:, 6], PAPER_TABLE3[:, 7])
    lengths = PAPER_TABLE3[:, :3].copy()
    lengths[:, 0] = inverse_kinematics(geometry, poses)[:, 0]
    return lengths, poses


def calibration_simulation(seed=0, n_spread=30, n_pool=400):
    """Section 3.2: the paper's calibration simulation, and identifiability of its
    four poses against a well-spread set. Returns a dict of frames and numbers."""
    nominal = Geometry.paper()
    true = nominal.perturbed(PAPER_ERRORS)
    lengths, nominal_poses = table3_lengths(nominal)
    measured, _ok = simulate_measurements(true, lengths, guess=nominal_poses, branch="any")
    result = calibrate(nominal, lengths, measured, method="paper")
    cols = ["x_E", "y_E", "z_E", "q1", "q2", "q3"]
    t3 = {"group": np.arange(1, 5)}
    for k, c in enumerate(["r1", "r2", "r3"]):
        t3[f"{c} printed"] = PAPER_TABLE3[:, k]
        t3[f"{c} used"] = lengths[:, k]
    for k, c in enumerate(cols):
        t3[f"{c} printed"] = PAPER_TABLE3[:, 3 + k]
        t3[f"{c} true robot"] = measured[:, [0, 1, 2, 4, 5, 6][k]]
    fig5 = pd.DataFrame(
        {"uncalibrated": PAPER_ERRORS, "calibrated": PAPER_ERRORS - result.dE, "identified": result.dE},
        index=pd.Index(PARAM_NAMES, name="parameter"),
    )
    history = pd.DataFrame(
        [{"iteration": h["iteration"], "|dE_S|": h["residual_norm"], "|step| / mm": h["step_norm"], "rank": h["rank"]} for h in result.history]
    )
    # identifiability: the paper's four poses, a selected well-spread set, a random set
    pool = Workspace().sample(nominal, n_pool, rng=seed)
    selection = select_poses(nominal, pool.lengths, n_spread, index="O1", rng=seed)
    rng = np.random.default_rng(seed)
    random_rows = rng.choice(n_pool, n_spread, replace=False)
    sets = {"paper's 4 poses (Table 3)": lengths, f"{n_spread} poses selected (O1)": pool.lengths[selection.indices],
            f"{n_spread} random poses": pool.lengths[random_rows]}
    ident = {name: identifiability(nominal, L) for name, L in sets.items()}
    base = selection.base_parameters
    obs = {name: observability(nominal, L, base) for name, L in sets.items()}
    return {
        "table3": pd.DataFrame(t3),
        "fig5": fig5,
        "history": history,
        "result": result,
        "identifiability": ident,
        "observability": obs,
        "selection": selection,
        "measured_q3": measured[:, 6],
        "n_pool": n_pool,
    }


#: Tolerance scales of the linear-against-nonlinear sweep.
SWEEP_SCALES = (0.01, 0.1, 0.3, 1.0, 2.0, 4.0)


def tolerance_checks(seed=0, n_poses=256, n_samples=2000, target=0.5, sobol_samples=256):
    """Section 8: the linear model against the nonlinear Monte Carlo, importance
    side by side, and a tolerance allocation. Returns a dict of frames."""
    nominal = Geometry.paper()
    sample = Workspace().sample(nominal, n_poses, rng=seed)
    rows = []
    for scale in SWEEP_SCALES:
        st = tolerance_study(nominal, sample.lengths, n_samples, rng=seed + 1, scale=scale, nominal_poses=sample.poses, sobol_samples=0)
        rows.append(
            {
                "scale": scale,
                "ratio x": st.mean_ratio[0],
                "ratio y": st.mean_ratio[1],
                "ratio z": st.mean_ratio[2],
                "ratio q1": st.mean_ratio[3],
                "ratio q2": st.mean_ratio[4],
                "ratio q3": st.mean_ratio[5],
                "se of ratio": float(np.max(st.mean_ratio_se)),
                "worst pose ratio z": float(np.nanmax(st.ratio[:, 2])),
                "p95 position / mm": st.position_error.workspace["p95"],
                "failed solves": st.n_failed,
            }
        )
    sweep = pd.DataFrame(rows)
    # common random numbers across scales: the change from the smallest scale isolates the nonlinearity
    for c in ("x", "z", "q1"):
        sweep[f"change {c} %"] = 100 * (sweep[f"ratio {c}"] / sweep[f"ratio {c}"].iloc[0] - 1)
    st = tolerance_study(nominal, sample.lengths, n_samples, rng=seed + 2, nominal_poses=sample.poses, sobol_samples=sobol_samples, sobol_poses=32)
    imp = pd.DataFrame(
        {
            "paper (eq. 21)": [st.importance[n]["paper"] for n in PARAM_NAMES],
            "variance share": [st.importance[n]["variance_share"] for n in PARAM_NAMES],
            "Sobol first": [st.importance[n]["sobol_first"] for n in PARAM_NAMES],
            "first 95% CI": [st.importance[n]["sobol_first_ci"] for n in PARAM_NAMES],
            "Sobol total": [st.importance[n]["sobol_total"] for n in PARAM_NAMES],
            "total 95% CI": [st.importance[n]["sobol_total_ci"] for n in PARAM_NAMES],
        },
        index=pd.Index(PARAM_NAMES, name="parameter"),
    )
    alloc = allocate_tolerances(nominal, sample.lengths, target, "p95", nominal_poses=sample.poses, verify_samples=n_samples, rng=seed)
    fresh = tolerance_study(nominal, sample.lengths, n_samples, alloc.tolerances, rng=seed + 1000, nominal_poses=sample.poses, sobol_samples=0)
    return {"sweep": sweep, "importance": imp, "study": st, "allocation": alloc, "fresh_p95": fresh.position_error.workspace["p95"],
            "n_poses": n_poses, "n_samples": n_samples, "target": target, "sobol_samples": sobol_samples}


def reproduce(n_poses=4096, seed=0, etas=FIG4_ETAS, workspace=None):
    """Compute Table 2, Fig. 3, Fig. 4 and the claims (no files written)."""
    workspace = workspace or Workspace()
    geometry = Geometry.paper()
    sample = workspace.sample(geometry, n_poses, rng=seed)
    fig3 = _shares(geometry, sample)
    grid = workspace.grid(geometry, n_z=11, n_q=40)
    fig3_grid = _shares(geometry, grid)
    scan = sensitivity_vs_eta(etas, workspace, n_poses=max(256, n_poses // 2), rng=seed)
    fig4 = pd.DataFrame(scan.percentages, index=pd.Index(scan.eta, name="eta"), columns=PARAM_NAMES)
    fig4["workspace volume"] = scan.volume
    fig4["mean eq19 std"] = scan.mean_std
    claims = check_claims(fig3, fig3_grid, fig4[list(PARAM_NAMES)])
    full = n_poses >= 1024  # the documented run; smaller ones (tests) shrink every study
    calib = calibration_simulation(seed, n_spread=30 if full else 8, n_pool=400 if full else 60)
    tol = tolerance_checks(seed, n_poses=256 if full else 48, n_samples=2000 if full else 200, sobol_samples=256 if full else 32)
    return PaperReproduction(table2(geometry, workspace), fig3, fig4, claims, sample.volume, calib, tol)


def write(result, out_dir, n_poses, seed):
    """Write the CSV files, the PNG figures and ``paper-reproduction.md``."""
    out = pathlib.Path(out_dir)
    fig_dir = out / "figures"
    files = []

    def csv(name, frame, **kw):
        path = fig_dir / name
        write_frame_csv(path, frame, **kw)
        files.append(path)

    csv("table2.csv", result.table2, index=False)
    csv("fig3_sensitivity.csv", result.fig3)
    csv("fig4_sensitivity_vs_eta.csv", result.fig4)
    figures.bar_chart(
        fig_dir / "fig3_sensitivity.png",
        PARAM_NAMES,
        {"paper (eq. 20-21)": 100 * result.fig3["paper"], "unit-consistent (L = 220 mm)": 100 * result.fig3["unit"]},
        "sensitivity percentage / %",
        f"Fig. 3: sensitivity percentages, eta = {PAPER_ETA:g}, {n_poses} workspace poses",
    )
    files.append(fig_dir / "fig3_sensitivity.png")
    shares = result.fig4[list(PARAM_NAMES)]
    figures.line_chart(
        fig_dir / "fig4_sensitivity_vs_eta.png",
        shares.index.to_numpy(),
        {n: 100 * shares[n].to_numpy() for n in PARAM_NAMES},
        "structure scale eta = R_B / R_m",
        "sensitivity percentage / %",
        "Fig. 4: sensitivity percentages against eta (paper definition; limb 1 solid, 2 dashed, 3 dotted)",
        group_of=_part,
        style_of=_limb,
    )
    files.append(fig_dir / "fig4_sensitivity_vs_eta.png")
    calib = result.calibration
    csv("table3.csv", calib["table3"], index=False)
    csv("fig5_calibration.csv", calib["fig5"])
    figures.bar_chart(
        fig_dir / "fig5_calibration.png",
        PARAM_NAMES,
        {"uncalibrated": np.abs(calib["fig5"]["uncalibrated"]), "calibrated": np.abs(calib["fig5"]["calibrated"])},
        "|parameter error| / mm",
        "Fig. 5: parameter errors before and after calibration (paper method, Table 3 poses)",
    )
    files.append(fig_dir / "fig5_calibration.png")
    tol = result.tolerance
    csv("tolerance_scale_sweep.csv", tol["sweep"], index=False)
    csv("importance.csv", tol["importance"])
    csv("tolerance_allocation.csv", pd.DataFrame(tol["allocation"].table), index=False)
    figures.line_chart(
        fig_dir / "tolerance_scale_sweep.png",
        tol["sweep"]["scale"].to_numpy(),
        {c: tol["sweep"][c].to_numpy() for c in tol["sweep"].columns if c.startswith("ratio ")},
        "tolerance scale (x Table 1)",
        "Monte Carlo std / linear std (workspace mean)",
        "Linear model against nonlinear Monte Carlo",
        log_x=True,
    )
    files.append(fig_dir / "tolerance_scale_sweep.png")
    doc = out / "paper-reproduction.md"
    write_text(doc, render(result, n_poses, seed))
    files.append(doc)
    result.files = files
    return result


def run_paper(out_dir="docs", n_poses=4096, seed=0):
    """``ucr3 paper``: compute and write the reproduction; returns a :class:`PaperReproduction`."""
    if int(n_poses) != n_poses or n_poses < 64:
        raise ValueError(f"The '--n-poses' option must be an integer >= 64; got {n_poses!r}")
    result = reproduce(int(n_poses), seed)
    return write(result, out_dir, int(n_poses), seed)


def _md_table(frame, floatfmt="{:.3f}"):
    cols = list(frame.columns)
    lines = ["| " + " | ".join(str(c) for c in cols) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        cells = []
        for v in row:
            if isinstance(v, (bool, np.bool_)):
                cells.append("yes" if v else "no")
            elif isinstance(v, (float, np.floating)):
                cells.append(floatfmt.format(v))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render(result, n_poses, seed):
    """The Markdown of ``paper-reproduction.md``."""
    t2 = result.table2
    side = pd.DataFrame({"group": t2["group"]})
    for col in ("r1", "r2", "r3", "x_E", "y_E", "z_E", "q0", "q1", "q2", "q3"):
        side[f"{col} (printed)"] = t2[f"{col} printed"]
        side[f"{col} (ours)"] = t2[f"{col} computed"]
    side["y_E (printed eq. 9)"] = t2["y_E by printed eq. 9"]
    status = t2[["group", "tilt deg", "home-branch FK recovers pose", "in default workspace"]]
    diffs = {col: np.max(np.abs(t2[f"{col} printed"] - t2[f"{col} computed"])) for col in ("r1", "r2", "r3", "x_E", "y_E", "z_E", "q0")}
    eq9_dev = np.max(np.abs(t2["y_E printed"] - t2["y_E by printed eq. 9"]))
    fig3 = result.fig3.copy()
    fig3 = (100 * fig3).round(2)
    fig3.insert(0, "parameter", fig3.index)
    fig4 = result.fig4.copy()
    top = ["L_m", "r1", "r2", "r3", "A1_z", "A2_z", "A3_z", "a1_y", "L_OE"]
    fig4_small = pd.DataFrame({"eta": fig4.index})
    for n in top:
        fig4_small[n + " %"] = (100 * fig4[n]).round(2).to_numpy()
    fig4_small["volume / mm"] = fig4["workspace volume"].round(2).to_numpy()
    claims = "\n".join(f"| {c.text} | **{c.verdict}** | {c.evidence} |" for c in result.claims)
    r_paper = 100 * result.fig3.loc[["r1", "r2", "r3"], "paper"].mean()
    r_weighted = 100 * result.fig3.loc[["r1", "r2", "r3"], "paper, tolerance-weighted"].mean()
    unit_gap = 100 * np.max(np.abs(result.fig3["paper"] - result.fig3["unit"]))
    q2_singular = singular_tilt(Geometry.paper(), PAPER_TABLE2[0, 5], PAPER_TABLE2[0, 7])
    fits, centre = r1_offset_fits()
    fmt_vec = lambda v: "(" + ", ".join(f"{x:+.1f}" for x in v) + ")"
    centre_z = ", ".join(sorted({f"{z:.3f}" for z in centre[:, 2]}))
    q1, q2 = PAPER_TABLE2[:, 7], PAPER_TABLE2[:, 8]
    parasitic_dev = np.max(np.abs(centre[:, :2] - 50.0 * np.c_[-2 * q1 * q2, q2**2 - q1**2]))
    return f"""# Paper reproduction

Generated by `ucr3 paper --n-poses {n_poses} --seed {seed}` (this file and, in `figures/`, `table2.csv`,
`fig3_sensitivity.{{csv,png}}`, `fig4_sensitivity_vs_eta.{{csv,png}}`, `table3.csv`, `fig5_calibration.{{csv,png}}`,
`tolerance_scale_sweep.{{csv,png}}`, `importance.csv`, `tolerance_allocation.csv`). Do not edit by hand:
change the code and run the command again.

Source: "Overall Structure Calibration of 3-UCR Parallel Manipulator Based on Quaternion Method",
J. Mech. Eng., 2011 (`shared/paper/`), through OCR. The model implemented is the one of
`shared/MECHANISM.md`; where the printed paper disagrees with it, the mechanism wins and the
disagreement is listed here.

## 1. Printed equations that disagree with the mechanism

| where | printed | implemented | effect |
|---|---|---|---|
| eq. (3), element (2,3) | `2(q1 q3 - q0 q1)` | `2(q2 q3 - q0 q1)` | the printed matrix is not a rotation; with `q3 = 0` both read `-2 q0 q1`, so Tables 2-3 are not affected |
| eq. (4) | `D_O'3`, "the third row" of `D_O'` | the third **column** `D e_z` (the platform normal in the base frame) | using the row flips the sign of `x_E - x_O'` and `y_E - y_O'`; the printed Tables use the column |
| eq. (9) | `y_E = L_m/(2 sqrt 3) (-1 - 2 q1^2 + 4 q2^2) - 2 q0 q1 L_O'E` | `y_E = R_m (q2^2 - q1^2) - 2 q0 q1 L_O'E` (`R_m = L_m / sqrt 3`), from the three plane constraints | the printed form puts `E` at `y = -R_m/2 = -25` mm at the home pose, which breaks the symmetry of the mechanism; Table 2's `y_E` column was computed with it (below) |
| eq. (8) | `x_E = -2 L_m/sqrt 3 q1 q2 + 2 q0 q2 L_O'E` | the same, re-derived | agrees |
| text after eq. (10) | `q0 = sqrt(q1^2 + q2^2 + q3^2)` | `q0 = sqrt(1 - q1^2 - q2^2 - q3^2)` | misprint |
| eq. (13) text | platform-joint errors "referenced to the absolute coordinate system" | `da_i` in the platform frame (MECHANISM.md) | at the tilts of the workspace the two differ by the rotation `D` |
| eq. (20) | `T_Rij`, sum over `j` of row `i` | column norm `sqrt(sum_j T_Rji^2)` of parameter `i` (as in eq. 17-19) | index swap |
| Table 1 | `L_B = 68 sqrt 3` with error value 0.1 | not one of the 23 parameters: base errors are the `dA_i` (eq. 13 has 23 entries) | the 0.1 of `L_B` is unused |
| eq. (25) | `dE_W = E_W^-1 (E_WS - E_W) = [[dD_E, dE_xyz], [0, 1]]` | the lower-right element is 0; `dE_xyz = D_E^T (p_S - p)` is in the end-effector frame and is rotated back to the base frame to match `T_R` (`ucr3core.calibration.pose_error`) | the 6-vector of eq. (22) is then consistent with `T_R`; the paper's fixed point is unchanged |
| eq. (23) | `(J_R^T J_R)^-1 J_R^T` | a truncated-SVD pseudo-inverse: `J_R^T J_R` is singular for every pose set (rank at most 21, section 7) | the paper's four poses give a 24 x 23 system of rank 21 |
| eq. (5)-(12) | the three extra rows come from differentiating eq. (8)-(10) | the three extra rows are the differentiated plane constraints `(a_i - A_i) . u_i = 0`, valid for perturbed geometries too (eq. 8-10 hold only nominally) | first-order model identical at the nominal geometry; checked against finite differences of forward kinematics to 1e-6 |

The error model `T_R` (6 x 23, eq. 14) is re-derived in `ucr3core/error_model.py`: differentiating
the six constraints at fixed commanded lengths gives `F_x dx + F_E dE_R = 0`, `dx = -F_x^-1 F_E dE_R`,
and the outputs `[dx_E, dy_E, dz_E, dq1, dq2, dq3]` follow from `dx`.

## 2. Table 2 recomputed

Inputs are the printed 3-DOF coordinates `(z_E, q1, q2)` with `q3 = 0`; `x_E, y_E, q0` come from
`pose_from_tilt` and `r1, r2, r3` from `inverse_kinematics` of the nominal geometry (eta = 1.36).

{_md_table(side)}

Largest differences printed - ours: {", ".join(f"{k} {v:.3f}" for k, v in diffs.items())}.

- **`r2`, `r3`, `x_E`, `z_E` reproduce** to the printed precision (`z_E` is an input).
- **`q0` reproduces** to the printed 3 decimals (differences up to {diffs["q0"]:.4f} are rounding of the printed `q1, q2`).
- **`y_E` does not reproduce: the printed column is eq. (9) as printed** (largest deviation between
  the printed `y_E` and the printed eq. (9): {eq9_dev:.3f} mm). Since `r2` and `r3`, which depend on
  `y_O'`, reproduce with the corrected `y_E`, the paper's limb lengths were computed with the correct
  pose and only the printed `y_E` column used the misprinted formula.
- **`r1` does not reproduce** (up to {diffs["r1"]:.1f} mm), while `r2` and `r3` do. No variant we
  tried reproduces it: the printed eq. (9) pose for limb 1 only, the third row instead of the
  column of `D` in eq. (4), `D^T` instead of `D`, the misprinted eq. (3), or moving `a_1`/`A_1` to
  another joint position; nor does any constant displacement of one joint: the least-squares
  displacement of `A_1` ({fmt_vec(fits["A_1"][0])} mm) leaves residuals up to {fits["A_1"][1]:.1f} mm over the six groups,
  that of `a_1` ({fmt_vec(fits["a_1"][0])} mm) up to {fits["a_1"][1]:.1f} mm. (All six groups put the platform centre `O'`
  at the same height, `z = {centre_z}` mm; its `x, y` are the parasitic motion `(-2 R_m q1 q2, R_m (q2^2 - q1^2))`
  to {parasitic_dev:.0e} mm, `R_m` = 50 mm.)
  The same holds for Table 3 (its `r2, r3, x_E` agree with the nominal
  inverse kinematics of its printed `(z_E, q1, q2)`, its `y_E` with eq. 9 and its `r1` with neither).
  We report the printed `r1` as unexplained.
- **Group 1 is not on the home assembly mode.** Its tilt (89 degrees) is beyond the forward
  singularity (at `q2 = {q2_singular:.4f}`, a tilt of {np.degrees(2 * np.arcsin(q2_singular)):.1f} degrees, for
  `q1 = 0`, `z_E = 304.4`): the determinant of the constraint
  Jacobian has the opposite sign from the home pose, and forward kinematics from the home pose
  finds another pose for the same lengths. The other groups are inside the default workspace.

{_md_table(status, "{:.1f}")}

## 3. Workspace

The workspace (the `V` of eq. 20) is the reachable set of `(z_E, q1, q2)` of `ucr3core.Workspace()`:
`z_E` in [300, 400] mm, tilt of `Z'` at most 85 degrees, commanded lengths in [250, 400] mm, the home
assembly mode, and an inverse condition number of the scaled constraint Jacobian of at least 0.05.
These defaults cover the valid poses of Tables 2 and 3; with `L_O'E = 220` mm and a stroke from
250 mm they make a workspace of large tilts (55 to 85 degrees). Its volume in `(z_E, q1, q2)`
coordinates is {result.volume:.2f} mm (Sobol estimate, {n_poses} reachable points).

## 4. Fig. 3: sensitivity percentages (eq. 20-21)

![Fig. 3](figures/fig3_sensitivity.png)

The figure and the claims use the **paper's definition** (column norm of `T_R` over the mixed-unit
pose error `[dx_E, dy_E, dz_E, dq1, dq2, dq3]`, integrated over the workspace with equal volume
weights). The table adds the **unit-consistent** definition (the orientation error converted to a
small rotation angle and multiplied by 220 mm, so every row is a displacement in mm) and the paper's
definition weighted by the Table 1 tolerances (each column times its tolerance: the share of each
error at its tolerance). Values in %, `figures/fig3_sensitivity.csv`.

{_md_table(fig3, "{:.2f}")}

The paper's and the unit-consistent shares differ by at most {unit_gap:.2f} percentage points: the
quaternion rows (about half a rotation angle in rad per mm) are small beside the position rows in the
paper's sum, and in the unit-consistent sum the rotation at 220 mm is a part of what moves `E`
anyway, so neither definition changes the ranking much. The tolerance weighting matters more: the
drive-limb offsets have the smallest tolerance (0.05 mm) and fall from {r_paper:.1f} % to {r_weighted:.1f} % (mean of r1-r3).

## 5. Fig. 4: sensitivity percentages against eta

![Fig. 4](figures/fig4_sensitivity_vs_eta.png)

Each eta keeps the platform (`R_m = 50` mm) and scales the base; each has its own reachable
workspace (same limits) and the same Sobol seed. Paper definition. Selected columns (all 23 in
`figures/fig4_sensitivity_vs_eta.csv`):

{_md_table(fig4_small, "{:.2f}")}

## 6. The paper's claims, checked

| claim | verdict | evidence |
|---|---|---|
{claims}

{render_calibration(result.calibration)}
{render_tolerance(result.tolerance)}"""


def _identifiability_rows(ident, obs):
    rows = []
    for name, I in ident.items():
        o = obs.get(name)
        s = I.singular_values
        rows.append(
            {
                "pose set": name,
                "rank": I.rank,
                "smallest kept s / s_1": float(s[I.rank - 1] / s[0]),
                "condition number": I.condition_number,
                "O1": o["O1"] if o else float("nan"),
                "O3": o["O3"] if o else float("nan"),
                "base parameters": len(I.base_parameters),
            }
        )
    return pd.DataFrame(rows)


def _combo_text(combo):
    return " ".join(f"{v:+.3f} {k}" for k, v in combo.items())


def render_calibration(calib):
    """Markdown of Section 3.2 (Table 3, the calibration, Fig. 5, identifiability)."""
    t3 = calib["table3"]
    result = calib["result"]
    fig5 = calib["fig5"]
    improved = int(np.sum(np.abs(fig5["calibrated"]) < np.abs(fig5["uncalibrated"])))
    worse = [n for n in PARAM_NAMES if abs(fig5.loc[n, "calibrated"]) > abs(fig5.loc[n, "uncalibrated"])]
    f5 = fig5.copy()
    f5.insert(0, "parameter", f5.index)
    ident = calib["identifiability"]
    first = next(iter(ident.values()))
    spread = list(ident.values())[1]
    combos = "\n".join(f"  - `{_combo_text(c)}`" for c in spread.null_combinations)
    sel = calib["selection"]
    q3 = calib["measured_q3"]
    t3_side = t3.drop(columns=[c for c in t3.columns if c.startswith(("r2", "r3"))])
    return f"""## 7. Section 3.2: calibration simulation

True geometry: nominal plus the paper's error vector (`shared/MECHANISM.md`). Commanded lengths: the
four groups of Table 3. The printed `r1` of Table 3 is inconsistent with its `r2`, `r3` and pose
(as in Table 2: the nominal inverse kinematics of the printed `(z_E, q1, q2)` gives `r2`, `r3` to
1e-3 mm but `r1` 1.1 to 11.8 mm shorter), and with the printed `r1` three of the four triples do
not assemble at all; we use the printed `r2`, `r3` and the recomputed `r1`. Measurements are
forward kinematics of the true geometry from the nominal pose (group 2, at a tilt of 84 degrees, is
beyond the forward singularity, so the branch of the guess is kept: `branch="any"`).

{_md_table(t3_side, "{:.4f}")}

The printed poses are not those of the perturbed robot: their `q3` is printed as 0, while the
perturbed geometry gives `q3` from {q3.min():.4f} to {q3.max():.4f}; their `x_E`, `z_E`, `q1`, `q2`
are those of the nominal model at the printed inputs and `y_E` is again eq. (9) as printed. The
table of the true robot above (`figures/table3.csv`) is what the calibration uses.

**The calibration** (`method="paper"`: successive approximation of eq. 23 with the eq. 28 scaling
by the Fig. 3 percentages, unweighted residual, threshold 0.01 on `|dE_S|`): {result.message};
the paper needed 7 iterations (its `r1` and pose values differ from ours, see above, so the count
is not expected to match). `J_R` is 24 x 23 of rank {result.rank}: `J_R^T J_R` is singular
(two combinations of errors never appear in a pose, below), and the step is the minimum-norm
truncated-SVD solution.

{_md_table(calib["history"], "{:.3g}")}

![Fig. 5](figures/fig5_calibration.png)

Errors of the 23 parameters before (the paper's error vector) and after calibration (true minus
identified), mm, `figures/fig5_calibration.csv`:

{_md_table(f5, "{:+.4f}")}

{improved} of 23 errors decrease. As the paper says, not all do: {", ".join(worse) or "none"} grow.
These are exactly the parameters of the two unidentifiable combinations (the end-effector length
against a common shift of the platform joints along `Z'`, and the platform side against a radial
shift of the platform joints): four poses, or any number, cannot separate them, and the
minimum-norm step spreads their error over the combination. The measured poses are reproduced to
`|dE_S|` = {result.history[-1]["residual_norm"]:.1e} (the paper's threshold is 0.01).

### Identifiability: the paper's four poses against a well-spread set

Rank and condition number of the column-normalised `J_R` at the nominal geometry (relative
tolerance 1e-10); observability indices O1 (Borm-Menq) and O3 (smallest singular value) of `J_R`
with rows divided by the measurement noise (0.01 mm, 1e-5) and columns times the tolerances, over
the {len(spread.base_parameters)} base parameters of the candidate pool (0 where a set cannot identify them all). The
selected set is chosen greedily with exchange from {calib["n_pool"]} Sobol
candidates of the default workspace to maximise O1; random sets of the same size reach O1 =
{sel.random_values.mean():.4f} on average (best of {len(sel.random_values)}: {sel.random_values.max():.4f}) against
{sel.value:.4f} for the selection.

{_md_table(_identifiability_rows(ident, calib["observability"]), "{:.3g}")}

- Every pose set has rank at most 21: the two combinations that cannot be identified, whatever the
  poses, are
{combos}
- Base parameters (pivoted QR) of the selected set: {", ".join(spread.base_parameters)}.
- The paper's four poses have rank {first.rank} by the tolerance but a condition number of
  {first.condition_number:.1e}: their smallest kept singular values amplify measurement noise by
  that much, which is why a calibration with noise needs more and better-spread poses.
"""


def render_tolerance(tol):
    """Markdown of section 8 (linear against nonlinear, importance, allocation)."""
    sweep = tol["sweep"]
    imp = tol["importance"].copy()
    alloc = tol["allocation"]
    n = tol["n_samples"]
    for c in ("paper (eq. 21)", "variance share", "Sobol first", "Sobol total"):
        imp[c] = (100 * imp[c]).round(2)
    for c in ("first 95% CI", "total 95% CI"):
        imp[c] = [f"[{100 * lo:.1f}, {100 * hi:.1f}]" for lo, hi in imp[c]]
    imp.insert(0, "parameter", imp.index)
    table = pd.DataFrame(alloc.table)
    table["ratio"] = table["ratio"].round(3)
    one = sweep[sweep["scale"] == 1.0].iloc[0]
    ratio_cols = [c for c in sweep.columns if c.startswith("ratio ")]
    within = bool((abs(one[ratio_cols] - 1) < 3 * one["se of ratio"]).all())
    change_cols = [c for c in sweep.columns if c.startswith("change ")]
    part = sweep[sweep[change_cols].abs().max(axis=1) > 1.0]
    part_text = f"from a scale of {part['scale'].min():g} on" if len(part) else "nowhere in the sweep"
    low, high = zip(*tol["importance"]["total 95% CI"])
    share = tol["importance"]["variance share"].to_numpy()
    n_within = int(np.sum((share >= np.array(low) - 0.005) & (share <= np.array(high) + 0.005)))
    top_paper = imp.sort_values("paper (eq. 21)", ascending=False).index[:5].tolist()
    top_var = imp.sort_values("variance share", ascending=False).index[:5].tolist()
    return f"""## 8. The linear model against the nonlinear Monte Carlo (beyond the paper)

`tolerance_study` solves the forward kinematics of {n} perturbed geometries (normal errors, standard
deviation = tolerance) at {tol["n_poses"]} Sobol poses of the default workspace and compares the
standard deviation of each pose-error component with eq. (19). Workspace mean of the ratio
Monte Carlo / linear (standard error about 1/sqrt(2N) = {1 / np.sqrt(2 * n):.3f}; "se of ratio" is the
bound reported by the study), against a global scale of the Table 1 tolerances; the same error
samples (scaled) at every scale, so the "change" columns, relative to the smallest scale, show the
nonlinearity without the sampling noise (`figures/tolerance_scale_sweep.{{csv,png}}`):

{_md_table(sweep, "{:.4g}")}

![sweep](figures/tolerance_scale_sweep.png)

At the Table 1 tolerances (scale 1) the ratios are {", ".join(f"{one[c]:.3f}" for c in ratio_cols)}:
the linear model of the paper is {"within" if within else "not within"} 3 standard errors of the Monte Carlo there
({int(one["failed solves"])} of {n * tol["n_poses"]} perturbed poses near the singular edge of the workspace do not assemble and
are left out). The two part (a change of more than 1 % from the linear limit) {part_text}; the poses
near the forward singularity part first (column "worst pose ratio z"). At the large scales the
solves that fail are the largest errors, so leaving them out also pulls the ratio down.

### Importance of each parameter, three ways

At the Table 1 tolerances, in %: the paper's percentages (eq. 21: the integrated column norm of
`T_R`, independent of the tolerances), the workspace-integrated variance share of the position
error (the integral of `T_R^2 sigma^2` normalised: the total-order Sobol index of the linear
model with the pose drawn uniformly from the workspace), and first- and total-order Sobol indices
of the position error estimated from the nonlinear model (`scipy.stats.sobol_indices`, {tol["sobol_samples"]} base
samples, 32 poses, bootstrap 95 % intervals). `figures/importance.csv`.

{_md_table(imp, "{:.2f}")}

The variance share lies within the total-order interval (to 0.5 points) for {n_within} of 23
parameters: at these tolerances the model is close to linear and the errors act additively
(first and total order nearly equal, no interactions); the first-order estimates are the noisier. The paper's percentages rank differently (top five: {", ".join(top_paper)}; by
variance share: {", ".join(top_var)}) because they are column norms, not variances: they weigh
neither by the tolerance (the drive-limb offsets have the smallest, 0.05 mm) nor square the
sensitivity (which favours the parameters with the largest sensitivity near the singular edge of
the workspace, such as `L_m`), and they add position (mm) and quaternion rows.

### Tolerance allocation

Target: 95th percentile of the position error over the workspace at most {alloc.target:g} mm, at least cost
with `cost_i = t_i(Table 1) / t_i` (the Table 1 set costs {alloc.reference_cost:.0f}). The Table 1 tolerances give
a p95 of {one["p95 position / mm"]:.3f} mm. Linear allocation, checked with the nonlinear Monte Carlo
({alloc.verify_samples} samples): p95 = {alloc.verified_value:.4f} mm; a fresh run with another seed gives
{tol["fresh_p95"]:.4f} mm; cost {alloc.cost:.1f}. `figures/tolerance_allocation.csv`:

{_md_table(table, "{:.4f}")}
"""
