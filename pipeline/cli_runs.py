"""The ``ucr3`` verbs that look after what a user keeps: runs (``tag``, ``note``, ``gc``) and the
viewers ucr3 started (``viewer list``, ``viewer stop``); their parsers, added by
:func:`add_verbs`, and their handlers (the rest of the command is :mod:`.cli`)."""

from .io.files import terminal_safe

EXIT_OK = 0


def _run_folder(logs, run):
    """The folder of a run (id or unique prefix) and its id; ValueError when it has none yet."""
    from .views.queries import find_run

    row = find_run(logs, run)
    if not row.path.is_dir():
        raise ValueError(f"run {row.run_id} has no folder yet ({row.status}): tag it once it has run")
    return row


def _tag(args):
    from .tracking.annotations import annotate, parse_tags

    row = _run_folder(args.logs, args.run)
    data = annotate(row.path, tags=parse_tags(args.tags), remove=args.remove or ())
    shown = ", ".join(f"{k}={v}" for k, v in sorted(data["tags"].items())) or "none"
    print(terminal_safe(f"{row.run_id}: tags {shown}"))
    return EXIT_OK


def _note(args):
    from .tracking.annotations import annotate, note_lines, read_annotations

    row = _run_folder(args.logs, args.run)
    text = " ".join(args.text)
    data = annotate(row.path, note=text) if text else read_annotations(row.path)
    print(terminal_safe("\n".join([f"run {row.run_id}", *(note_lines(data) or ["  no tags or notes"])])))
    return EXIT_OK


def _gc(args):
    from .execution.gc import CATEGORIES, gc, report_lines

    chosen = tuple(c for c in CATEGORIES if getattr(args, c)) or CATEGORIES
    report = gc(args.logs, args.campaign, chosen, yes=args.yes and not args.dry_run)
    for line in report_lines(report):
        print(terminal_safe(line))
    return EXIT_OK


def _viewer(args):
    from .tracking import viewers

    if args.action == "list":
        found = viewers.running()
        for v in found:
            print(f"pid {v.pid}: {v.web_url or v.url}" + ("" if v.web_url else " (native)") + f"; stop it with {v.stop_command()}")
        if not found:
            print("no viewer that ucr3 started is running")
        return EXIT_OK
    stopped = viewers.stop(args.pid)
    print(f"stopped {len(stopped)} viewer(s)" + (": pid " + ", ".join(str(v.pid) for v in stopped) if stopped else ""))
    return EXIT_OK


def add_verbs(sub, logs_option):
    """Add ``tag``, ``note`` and ``gc`` to the subparsers ``sub`` (``logs_option(parser)`` adds ``--logs``)."""
    tg = sub.add_parser("tag", help="tag a run (KEY=VALUE; shown by show and table, exported to MLflow): ucr3 tag RUN reviewed=yes")
    tg.add_argument("run", help="run id (or a unique prefix)")
    tg.add_argument("tags", nargs="*", metavar="KEY=VALUE", help="tags to set (none: print the run's tags)")
    tg.add_argument("--remove", nargs="+", metavar="KEY", help="tags to remove")
    logs_option(tg)
    tg.set_defaults(func=_tag)

    nt = sub.add_parser("note", help="add a note to a run (or print its notes): ucr3 note RUN the encoder of limb 2 was replaced")
    nt.add_argument("run", help="run id (or a unique prefix)")
    nt.add_argument("text", nargs="*", help="the note (none: print the run's tags and notes)")
    logs_option(nt)
    nt.set_defaults(func=_note)

    gcp = sub.add_parser(
        "gc",
        help="delete failed, stale and superseded runs (listed with sizes; deleted only with --yes; never a complete run of a campaign's latest invocation)",
    )
    gcp.add_argument("campaign", nargs="?", help="one campaign (default: every campaign of the catalog)")
    gcp.add_argument("--failed", action="store_true", help="runs that failed, were interrupted or are damaged")
    gcp.add_argument("--stale", action="store_true", help="complete runs of another numerical core, of earlier invocations")
    gcp.add_argument("--superseded", action="store_true", help="complete runs of earlier invocations (other overrides, another version of the file)")
    gcp.add_argument("--dry-run", action="store_true", help="only list what would be deleted (the default without --yes)")
    gcp.add_argument("--yes", action="store_true", help="delete them")
    logs_option(gcp)
    gcp.set_defaults(func=_gc)

    vw = sub.add_parser("viewer", help="the rerun viewers ucr3 started (ucr3 run --live, ucr3 replay): list them, or stop them (their whole process groups)")
    vw.add_argument("action", choices=("list", "stop"))
    vw.add_argument("pid", nargs="?", type=int, help="with stop: the viewer's PID (default: every viewer ucr3 started)")
    vw.set_defaults(func=_viewer)
