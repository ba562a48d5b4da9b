"""``ucr3 workspace``: what a robot can reach (its parser, added by :func:`add_verb`, and its
handler; :mod:`pipeline.views.reach` computes and draws)."""

from .io.files import terminal_safe


def _workspace(args):
    import pathlib

    from .config import load_campaign
    from .views.reach import workspace_report

    if (args.config is None) == (args.geometry is None):
        raise ValueError("give an experiment file, or --geometry FILE (one of them)")
    overrides = list(args.overrides) or None
    if args.config is not None:  # its base config (the sweep not applied); a [workspace] that reaches nothing is what this verb is for
        source, name = args.config, pathlib.Path(args.config).stem
        campaign = load_campaign(args.config, overrides, check_workspace=False)
    else:
        source, name = f"the geometry file {args.geometry}", pathlib.Path(args.geometry).stem
        raw = {"experiment": {"name": "workspace", "kind": "tolerance"}, "geometry": {"file": str(pathlib.Path(args.geometry).resolve())}}
        campaign = load_campaign(raw, overrides, check_workspace=False)
    lines, _path = workspace_report(
        campaign.base.geometry, campaign.base.workspace, name=name, source=source, fraction=args.fraction, out=args.out, logs_root=args.logs, force=args.force
    )
    print(terminal_safe("\n".join(lines)))
    return 0


def add_verb(sub, logs_option):
    """Add ``workspace`` to the subparsers ``sub`` (``logs_option(parser)`` adds ``--logs``)."""
    from .options import DEFAULT_FRACTION

    ws = sub.add_parser(
        "workspace",
        help="what a geometry reaches within its stroke and conditioning: heights, tilts, volume, "
        "what its [workspace] keeps, a [workspace] that keeps a stated fraction, and a PNG",
    )
    ws.add_argument("config", nargs="?", help="an experiment file (its geometry and [workspace]; the sweep not applied)")
    ws.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="set a config key, as for ucr3 run (geometry.eta=1.8, workspace.stroke=[300,500])")
    ws.add_argument("--geometry", metavar="FILE", help="a geometry JSON file instead of an experiment file (a calibrated robot)")
    ws.add_argument(
        "--fraction", type=float, default=DEFAULT_FRACTION, help=f"the share of its candidates the suggested [workspace] keeps (default {DEFAULT_FRACTION})"
    )
    ws.add_argument("--out", metavar="PNG", help="the figure (default: <logs>/workspace/<name>.png)")
    ws.add_argument("--force", action="store_true", help="with --out: replace an existing file")
    logs_option(ws)
    ws.set_defaults(func=_workspace)
