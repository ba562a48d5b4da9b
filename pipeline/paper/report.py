"""The paper reproduction as files: the CSV tables, the PNG figures and
``paper-reproduction.md``.

:func:`context` turns a :class:`~.compute.PaperReproduction` into the values
the report states, every verdict and every stated result through the
predicates of :mod:`.claims`; :func:`render` fills the template
``report.md`` (Jinja) beside this module with them, and nothing else.
"""

import importlib.resources
import pathlib

import jinja2
import numpy as np
import pandas as pd

from ucr3core import (
    END_EFFECTOR_LENGTH,
    PAPER_CALIBRATION_ITERATIONS,
    PAPER_CALIBRATION_TOL,
    PAPER_ETA,
    PAPER_TABLE2,
    PAPER_TABLE2_DECIMALS,
    PARAM_NAMES,
    PLATFORM_RADIUS,
    TOLERANCES,
    Workspace,
    parameter_limb,
    parameter_part,
)

from ..io.files import PathLike, write_frame_csv, write_text
from ..views import figures
from . import claims as C
from .compute import PaperReproduction, reproduce

#: The files ``ucr3 paper`` writes under ``figures/``, in the order of the report.
FIGURE_FILES = (
    "table2.csv",
    "fig3_sensitivity.{csv,png}",
    "fig4_sensitivity_vs_eta.{csv,png}",
    "table3.csv",
    "fig5_calibration.{csv,png}",
    "tolerance_scale_sweep.{csv,png}",
    "importance.csv",
    "tolerance_allocation.csv",
)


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
        xlabel="structure scale eta = R_B / R_m",
        ylabel="sensitivity percentage / %",
        title="Fig. 4: sensitivity percentages against eta (paper definition; limb 1 solid, 2 dashed, 3 dotted)",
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
        marked=C.in_null_combinations(list(calib["identifiability"].values())[0].null_combinations),
        mark="in a combination the Table 3 poses cannot identify (the 2 of structural_null_space(): a_i_z with L_OE; L_m with the a_i "
        "radii); its error after calibration is what the poses cannot see, not a failure of the fit",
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
        xlabel="tolerance scale (x Table 1)",
        ylabel="Monte Carlo std / linear std (workspace mean)",
        title="Linear model against nonlinear Monte Carlo",
        log_x=True,
    )
    files.append(fig_dir / "tolerance_scale_sweep.png")
    doc = out / "paper-reproduction.md"
    write_text(doc, render(context(result, n_poses, seed)))
    files.append(doc)
    result.files = files
    return result


def run_paper(out_dir: PathLike = "docs", n_poses: int = 4096, seed: int = 0) -> PaperReproduction:
    """``ucr3 paper``: compute and write the reproduction; returns a :class:`PaperReproduction`."""
    if int(n_poses) != n_poses or n_poses < 64:
        raise ValueError(f"The '--n-poses' option must be an integer >= 64; got {n_poses!r}")
    result = reproduce(int(n_poses), seed)
    return write(result, out_dir, int(n_poses), seed)


def md_table(frame, floatfmt="{:.3f}"):
    """A Markdown table of a frame (booleans as yes/no, floats with ``floatfmt``)."""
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


# --------------------------------------------------------------------------- the values of the report
def _vec(v):
    return "(" + ", ".join(f"{x:+.1f}" for x in v) + ")"


def _combo_text(combo):
    return " ".join(f"{v:+.3f} {k}" for k, v in combo.items())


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


def context(result, n_poses, seed) -> dict:
    """Every value ``report.md`` shows, computed from ``result`` (a :class:`~.compute.PaperReproduction`)."""
    ctx = {
        "n_poses": n_poses,
        "seed": seed,
        "files": ", ".join(f"`{f}`" for f in FIGURE_FILES),
        "eta": PAPER_ETA,
        "L_OE": END_EFFECTOR_LENGTH,
        "R_m": PLATFORM_RADIUS,
        "leading_rank": C.LEADING_RANK,
        "volume": result.volume,
    }
    ctx.update(_table2_context(result))
    ctx.update(_workspace_context(result))
    ctx.update(_sensitivity_context(result))
    ctx["claims"] = result.claims
    ctx.update(_calibration_context(result.calibration))
    ctx.update(_tolerance_context(result.tolerance))
    return ctx


def _table2_context(result):
    t2 = result.table2
    side = pd.DataFrame({"group": t2["group"]})
    for col in ("r1", "r2", "r3", "x_E", "y_E", "z_E", "q0", "q1", "q2", "q3"):
        side[f"{col} (printed)"] = t2[f"{col} printed"]
        side[f"{col} (ours)"] = t2[f"{col} computed"]
    side["y_E (printed eq. 9)"] = t2["y_E by printed eq. 9"]
    compared = ("r1", "r2", "r3", "x_E", "y_E", "z_E", "q0")
    diffs = {col: float(np.max(np.abs(t2[f"{col} printed"] - t2[f"{col} computed"]))) for col in compared}
    ok = {col: C.reproduces(t2[f"{col} printed"], t2[f"{col} computed"], PAPER_TABLE2_DECIMALS[col]) for col in compared}
    q0_rows = np.abs(t2["q0 printed"] - t2["q0 computed"]) <= 0.5 * 10.0 ** -PAPER_TABLE2_DECIMALS["q0"] + 1e-9
    explains = C.rounding_explains_q0(t2["q0 printed"], t2["q1 printed"], t2["q2 printed"], PAPER_TABLE2_DECIMALS["q1"], PAPER_TABLE2_DECIMALS["q0"])
    printed = result.printed
    fits, centre = printed["r1_fits"], printed["centre"]
    q1, q2 = PAPER_TABLE2[:, 7], PAPER_TABLE2[:, 8]
    home = t2["home-branch FK recovers pose"].to_numpy()
    q2s = printed["q2_singular"]
    t3 = printed["table3"]
    off_home = [
        {"group": int(g), "tilt": float(t), "beyond": bool(q2s < abs(PAPER_TABLE2[int(g) - 1, 8]))} for g, t in zip(t2["group"][~home], t2["tilt deg"][~home])
    ]
    return {
        "table2": md_table(side),
        "table2_status": md_table(t2[["group", "tilt deg", "home-branch FK recovers pose", "in default workspace"]], "{:.1f}"),
        "diffs": diffs,
        "diffs_text": ", ".join(f"{k} {v:.3f}" for k, v in diffs.items()),
        "reproduced": [c for c in ("r2", "r3", "x_E", "z_E") if ok[c]],
        "not_reproduced": [c for c in ("r2", "r3", "x_E", "z_E") if not ok[c]],
        "q0_reproduces": ok["q0"],
        "q0_rows_ok": int(q0_rows.sum()),
        "n_groups": len(t2),
        "q0_bad_groups_text": "group " + ", ".join(str(g) for g in t2["group"][~q0_rows]) if (~q0_rows).any() else "",
        "q0_rounding_explains": bool(explains[~q0_rows].all()),
        "y_reproduces": ok["y_E"],
        "y_is_eq9": C.reproduces(t2["y_E printed"], t2["y_E by printed eq. 9"], PAPER_TABLE2_DECIMALS["y_E"] - 1),
        "eq9_dev": float(np.max(np.abs(t2["y_E printed"] - t2["y_E by printed eq. 9"]))),
        "r1_reproduces": ok["r1"],
        "r23_reproduce": ok["r2"] and ok["r3"],
        "r1_variants_text": "; ".join(f"{v:.1f} mm with {k}" for k, v in printed["r1_variants"].items()),
        "r1_explained": [k for k, v in printed["r1_variants"].items() if v <= 0.5 * 10.0 ** -PAPER_TABLE2_DECIMALS["r1"] + 1e-9],
        "fit_A1": _vec(fits["A_1"][0]),
        "fit_A1_res": fits["A_1"][1],
        "fit_a1": _vec(fits["a_1"][0]),
        "fit_a1_res": fits["a_1"][1],
        "centre_heights": sorted({f"{z:.3f}" for z in centre[:, 2]}),
        "parasitic_dev": float(np.max(np.abs(centre[:, :2] - PLATFORM_RADIUS * np.c_[-2 * q1 * q2, q2**2 - q1**2]))),
        "t3_r23_dev": float(np.max(np.abs(t3[["r2 - IK", "r3 - IK"]].to_numpy()))),
        "t3_x_dev": float(np.max(np.abs(t3["x_E - nominal"]))),
        "t3_y_dev": float(np.min(np.abs(t3["y_E - nominal"]))),
        "t3_eq9_dev": float(np.max(np.abs(t3["y_E - printed eq. 9"]))),
        "t3_r1_min": float(t3["r1 - IK"].min()),
        "t3_r1_max": float(t3["r1 - IK"].max()),
        "t3_n_not_assembling": int((~t3["printed lengths assemble"]).sum()),
        "t3_off_home": [int(g) for g in t3["group"][~t3["home assembly mode"]]],
        "t3_off_home_tilts": [f"{t:.0f}" for t in t3["tilt deg"][~t3["home assembly mode"]]],
        "off_home": off_home,
        "q2_singular": q2s,
        "singular_tilt": float(np.degrees(2 * np.arcsin(q2s))),
        "singular_z_E": printed["singular_z_E"],
        "outside_workspace": [int(g) for g, h, w in zip(t2["group"], home, t2["in default workspace"]) if h and not w],
    }


def _workspace_context(result):
    ws = Workspace()
    t2, t3 = result.table2, result.printed["table3"]
    home = np.r_[t2["home-branch FK recovers pose"], t3["home assembly mode"]].astype(bool)
    inside = np.r_[t2["in default workspace"], t3["in default workspace"]].astype(bool)
    return {
        "ws": ws,
        "covers_tables": bool(inside[home].all()),
        "n_home": int(home.sum()),
        "n_home_in_ws": int((home & inside).sum()),
        "tilt_min": result.tilt_range[0],
        "tilt_max": result.tilt_range[1],
    }


def _sensitivity_context(result):
    fig3 = (100 * result.fig3).round(2)
    fig3.insert(0, "parameter", fig3.index)
    fig4 = result.fig4
    fig4_small = pd.DataFrame({"eta": fig4.index})
    for n in ["L_m", "r1", "r2", "r3", "A1_z", "A2_z", "A3_z", "a1_y", "L_OE"]:
        fig4_small[n + " %"] = (100 * fig4[n]).round(2).to_numpy()
    fig4_small["volume / mm"] = fig4["workspace volume"].round(2).to_numpy()
    r = ["r1", "r2", "r3"]
    return {
        "fig3": md_table(fig3, "{:.2f}"),
        "fig4": md_table(fig4_small, "{:.2f}"),
        "unit_gap": float(100 * np.max(np.abs(result.fig3["paper"] - result.fig3["unit"]))),
        "unit_same_leaders": C.same_ranking(result.fig3["paper"], result.fig3["unit"]),
        "weighted_gap": float(100 * np.max(np.abs(result.fig3["paper"] - result.fig3["paper, tolerance-weighted"]))),
        "r_paper": float(100 * result.fig3.loc[r, "paper"].mean()),
        "r_weighted": float(100 * result.fig3.loc[r, "paper, tolerance-weighted"].mean()),
        "r_tolerance": float(TOLERANCES[[PARAM_NAMES.index(n) for n in r]].max()),
    }


def _calibration_context(calib):
    result = calib["result"]
    fig5 = calib["fig5"]
    f5 = fig5.copy()
    f5.insert(0, "parameter", f5.index)
    ident = calib["identifiability"]
    paper_set, spread = list(ident.values())[0], list(ident.values())[1]
    t3 = calib["table3"]
    grown, unidentifiable = C.grown_are_unidentifiable(fig5["uncalibrated"], fig5["calibrated"], spread.null_combinations)
    sel = calib["selection"]
    q3 = calib["measured_q3"]
    return {
        "table3": md_table(t3.drop(columns=[c for c in t3.columns if c.startswith(("r2", "r3"))]), "{:.4f}"),
        "q3_min": float(q3.min()),
        "q3_max": float(q3.max()),
        "paper_tol": PAPER_CALIBRATION_TOL,
        "paper_iterations": PAPER_CALIBRATION_ITERATIONS,
        "calib_message": result.message,
        "calib_iterations": int(sum(h["step_norm"] > 0 for h in result.history)),
        "calib_rank": result.rank,
        "jr_rows": 6 * result.n_poses,
        "calib_history": md_table(calib["history"], "{:.3g}"),
        "fig5": md_table(f5, "{:+.4f}"),
        "n_improved": int(np.sum(np.abs(fig5["calibrated"]) < np.abs(fig5["uncalibrated"]))),
        "grown": grown,
        "grown_unidentifiable": unidentifiable,
        "final_residual": result.history[-1]["residual_norm"],
        "n_base": len(spread.base_parameters),
        "n_pool": calib["n_pool"],
        "random_o1_mean": float(sel.random_values.mean()),
        "random_o1_max": float(sel.random_values.max()),
        "n_random": len(sel.random_values),
        "selected_o1": sel.value,
        "identifiability": md_table(_identifiability_rows(ident, calib["observability"]), "{:.3g}"),
        "max_rank": max(I.rank for I in ident.values()),
        "null_combinations": [_combo_text(c) for c in spread.null_combinations],
        "base_parameters": list(spread.base_parameters),
        "paper_set_rank": paper_set.rank,
        "paper_set_condition": paper_set.condition_number,
        "spread_condition": spread.condition_number,
    }


def _tolerance_context(tol):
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
    change_cols = [c for c in sweep.columns if c.startswith("change ")]
    part = sweep[sweep[change_cols].abs().max(axis=1) > 1.0]
    worst_change = 100 * (sweep["worst pose ratio z"] / sweep["worst pose ratio z"].iloc[0] - 1)
    first_part = part.index.min() if len(part) else None
    worst_parts = worst_change[worst_change.abs() > 1.0]
    raw = tol["importance"]
    low, high = zip(*raw["total 95% CI"])
    share = raw["variance share"].to_numpy()
    first_lo, first_hi = (np.array(v) for v in zip(*raw["first 95% CI"]))
    failed = sweep["failed solves"].to_numpy()
    top_paper = imp.sort_values("paper (eq. 21)", ascending=False).index[:5].tolist()
    top_var = imp.sort_values("variance share", ascending=False).index[:5].tolist()
    return {
        "mc_n": n,
        "mc_poses": tol["n_poses"],
        "mc_se": 1 / np.sqrt(2 * n),
        "sweep": md_table(sweep, "{:.4g}"),
        "ratios_at_1": ", ".join(f"{one[c]:.3f}" for c in ratio_cols),
        "linear_within": bool((abs(one[ratio_cols] - 1) < 3 * one["se of ratio"]).all()),
        "failed_at_1": int(one["failed solves"]),
        "solves_at_1": n * tol["n_poses"],
        "part_scale": None if first_part is None else float(sweep.loc[first_part, "scale"]),
        "worst_parts_first": bool(len(worst_parts) and (first_part is None or worst_parts.index.min() < first_part)),
        "failed_grow": bool(np.all(np.diff(failed) >= 0) and failed[-1] > failed[0]),
        "failed_text": ", ".join(f"{int(f)} at {s:g}" for s, f in zip(sweep["scale"], failed)),
        "solver_failures": int(sweep["solver failures"].sum()),
        "no_assembly_at_1": float(one["does not assemble %"]),
        "p99_at_1": float(one["p99 if assembled / mm"]),
        "p99_all_at_1": float(one["p99 of all robots / mm"]),
        "inf": float("inf"),
        "p99_first": float(sweep["p99 if assembled / mm"].iloc[0]),
        "p99_last": float(sweep["p99 if assembled / mm"].iloc[-1]),
        "no_first": float(sweep["does not assemble %"].iloc[0]),
        "no_last": float(sweep["does not assemble %"].iloc[-1]),
        "sobol_samples": tol["sobol_samples"],
        "sobol_poses": tol["sobol_poses"],
        "importance": md_table(imp, "{:.2f}"),
        "n_within": int(np.sum((share >= np.array(low) - 0.005) & (share <= np.array(high) + 0.005))),
        "first_total_gap": float(100 * np.nanmax(np.abs(raw["Sobol first"] - raw["Sobol total"]))),
        "additive": bool(np.nanmax(np.abs(raw["Sobol first"] - raw["Sobol total"])) < 0.01),
        "first_ci_width": float(100 * np.nanmean(first_hi - first_lo)),
        "total_ci_width": float(100 * np.nanmean(np.array(high) - np.array(low))),
        "same_top_five": top_paper == top_var,
        "top_paper": top_paper,
        "top_var": top_var,
        "allocation": md_table(table, "{:.4f}"),
        "alloc_target": alloc.target,
        "alloc_reference_cost": alloc.reference_cost,
        "p95_at_1": one["p95 position / mm"],
        "alloc_verify_samples": alloc.verify_samples,
        "alloc_verified": alloc.verified_value,
        "alloc_meets": alloc.meets_target,
        "fresh_p95": tol["fresh_p95"],
        "alloc_cost": alloc.cost,
    }


def _template():
    env = jinja2.Environment(keep_trailing_newline=True, undefined=jinja2.StrictUndefined, autoescape=False)
    env.filters["f"] = lambda value, spec: format(value, spec)
    env.filters["code"] = lambda names: [f"`{n}`" for n in names]
    return env.from_string(importlib.resources.files(__package__).joinpath("report.md").read_text(encoding="utf-8"))


def render(ctx: dict) -> str:
    """The Markdown of ``paper-reproduction.md``: the template filled with :func:`context`."""
    return _template().render(**ctx)
