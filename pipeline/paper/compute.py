"""The numbers of the paper reproduction: Table 2 recomputed from its inputs,
Fig. 3 and Fig. 4 regenerated, the calibration of Section 3.2, and the
linear model against the nonlinear Monte Carlo. Everything here returns data;
:mod:`.claims` checks the paper's statements against it and :mod:`.report`
renders it.
"""

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ucr3core import (
    PAPER_ERRORS,
    PAPER_TABLE2,
    PAPER_TABLE2_COLUMNS,
    PAPER_TABLE3,
    PARAM_NAMES,
    Geometry,
    Workspace,
    allocate_tolerances,
    calibrate,
    forward_kinematics,
    identifiability,
    inverse_kinematics,
    loop_state,
    matrix_from_quaternion,
    observability,
    pose_from_tilt,
    select_poses,
    sensitivity_percentages,
    sensitivity_vs_eta,
    simulate_measurements,
    table3_lengths,
    tolerance_study,
)

from .claims import check_claims

#: Structure scales of the regenerated Fig. 4.
FIG4_ETAS = (1.0, 1.1, 1.2, 1.36, 1.5, 1.75, 2.0, 2.5)


@dataclass
class PaperReproduction:
    """Everything ``ucr3 paper`` computed; ``files`` are the paths written."""

    table2: pd.DataFrame
    fig3: pd.DataFrame
    fig4: pd.DataFrame
    claims: list
    volume: float
    calibration: dict | None = None
    tolerance: dict | None = None
    printed: dict | None = None  # checks of the printed Tables 2 and 3 (printed_checks)
    tilt_range: tuple | None = None  # smallest and largest tilt of the workspace sample, deg
    files: list = field(default_factory=list)


#: The platform side of Table 1, L_m = sqrt(3) R_m with R_m = 50 mm.
PAPER_L_M = 50 * np.sqrt(3)


def eq9_as_printed(q1, q2, L_m=PAPER_L_M, L_OE=220.0):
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
        sol = least_squares(lambda x, unpack=unpack: r1(*unpack(x)) - printed.r1.to_numpy(), np.zeros(3))
        fits[name] = (sol.x, float(np.max(np.abs(sol.fun))))
    return fits, centre


def r1_variants(geometry=None):
    """Could a misreading of the model explain Table 2's printed r1? ``r1`` of each
    group recomputed under each variant of the chain pose -> ``O'`` -> ``a_1`` -> length,
    as ``{variant: largest |printed - variant| over the six groups, mm}``.

    Variants: the correct chain; the pose with ``y_E`` of eq. (9) as printed; the
    third **row** of ``D`` in eq. (4) instead of its column; ``D^T`` instead of
    ``D``; eq. (3) as printed (element (2, 3) ``2(q1 q3 - q0 q1)``); and the joints
    ``a_1``, ``A_1`` replaced by those of limb 2 or 3.
    """
    geometry = geometry or Geometry.paper()
    printed = pd.DataFrame(PAPER_TABLE2, columns=PAPER_TABLE2_COLUMNS)
    poses = pose_from_tilt(geometry, printed.z_E.to_numpy(), printed.q1.to_numpy(), printed.q2.to_numpy())
    D = matrix_from_quaternion(poses[:, 3:])
    q = poses[:, 3:]
    D_eq3 = D.copy()
    D_eq3[:, 1, 2] = 2 * (q[:, 1] * q[:, 3] - q[:, 0] * q[:, 1])
    A, a, L = geometry.base_joints, geometry.platform_joints, geometry.L_OE

    def r1(E, D, normal, joint=0, base=0):
        centre = E - normal * L
        return np.linalg.norm(centre + np.einsum("mij,j->mi", D, a[joint]) - A[base], axis=1)

    E = poses[:, :3]
    E9 = E.copy()
    E9[:, 1] = eq9_as_printed(printed.q1.to_numpy(), printed.q2.to_numpy())
    Dt = np.swapaxes(D, 1, 2)
    variants = {
        "the correct chain": r1(E, D, D[:, :, 2]),
        "y_E of eq. (9) as printed": r1(E9, D, D[:, :, 2]),
        "third row of D in eq. (4)": r1(E, D, D[:, 2, :]),
        "D^T instead of D": r1(E, Dt, Dt[:, :, 2]),
        "eq. (3) as printed": r1(E, D_eq3, D_eq3[:, :, 2]),
        **{f"a_1 at a_{k + 1}": r1(E, D, D[:, :, 2], joint=k) for k in (1, 2)},
        **{f"A_1 at A_{k + 1}": r1(E, D, D[:, :, 2], base=k) for k in (1, 2)},
    }
    return {name: float(np.max(np.abs(printed.r1.to_numpy() - v))) for name, v in variants.items()}


def singular_tilt(geometry, z_E, q1, q2_max=0.9):
    """The ``q2`` (at fixed ``z_E``, ``q1``) where the constraint Jacobian first
    becomes singular, going out from ``q2 = 0``."""
    from scipy.optimize import brentq

    def det(q2):
        return np.linalg.det(loop_state(geometry, pose_from_tilt(geometry, z_E, q1, q2)).jacobian)

    grid = np.linspace(0, q2_max, 91)
    signs = np.sign([det(v) for v in grid])
    k = int(np.argmax(signs != signs[0]))
    return brentq(det, grid[k - 1], grid[k], xtol=1e-12)


def _shares(geometry, sample):
    return pd.DataFrame(
        {
            "paper": sensitivity_percentages(geometry, sample.poses, sample.weights),
            "unit": sensitivity_percentages(geometry, sample.poses, sample.weights, definition="unit"),
            "paper, tolerance-weighted": sensitivity_percentages(geometry, sample.poses, sample.weights, tolerances=geometry.tolerances),
        },
        index=pd.Index(PARAM_NAMES, name="parameter"),
    )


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
    sets = {
        "paper's 4 poses (Table 3)": lengths,
        f"{n_spread} poses selected (O1)": pool.lengths[selection.indices],
        f"{n_spread} random poses": pool.lengths[random_rows],
    }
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


def tolerance_checks(seed=0, n_poses=256, n_samples=2000, target=0.5, sobol_samples=256, sobol_poses=32):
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
                "does not assemble %": 100 * st.p_no_assembly_workspace,
                "p99 if assembled / mm": st.position_percentile(99),
                "p99 of all robots / mm": st.position_percentile(99, count_no_assembly=True),
                "solver failures": st.n_solver_failures,
            }
        )
    sweep = pd.DataFrame(rows)
    # common random numbers across scales: the change from the smallest scale isolates the nonlinearity
    for c in ("x", "z", "q1"):
        sweep[f"change {c} %"] = 100 * (sweep[f"ratio {c}"] / sweep[f"ratio {c}"].iloc[0] - 1)
    st = tolerance_study(nominal, sample.lengths, n_samples, rng=seed + 2, nominal_poses=sample.poses, sobol_samples=sobol_samples, sobol_poses=sobol_poses)
    imp = pd.DataFrame(
        {
            "paper (eq. 21)": st.importance.paper,
            "variance share": st.importance.variance_share,
            "Sobol first": st.importance.sobol_first,
            "first 95% CI": [tuple(ci) for ci in st.importance.sobol_first_ci.tolist()],
            "Sobol total": st.importance.sobol_total,
            "total 95% CI": [tuple(ci) for ci in st.importance.sobol_total_ci.tolist()],
        },
        index=pd.Index(PARAM_NAMES, name="parameter"),
    )
    alloc = allocate_tolerances(nominal, sample.lengths, target, "p95", nominal_poses=sample.poses, verify_samples=n_samples, rng=seed)
    fresh = tolerance_study(nominal, sample.lengths, n_samples, alloc.tolerances, rng=seed + 1000, nominal_poses=sample.poses, sobol_samples=0)
    return {
        "sweep": sweep,
        "importance": imp,
        "study": st,
        "allocation": alloc,
        "fresh_p95": fresh.position_error.workspace["p95"],
        "n_poses": n_poses,
        "n_samples": n_samples,
        "target": target,
        "sobol_samples": sobol_samples,
        "sobol_poses": sobol_poses,
    }


def table3_check(geometry=None):
    """Table 3 against the nominal model at its printed ``(z_E, q1, q2)``, and
    whether the printed commanded lengths assemble on the robot with the paper's errors.

    Returns a frame, one row per group: printed minus nominal inverse kinematics
    of ``r1, r2, r3``, printed minus nominal ``x_E``, printed minus eq. (9) as
    printed of ``y_E``, printed minus nominal ``y_E``, and ``printed lengths assemble``.
    """
    geometry = geometry or Geometry.paper()
    poses = pose_from_tilt(geometry, PAPER_TABLE3[:, 5], PAPER_TABLE3[:, 6], PAPER_TABLE3[:, 7])
    lengths = inverse_kinematics(geometry, poses)
    true = geometry.perturbed(PAPER_ERRORS)
    _, assembles = forward_kinematics(true, PAPER_TABLE3[:, :3], guess=poses, branch="any")
    frame = pd.DataFrame({"group": np.arange(1, len(PAPER_TABLE3) + 1)})
    for k, c in enumerate(("r1", "r2", "r3")):
        frame[f"{c} - IK"] = PAPER_TABLE3[:, k] - lengths[:, k]
    frame["x_E - nominal"] = PAPER_TABLE3[:, 3] - poses[:, 0]
    frame["y_E - nominal"] = PAPER_TABLE3[:, 4] - poses[:, 1]
    frame["y_E - printed eq. 9"] = PAPER_TABLE3[:, 4] - eq9_as_printed(PAPER_TABLE3[:, 6], PAPER_TABLE3[:, 7])
    frame["printed lengths assemble"] = assembles
    frame["tilt deg"] = np.degrees(2 * np.arcsin(np.hypot(PAPER_TABLE3[:, 6], PAPER_TABLE3[:, 7])))
    frame["home assembly mode"] = np.linalg.det(loop_state(geometry, poses).jacobian) > 0
    frame["in default workspace"] = Workspace().reachable(geometry, PAPER_TABLE3[:, 5:8])[0]
    return frame


def printed_checks(geometry=None):
    """What the report says of the printed Tables 2 and 3: the forward singularity
    beside Table 2's group 1, the r1 displacement fits and the platform centres,
    and :func:`table3_check`."""
    geometry = geometry or Geometry.paper()
    fits, centre = r1_offset_fits(geometry)
    return {
        "q2_singular": singular_tilt(geometry, PAPER_TABLE2[0, 5], PAPER_TABLE2[0, 7]),
        "singular_z_E": float(PAPER_TABLE2[0, 5]),
        "r1_fits": fits,
        "r1_variants": r1_variants(geometry),
        "centre": centre,
        "table3": table3_check(geometry),
    }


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
    tilts = np.degrees(2 * np.arcsin(np.hypot(sample.coords[:, 1], sample.coords[:, 2])))
    return PaperReproduction(
        table2(geometry, workspace), fig3, fig4, claims, sample.volume, calib, tol, printed_checks(geometry), (float(tilts.min()), float(tilts.max()))
    )
