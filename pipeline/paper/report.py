"""The paper reproduction as files: the CSV tables, the PNG figures and
``paper-reproduction.md``."""

import pathlib

import numpy as np
import pandas as pd

from ucr3core import PARAM_NAMES, Geometry
from ucr3core.constants import PAPER_ETA, parameter_limb, parameter_part
from ucr3core.paper_tables import PAPER_TABLE2

from ..io.files import write_frame_csv, write_text
from ..views import figures
from .compute import r1_offset_fits, reproduce, singular_tilt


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
        group_of=parameter_part,
        style_of=parameter_limb,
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
