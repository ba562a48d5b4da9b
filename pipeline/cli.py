"""The ``ucr3`` command: parses arguments, calls one pipeline function, prints the result.

Exit status: 0 on success, 1 when runs failed, 2 on bad input.
"""

import argparse
import functools
import os
import pathlib
import sqlite3
import sys

from ucr3core import METHODS

from . import argtypes, cli_runs, cli_workspace
from .execution.states import RERUN, STATES, RunFailed
from .io.files import default_logs, terminal_safe
from .options import BACKENDS, DEFAULT_BACKEND, DEFAULT_METHOD
from .views import TABLE_FORMATS

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _paper(args):
    from .paper import run_paper

    result = run_paper(args.out, n_poses=args.n_poses, seed=args.seed)
    for claim in result.claims:
        print(f"[{claim.verdict}] {claim.text}")
    print("wrote:")
    for path in result.files:
        print(f"  {path}")
    return EXIT_OK


def _calibrate(args):
    from .execution.calibrate import calibrate_measurements

    run = calibrate_measurements(
        args.measurements,
        out=args.out,
        logs_root=args.logs,
        method=args.method,
        holdout=args.holdout,
        seed=args.seed,
        geometry=args.geometry,
        eta=args.eta,
        force=args.force,
        max_iter=args.max_iter,
        frame=args.frame,
        targets=dict(args.targets) if args.targets else None,
        position_sigma=args.position_sigma,
    )
    for line in run.lines:
        print(line)
    print(f"run {run.run_dir.name}: logs in {run.run_dir} (ucr3 replay {run.run_dir.name})")
    print(f"wrote {run.geometry_file}")
    if run.registration_file is not None:
        print(f"wrote {run.registration_file}")
    return EXIT_OK if run.usable else EXIT_FAILED


def _plan(args):
    from .execution.runner import plan_campaign

    rows = plan_campaign(args.config, args.logs, overrides=args.overrides, reuse_stale=args.reuse_stale, rerun=args.rerun)
    width = max(len("parameters"), *(len(", ".join(f"{k}={v}" for k, v in r.params.items())) for r in rows))
    id_width = max(len(r.run_id) for r in rows)
    print(f"{'run':{id_width}}  {'parameters':{width}}  {'seed':>4}  state     action")
    for r in rows:
        params = ", ".join(f"{k}={v}" for k, v in r.params.items())
        print(f"{r.run_id:{id_width}}  {params:{width}}  {r.seed:>4}  {r.state:8}  {'run' if r.redo else 'keep'}")
    counts = {s: sum(r.state == s for r in rows) for s in STATES}
    print(f"{len(rows)} runs: " + ", ".join(f"{n} {s}" for s, n in counts.items() if n) + f"; {sum(r.redo for r in rows)} to run (nothing written)")
    return EXIT_OK


def _run(args):
    from .execution.runner import run_campaign

    if args.dry_run:
        return _plan(args)
    live = None
    if args.live is not None:
        from .tracking.live import check_viewer, grpc_url, spawn_viewer

        if args.live == "spawn":
            from .execution.runner import plan_campaign

            rows = plan_campaign(args.config, args.logs, overrides=args.overrides, reuse_stale=args.reuse_stale, rerun=args.rerun)
            if not any(r.redo for r in rows):  # nothing will stream: start no viewer that would outlive the command
                print(f"live: nothing to run (all {len(rows)} runs complete), so no viewer was started; ucr3 replay RUN opens a run's recording")
            else:
                live, message = spawn_viewer()
                print(message)
        else:
            live = check_viewer(grpc_url(args.live))
    report = run_campaign(
        args.config,
        logs_root=args.logs,
        n_jobs=args.jobs,
        backend=args.backend,
        scheduler=args.scheduler,
        progress=not args.quiet,
        live=live,
        overrides=args.overrides,
        reuse_stale=args.reuse_stale,
        rerun=args.rerun,
    )
    print(
        f"campaign {report.campaign}: {report.n_runs} runs, {report.n_skipped} already complete, "
        f"{report.n_completed} completed now, {report.n_failed} failed ({report.duration_s:.1f} s)"
    )
    for run_id, error in report.failures:
        last = (error or "").strip().splitlines()[-1:] or ["?"]
        kept = "; its previous complete result is kept" if run_id in report.kept else ""
        print(f"  failed: {run_id}: {last[0]}  (traceback in {report.logs_root / report.campaign / run_id / 'error.txt'}{kept})")
    print(f"results: {report.table_path} (and .csv); catalog: {report.logs_root / 'catalog.sqlite'}")
    return EXIT_OK if report.ok else EXIT_FAILED


def _verify(args):
    from .execution.verify import verify

    report = verify(args.logs, args.campaign, rebuild_catalog=args.rebuild_catalog)
    if report.rebuilt is not None:
        print(f"rebuilt the catalog from the run folders: {report.rebuilt} runs")
    for run_id, problems in report.damaged:
        print(f"  damaged: {run_id}: {'; '.join(problems)}")
    print(
        f"verified {report.checked} complete runs: {len(report.damaged)} damaged" + (" (marked for redoing: run the campaign again)" if report.damaged else "")
    )
    return EXIT_OK if report.ok else EXIT_FAILED


def _status(args):
    from .views.queries import status

    for line in status(args.logs, args.campaign):
        print(terminal_safe(line))
    return EXIT_OK


def _show(args):
    from .views.queries import export_run, show

    print(terminal_safe(show(args.logs, args.run)))
    if args.export:
        for path in export_run(args.logs, args.run, args.export, force=args.force):
            print(f"wrote {path}")
    return EXIT_OK


def _table(args):
    from .views.queries import table_text

    columns = ",".join(args.columns) if args.columns else None  # --columns a,b and --columns a b alike
    print(terminal_safe(table_text(args.logs, args.campaign, args.format, columns, last=args.last, where=args.where, sort=args.sort)))
    return EXIT_OK


def _replay(args):
    from .views.replay import replay

    print(replay(args.logs, args.run, mcap=args.mcap))
    return EXIT_OK


def _compare(args):
    from .views.compare import compare

    if bool(args.runs) == bool(args.campaign):
        raise ValueError("give either run ids or --campaign NAME")
    result = compare(
        args.logs,
        runs=args.runs,
        campaign=args.campaign,
        by=args.by,
        metric=args.metric,
        out=args.out,
        baseline=args.baseline,
        last=args.last,
        force=args.force,
    )
    table = result.table
    shown = [c for c in table.columns if c.startswith("param_") or c in ("run_id", "seed")]
    from .views.queries import main_metrics

    shown += [c for c in main_metrics() if c in table.columns]
    if args.metric and args.metric in table.columns and args.metric not in shown:
        shown.append(args.metric)
    import pandas as pd

    from .views.queries import with_units

    with pd.option_context("display.width", 200, "display.max_columns", 40, "display.float_format", "{:.5g}".format):
        print(with_units(table[shown], intervals=table).to_string(index=False))
    for line in result.differences():
        print(line)
    print(f"replaced the earlier comparison in {result.folder}:" if result.replaced else "wrote:")
    for path in result.files:
        print(f"  {path}")
    return EXIT_OK


def _completion(args):
    import shtab

    print(shtab.complete(build_parser(), shell=args.shell))
    return EXIT_OK


def _export(args):
    from .tracking.mlflow_export import export_mlflow

    report = export_mlflow(args.logs, args.campaign, tracking_uri=args.tracking_uri)
    print(f"MLflow experiment {report.experiment!r} at {report.tracking_uri}: {len(report.created)} runs exported, {len(report.skipped)} already there")
    return EXIT_OK


def _version():
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"ucr3 {version('ucr3')}"
    except PackageNotFoundError:
        return "ucr3 (not installed)"


def _logs_option(p, default):
    p.add_argument("--logs", default=default, help=f"logs root (default: $UCR3_LOGS or logs; now {default})")


def _overrides_and_staleness(p):
    p.add_argument(
        "overrides",
        nargs="*",
        metavar="KEY=VALUE",
        help="set a dotted config key (tolerance.n_samples=100), or sweep it (geometry.eta=1.1,1.36,1.8); values are TOML",
    )
    p.add_argument("--reuse-stale", action="store_true", help="keep complete runs made by another numerical core (default: redo them)")
    p.add_argument("--rerun", choices=RERUN, default=None, help="redo these runs even if complete: failed, stale or all")


def build_parser():
    """The ``ucr3`` parser, with the logs root's default from ``$UCR3_LOGS`` now (one parser per
    default, built once: argparse's translated strings cost about 25 ms a build, and tests call ``main`` hundreds of times)."""
    return _parser(default_logs())


@functools.lru_cache(maxsize=4)
def _parser(LOGS):
    parser = argparse.ArgumentParser(prog="ucr3", description="Tolerance analysis and calibration of a 3-UCR parallel manipulator.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _verbs_that_compute(sub, LOGS)
    _verbs_that_read(sub, LOGS)
    cli_runs.add_verbs(sub, functools.partial(_logs_option, default=LOGS))
    cli_workspace.add_verb(sub, functools.partial(_logs_option, default=LOGS))
    return parser


def _verbs_that_compute(sub, LOGS):
    """The subcommands that compute or write: paper, calibrate, run, export, measurements."""
    p = sub.add_parser(
        "paper",
        help="reproduce the paper's tables and figures into OUT/paper-reproduction.md",
        description="Recompute Table 2, Fig. 3 and Fig. 4 of the paper, check its claims, and write "
        "OUT/paper-reproduction.md with the figures (PNG + CSV) under OUT/figures.",
    )
    p.add_argument("--out", default="docs", help="output folder (default: docs)")
    p.add_argument("--n-poses", type=int, default=4096, help="workspace poses for Fig. 3 (default: 4096)")
    p.add_argument("--seed", type=int, default=0, help="seed of the Sobol workspace sample (default: 0)")
    p.set_defaults(func=_paper)
    _calibrate_parser(sub, LOGS)

    r = sub.add_parser(
        "run",
        help="run (or resume) a campaign from an experiment file",
        description="Expand the experiment file's sweep, skip the runs already complete, run the others "
        "in parallel, log every iteration (MCAP + rerun), update the catalog and write the results table.",
    )
    r.add_argument("config", help="experiment file (TOML), for instance experiments/tolerance_sweep.toml")
    _overrides_and_staleness(r)
    r.add_argument("--dry-run", action="store_true", help="list every run with its state and what would be done; write nothing (as 'ucr3 plan')")
    r.add_argument("--jobs", type=argtypes.jobs, default=None, help="parallel workers, 1 to 1024 (default: the file's execution.n_jobs, 2)")
    _logs_option(r, LOGS)
    r.add_argument("--backend", choices=BACKENDS, default=None, help=f"joblib backend (default: the file's, {DEFAULT_BACKEND})")
    r.add_argument("--scheduler", default=None, help="Dask scheduler address with --backend dask (tcp://host:port)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument(
        "--live",
        nargs="?",
        const="spawn",
        default=None,
        metavar="ADDR",
        help="also stream every run's recording to a rerun viewer while it computes: a new one on 127.0.0.1 "
        "(no ADDR; it keeps running after the campaign, and none is started when every run is complete), or a running "
        "one at ADDR (port, host:port or rerun+http://host:port/proxy); the files are the same",
    )
    r.set_defaults(func=_run)

    ex = sub.add_parser("export", help="export a campaign's runs to another tracker: mlflow (pip install -e '.[mlflow]' in a clone)")
    ex.add_argument("target", choices=("mlflow",))
    ex.add_argument("campaign")
    ex.add_argument("--tracking-uri", default=None, help="MLflow tracking URI (default: $MLFLOW_TRACKING_URI or ./mlruns), e.g. sqlite:///mlflow.db")
    _logs_option(ex, LOGS)
    ex.set_defaults(func=_export)

    me = sub.add_parser("measurements", help="measurement files: join a laser tracker's log to the controller's (ucr3 measurements join)")
    me_sub = me.add_subparsers(dest="action", required=True, metavar="ACTION")
    jo = me_sub.add_parser(
        "join",
        help="match each tracker row (time, target, x, y, z) to the controller row (time, r1, r2, r3[, pose]) nearest in time within "
        "--tolerance and write a tracker file (long format) that [calibration] frame = 'tracker' takes; unmatched rows are reported",
    )
    jo.add_argument("tracker", help="the tracker's log (.csv or .parquet): time (s), target, x, y, z (mm, tracker frame)")
    jo.add_argument("controller", help="the controller's log (.csv or .parquet): time (s), r1, r2, r3 (mm), optionally pose")
    jo.add_argument("--tolerance", default="0.05s", help="the largest time difference of a match, e.g. 0.05s or 50ms (default 0.05s)")
    jo.add_argument("--out", required=True, help="the tracker file to write (.csv or .parquet); OUT.unmatched.csv beside it holds the rows left out")
    jo.add_argument("--force", action="store_true", help="replace an existing file that is not a joined tracker file")
    jo.set_defaults(func=_measurements_join)
    mp = me_sub.add_parser(
        "plan",
        help="choose the poses to measure for a calibration from the experiment file's [workspace], for the smallest predicted "
        "position error over it; write their commanded lengths and expected poses (CSV) and print that prediction against random poses",
    )
    mp.add_argument("config", help="experiment file (TOML): its [geometry], [workspace] and [calibration] noise")
    mp.add_argument("--poses", type=int, required=True, metavar="N", help="poses to measure")
    mp.add_argument("--out", required=True, help="the plan to write (.csv)")
    mp.add_argument("--pool", type=int, default=2000, help="candidate poses of the workspace to choose from (default 2000)")
    mp.add_argument("--seed", type=int, default=0, help="seed of the candidates (default 0)")
    mp.add_argument("--force", action="store_true", help="replace an existing file that is not a plan")
    mp.set_defaults(func=_measurements_plan)


def _calibrate_parser(sub, LOGS):
    """``ucr3 calibrate``: a measurement file (base frame or tracker) to a calibrated geometry file."""
    c = sub.add_parser(
        "calibrate",
        help="calibrate from a measurement file and write the calibrated geometry",
        description="Identify the 23 parameter errors from a CSV or Parquet file with columns r1, r2, r3 "
        "(commanded lengths, mm), x_E, y_E, z_E (mm) and q0, q1, q2, q3 (unit quaternion); hold out a "
        "fraction of the poses for validation; write the calibrated geometry as JSON. A tracker file "
        "(columns pose, r1, r2, r3, target, x, y, z: one row per target observation, tracker frame) is "
        "calibrated with the registration and the target offsets (give each target's offset with --targets); "
        "its registration is written beside the geometry.",
    )
    c.add_argument("measurements", help="measurement file (.csv or .parquet)")
    c.add_argument("--out", help="geometry file to write (default: <logs>/calibrate_<stem>/<stem>.geometry.json); never one of the inputs")
    c.add_argument("--force", action="store_true", help="replace --out even when it is an existing file that ucr3 did not write")
    c.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD, help=f"solver (default: {DEFAULT_METHOD})")
    c.add_argument("--holdout", type=float, default=0.2, help="fraction of poses held out for validation (default: 0.2)")
    c.add_argument("--seed", type=int, default=0, help="seed of the hold-out split (default: 0)")
    c.add_argument("--geometry", help="start geometry file (default: the nominal design)")
    c.add_argument("--eta", type=float, default=None, help="structure scale of the nominal start (default: 1.36)")
    c.add_argument(
        "--max-iter",
        type=argtypes.max_iter,
        default=None,
        metavar="N",
        help="the solver's budget, 1 to 10000, as calibration.max_iter (default: 50): iterations of paper, 4 (23 + 1) residuals each for lm and map",
    )
    c.add_argument("--frame", choices=("base", "tracker"), default=None, help="the file's frame (default: tracker when it has pose, target, x, y, z columns)")
    c.add_argument(
        "--targets",
        type=argtypes.target,
        action="append",
        metavar="NAME=X,Y,Z",
        help="a tracker target's approximate offset from E, mm, platform frame (once per target, e.g. --targets T1=40,0,10)",
    )
    c.add_argument("--position-sigma", type=argtypes.positive, default=None, metavar="MM", help="a tracker file's position uncertainty, mm (default: 0.015)")
    _logs_option(c, LOGS)  # where the calibration run is logged
    c.set_defaults(func=_calibrate)


def _verbs_that_read(sub, LOGS):
    """The subcommands that read the logs (compare writes a comparison of them): completion, plan, verify, status, show, table, replay, compare."""
    co = sub.add_parser("completion", help="print the shell completion script (shtab): ucr3 completion bash > ~/.local/share/bash-completion/completions/ucr3")
    co.add_argument("shell", choices=("bash", "zsh", "tcsh"))
    co.set_defaults(func=_completion)

    pl = sub.add_parser(
        "plan",
        help="list every run of a campaign with its id, parameters and state, and what 'run' would do; writes nothing",
        description="States: complete, stale (made by another numerical core), failed, to do.",
    )
    pl.add_argument("config", help="experiment file (TOML)")
    _overrides_and_staleness(pl)
    _logs_option(pl, LOGS)
    pl.set_defaults(func=_plan)

    vf = sub.add_parser(
        "verify",
        help="check every file of the complete runs; mark damaged ones for redoing",
        description="Resume checks each complete run in O(1): its result.json and the sizes of its files. "
        "verify reads them all: SHA-256 against result.json, rerun rrd verify, the MCAP summary. A damaged "
        "run is marked 'damaged' in the catalog and redone by the next 'ucr3 run' of its campaign. "
        "Exit status 1 when any run is damaged.",
    )
    vf.add_argument("campaign", nargs="?", help="one campaign (default: all)")
    vf.add_argument("--rebuild-catalog", action="store_true", help="first rebuild the catalog from the run folders' result.json files")
    _logs_option(vf, LOGS)
    vf.set_defaults(func=_verify)

    st = sub.add_parser("status", help="runs per campaign and status, from the catalog")
    st.add_argument("campaign", nargs="?", help="one campaign: list its runs")
    _logs_option(st, LOGS)
    st.set_defaults(func=_status)

    sh = sub.add_parser("show", help="one run: parameters, status, metrics, files")
    sh.add_argument("run", help="run id (or a unique prefix)")
    sh.add_argument("--export", metavar="DIR", help="write what the run's kind exports (a design: allocation.csv and a [tolerances] fragment)")
    sh.add_argument("--force", action="store_true", help="with --export: replace existing files that ucr3 did not write")
    _logs_option(sh, LOGS)
    sh.set_defaults(func=_show)

    tb = sub.add_parser("table", help="the results table of a campaign (one row per run)")
    tb.add_argument("campaign")
    _logs_option(tb, LOGS)
    tb.add_argument("--format", choices=TABLE_FORMATS, default=TABLE_FORMATS[0])
    tb.add_argument(
        "--columns",
        nargs="+",
        default=None,
        metavar="COL",
        help="columns, by commas or spaces (default: parameters, seed, status and the main metrics)",
    )
    tb.add_argument("--last", action="store_true", help="only the runs of the campaign's latest ucr3 run (default: every complete run, all invocations)")
    tb.add_argument("--where", metavar="EXPR", help='only the runs for which it holds, e.g. "geometry.eta > 1.5 and position_p95 < 5"')
    tb.add_argument("--sort", metavar="COL", help="order by a column or a swept key (-COL: descending)")
    tb.set_defaults(func=_table)

    rp = sub.add_parser("replay", help="open a run's recording in the rerun viewer (or print its iterations)")
    rp.add_argument("run", help="run id (or a unique prefix)")
    rp.add_argument("--mcap", action="store_true", help="print the iteration table read back from the run's MCAP file")
    _logs_option(rp, LOGS)
    rp.set_defaults(func=_replay)

    cp = sub.add_parser(
        "compare",
        help="runs side by side, grouped by every swept key: table, PNG plots with their values, a comparison recording",
        description="Compare runs (by id) or all complete runs of a campaign against a swept key, never pooling "
        "the other swept keys: each of their combinations is its own line (or panel), the seeds give the mean, "
        "each point carries its 95 % interval, and a second row shows each design minus the baseline (paired). "
        "Writes, into a folder named from the arguments: runs.csv, a PNG per plot with a CSV "
        "of exactly what it shows, and runs.rrd with each run under /runs/<its swept values>/ and a blueprint "
        "that overlays the runs per metric.",
    )
    cp.add_argument("runs", nargs="*", help="run ids (or unique prefixes)")
    cp.add_argument("--campaign", help="compare the runs of this campaign (every complete run; --last for its latest invocation's)")
    cp.add_argument("--last", action="store_true", help="with --campaign: only the runs of its latest ucr3 run")
    cp.add_argument("--by", help="dotted key to compare against, e.g. geometry.eta")
    cp.add_argument("--metric", help="metric of the main plot (default: each run kind's own, its default_metric); an unknown one lists those available")
    cp.add_argument(
        "--baseline",
        help="the value of --by that every other design is compared with: a second panel shows each design minus it, with the 95 %% interval "
        "of the paired difference (default: the first value)",
    )
    cp.add_argument("--out", help="output folder (default: <logs>/<campaign>/compare/by_<KEY>[_<METRIC>][_baseline_<VALUE>] or <logs>/compare/<ids>_by_<KEY>)")
    cp.add_argument("--force", action="store_true", help="with --out: write into a folder that holds files no comparison wrote, replacing those of its names")
    _logs_option(cp, LOGS)
    cp.set_defaults(func=_compare)


def _measurements_plan(args):
    from .execution.plan_measurements import plan_measurements

    for line in plan_measurements(args.config, args.poses, args.out, pool=args.pool, seed=args.seed, force=args.force).lines():
        print(line)
    return EXIT_OK


def _measurements_join(args):
    from .io.join import join_logs, parse_seconds

    report = join_logs(args.tracker, args.controller, args.out, parse_seconds(args.tolerance), force=args.force)
    print(f"wrote {report.out}: {report.n_matched} of {report.n_rows} tracker rows matched, {report.n_poses} poses")
    if report.n_unmatched:
        shown = ", ".join(str(r) for r in report.first_unmatched) + (", ..." if report.n_unmatched > len(report.first_unmatched) else "")
        print(
            f"ucr3 measurements join: {report.n_unmatched} tracker rows have no controller row within {args.tolerance} (rows {shown}): "
            f"left out, listed in {report.unmatched_file}",
            file=sys.stderr,
        )
    return EXIT_OK


#: Verbs that leave nothing running when they return, after which :func:`entry` ends the process at once.
QUICK_EXIT = ("compare", "show", "status", "table")


def entry():
    """The ``ucr3`` command (its console script, and ``python -m pipeline``): :func:`main`; after
    a verb of :data:`QUICK_EXIT` the process then ends at once, its output flushed, instead of
    tearing down the modules of the numerics and the plots one by one (0.4 s after ``ucr3
    compare``, time a user waits for nothing). Such a verb has closed every file it wrote and
    ended its helper processes and threads before it returns; tests call :func:`main`. Under a
    tracer or profiler (coverage, ``python -m cProfile -m pipeline``) the process exits as usual,
    so that they can write their reports."""
    argv = sys.argv[1:]
    code = main(argv)
    watched = sys.gettrace() is not None or sys.getprofile() is not None  # coverage, cProfile: they report at the normal exit
    if next((a for a in argv if not a.startswith("-")), None) in QUICK_EXIT and not watched:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except OSError:  # a reader that stopped (head, less): nothing more to say
            pass
        os._exit(code or 0)
    return code


def main(argv=None):
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)  # KEY=VALUE overrides may also come after the options
    if extra:
        if hasattr(args, "overrides") and all("=" in x and not x.startswith("-") for x in extra):
            args.overrides = [*args.overrides, *extra]
        else:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return args.func(args)
    except BrokenPipeError:  # the output piped to a reader that stopped (head, less): not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except KeyboardInterrupt:
        print(f"ucr3 {args.command}: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    except ValueError as exc:
        print(terminal_safe(f"ucr3 {args.command}: error: {exc}"), file=sys.stderr)
        return EXIT_BAD_INPUT
    except RunFailed as exc:  # a run that failed: its traceback is in its folder
        print(terminal_safe(f"ucr3 {args.command}: {exc}"), file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:  # disk full, no permission, ...: one line (files are written atomically: nothing half-written)
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(terminal_safe(f"ucr3 {args.command}: error: {exc.strerror or exc}{where}"), file=sys.stderr)
        return EXIT_FAILED
    except MemoryError as exc:
        print(f"ucr3 {args.command}: error: out of memory ({exc}): make the problem smaller (fewer poses, samples or runs)", file=sys.stderr)
        return EXIT_FAILED
    except sqlite3.Error as exc:  # the catalog's database could not be written (disk full, I/O error)
        from .tracking.store import CATALOG_NAME

        where = f" ({pathlib.Path(args.logs) / CATALOG_NAME})" if getattr(args, "logs", None) else ""
        print(f"ucr3 {args.command}: error: the catalog{where} could not be written: {exc}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
