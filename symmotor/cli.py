"""Command line: ``symmotor reproduce``, ``symmotor sweep``, ``symmotor bench`` and
``symmotor sections``.

Every option is parsed and checked before any work starts (:func:`parse_plan`). Errors end
in one line ``symmotor: error: MESSAGE`` on stderr (``--debug``: with the traceback) and
exit status 2 for an invalid command line, 1 for a failure while running; Ctrl-C exits
with 130, naming the interrupted section. With ``--json`` stdout holds only JSON.
"""
from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

__all__ = ["main", "parse_plan"]


def parse_plan(only, set_items, sections, notes=None):
    """The sections and options of ``reproduce --only ONLY --set ITEM...``, checked.

    A pure function: nothing runs and nothing is printed.

    Parameters
    ----------
    only : str or None
        Comma-separated section names; ``None`` selects every section. Names are
        stripped; a repeated name runs once.
    set_items : list of str or None
        ``KEY=VALUE`` items; keys must be accepted by a selected section and values pass
        the key's validator (:data:`symmotor.reproduce.report.OPTIONS`).
    sections : dict
        Section name -> :class:`symmotor.reproduce.report.Section`.
    notes : list, optional
        Receives remarks for the user (a repeated name).

    Returns
    -------
    names : list of str
        Sections in run order.
    options : dict
        Key -> value (str).

    Raises
    ------
    symmotor.reproduce.report.PlanError
        With a one-line message naming the offending token (``.token``).

    Examples
    --------
    >>> from symmotor.reproduce.report import Section
    >>> reg = {"a": Section("a", None, "A", 1), "b": Section("b", None, "B", 2, ("strategy",))}
    >>> parse_plan("b, a,a", ["strategy=bayes"], reg)
    (['a', 'b'], {'strategy': 'bayes'})
    >>> parse_plan(",", [], reg)
    Traceback (most recent call last):
    ...
    symmotor.reproduce.report.PlanError: --only ',': no section named '' (empty name)
    """
    from symmotor.reproduce.report import PlanError, check_plan
    if only is None:
        names = list(sections)
    else:
        tokens = [t.strip() for t in only.split(",")]
        if "" in tokens:
            raise PlanError(f"--only {only!r}: no section named '' (empty name)", "")
        names = list(dict.fromkeys(tokens))
        repeated = [n for n in names if tokens.count(n) > 1]
        if repeated and notes is not None:
            notes.append(f"--only names {', '.join(map(repr, repeated))} more than once; "
                         "running each once")
    options = {}
    for item in set_items or ():
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key:
            raise PlanError(f"--set {item!r}: expected KEY=VALUE", item)
        if options.get(key, value) != value:
            raise PlanError(f"--set {item!r}: key {key!r} is already set to "
                            f"{options[key]!r}", item)
        options[key] = value
    try:
        names = check_plan(names, options, sections)
    except PlanError as exc:
        prefix = "--only: " if not str(exc).startswith("--") else ""
        raise PlanError(prefix + str(exc), exc.token) from None
    return names, options


def _check_folder(path, opt):
    """``PlanError`` unless ``path`` is, or can be made, a folder."""
    from symmotor.reproduce.report import PlanError
    p = Path(path)
    for q in (p, *p.parents):
        if q.exists():
            if not q.is_dir():
                what = "is an existing file" if q == p else f"is inside the file {str(q)!r}"
                raise PlanError(f"{opt} {str(p)!r} {what}; it must name a folder", str(p))
            return


def _check_file(path, opt):
    """``PlanError`` unless ``path`` can be written as a file."""
    from symmotor.reproduce.report import PlanError
    p = Path(path)
    if p.is_dir():
        raise PlanError(f"{opt} {str(p)!r} is a folder; it must name a file", str(p))
    _check_folder(p.parent, opt)


def _reproduce(args):
    from symmotor.reproduce.report import PlanError
    if args.jobs is not None and args.jobs < 1:
        raise PlanError(f"--jobs {args.jobs}: must be at least 1", str(args.jobs))
    _check_folder(args.out, "--out")
    import matplotlib
    matplotlib.use("Agg")
    from symmotor.reproduce import sections as experiments  # noqa: F401  (registers the sections)
    from symmotor.reproduce.report import SECTIONS, SectionFailed, run_sections
    notes = []
    names, options = parse_plan(args.only, args.set, SECTIONS, notes)
    for note in notes:
        print(f"symmotor: note: {note}", file=sys.stderr)
    try:
        from symmotor.util.parallel import threads
        _, text = run_sections(names, args.out, quick=args.quick, seed=args.seed,
                               options=options,
                               jobs=threads() if args.jobs is None else args.jobs)
    except SectionFailed as exc:
        if args.json:
            sys.stdout.write(exc.text + "\n")
        raise
    if args.json:
        sys.stdout.write(text + "\n")
    else:
        print(f"wrote {args.out}/results.json and {args.out}/report.md", file=sys.stderr)
    return 0


def _bench(args):
    import json
    if args.out:
        _check_file(args.out, "--out")
    if args.task1:
        _check_folder(args.reproduce_out, "--reproduce-out")
    from symmotor.reproduce.bench import run_benchmark, summary
    from symmotor.util.io import json_default, write_atomic
    res = run_benchmark(quick=args.quick, task1=args.task1, out_dir=args.reproduce_out)
    text = json.dumps(res, indent=2, default=json_default)
    if args.out:
        write_atomic(args.out, text + "\n")
        print(f"wrote {args.out}", file=sys.stderr)
    if args.json:
        sys.stdout.write(text + "\n")
    else:
        print(summary(res))
    return 0


def _sweep(args):
    import importlib
    import json
    from symmotor.reproduce.report import PlanError
    if args.report is not None:
        if args.sections:
            raise PlanError(f"sweep: give sections to run or --report DIR, not both "
                            f"(got {args.sections!r})", args.sections)
        _check_folder(args.report, "--report")
        from symmotor.reproduce.sweep import write_report
        res = write_report(args.report, criteria=args.criterion or (),
                           variables=args.var or None)
        if args.json:
            sys.stdout.write(json.dumps(res, indent=2) + "\n")
        else:
            print(f"wrote {res['report']} and {len(res['figures'])} figure(s)",
                  file=sys.stderr)
        return 0
    if not args.sections:
        raise PlanError("sweep: give SECTION[,SECTION] to run, or --report DIR", "")
    for opt, given in (("--criterion", args.criterion), ("--var", args.var)):
        if given:
            raise PlanError(f"sweep: {opt} goes with --report DIR", given[0])
    if args.workers is not None and args.workers < 1:
        raise PlanError(f"--workers {args.workers}: must be at least 1", str(args.workers))
    _check_folder(args.out, "--out")
    if args.shared is not None:
        _check_folder(args.shared, "--shared")
    import matplotlib
    matplotlib.use("Agg")
    from symmotor.reproduce import sections as experiments  # noqa: F401
    for module in args.imports or ():
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise PlanError(f"--import {module!r}: {exc}", module) from None
    from symmotor.reproduce.report import SECTIONS
    from symmotor.reproduce.sweep import SweepFailed, parse_sweep, run_sweep
    notes = []
    try:
        names, options = parse_plan(args.sections, args.set, SECTIONS, notes)
    except PlanError as exc:
        msg = str(exc)
        raise PlanError("sections" + msg[len("--only"):] if msg.startswith("--only") else msg,
                        exc.token) from None
    for note in notes:
        print(f"symmotor: note: {note.replace('--only names', 'sections name')}",
              file=sys.stderr)
    plan = parse_sweep(names, args.seeds, args.grid, options, quick=args.quick,
                       imports=args.imports)
    summary = run_sweep(plan, args.out, workers=args.workers, scheduler=args.scheduler,
                        shared=args.shared)
    if args.json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    else:
        print(f"sweep: {summary['ok']} of {summary['jobs']} jobs ok ({summary['ran']} run, "
              f"{summary['skipped']} already complete, {summary['failed']} failed) in "
              f"{summary['wall_s']:.0f} s; store {summary['store']}", file=sys.stderr)
    if summary["failed"]:
        raise SweepFailed(summary)
    return 0


def _list_sections(args):
    from symmotor.reproduce import sections as experiments  # noqa: F401
    from symmotor.reproduce.report import SECTIONS
    for s in sorted(SECTIONS.values(), key=lambda s: (s.order, s.name)):
        print(f"{s.name:24s} {s.title}")
    return 0


def _parser():
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true",
                        help="print tracebacks of errors (default: one line)")
    parser = argparse.ArgumentParser(prog="symmotor", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("reproduce", parents=[common],
                         help="run the thesis reproduction and write a report")
    rep.add_argument("--only", metavar="SECTION[,SECTION]",
                     help="comma-separated sections to run (default: all)")
    rep.add_argument("--quick", action="store_true",
                     help="shrink long experiments (seconds, for tests)")
    rep.add_argument("--out", default="out",
                     help="output folder (default: out); results of other sections already "
                          "in it are kept")
    rep.add_argument("--json", action="store_true",
                     help="print the results JSON on stdout and nothing else")
    rep.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    rep.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="section option, e.g. strategy=bayes (repeatable; the key must "
                          "be one a selected section accepts)")
    rep.add_argument("--jobs", type=int, default=None, metavar="N",
                     help="sections run at once, each in its own process (default: the "
                          "cores this process may use; 1: one after the other)")
    rep.set_defaults(func=_reproduce)
    swp = sub.add_parser("sweep", parents=[common],
                         help="run sections over seeds and a grid of options on "
                              "dask.distributed; --report DIR for the statistics")
    swp.add_argument("sections", nargs="?", metavar="SECTION[,SECTION]",
                     help="comma-separated sections every job runs")
    swp.add_argument("--seeds", default="0", metavar="SEEDS",
                     help="seeds: N, A-B (inclusive) or a comma-separated mix "
                          "(default: 0)")
    swp.add_argument("--grid", action="append", metavar="KEY=V1,V2,...",
                     help="a grid axis over the --set key KEY (repeatable: the grid is "
                          "the product)")
    swp.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="section option fixed for every job (repeatable)")
    swp.add_argument("--out", default="sweep",
                     help="sweep folder (default: sweep): jobs/, shared/, sweep.zarr; "
                          "jobs complete in it are skipped")
    swp.add_argument("--shared", metavar="FOLDER",
                     help="folder of the per-seed trained models and checkpoints "
                          "(default: OUT/shared); sweeps given the same folder reuse "
                          "each other's models")
    where = swp.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N",
                       help="worker processes of the local cluster (default: one per "
                            "core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on this dask scheduler (tcp://host:port or a scheduler "
                            "file) instead of a local cluster")
    swp.add_argument("--quick", action="store_true",
                     help="shrink long experiments (seconds, for tests)")
    swp.add_argument("--import", dest="imports", action="append", metavar="MODULE",
                     help="import MODULE first, in this process and on every worker "
                          "(to register sections of your own; repeatable)")
    swp.add_argument("--json", action="store_true",
                     help="print only a JSON summary on stdout")
    swp.add_argument("--report", metavar="DIR",
                     help="write DIR/sweep.md and DIR/figures/ from DIR/sweep.zarr "
                          "instead of running")
    swp.add_argument("--criterion", action="append", metavar="EXPR",
                     help="with --report: fraction of seeds meeting VARIABLE OP VALUE, "
                          "e.g. 'task1.rms_mm.total<=4' or 'task3_stable.verdict==x' "
                          "(repeatable)")
    swp.add_argument("--var", action="append", metavar="PATTERN",
                     help="with --report: variables to tabulate and draw (names or glob "
                          "patterns; repeatable; default: all, figures for up to 12)")
    swp.set_defaults(func=_sweep)
    ben = sub.add_parser("bench", parents=[common],
                         help="time the compiled controller against numpy and "
                         "the distal teacher's gradient (thesis scale)")
    ben.add_argument("--json", action="store_true",
                     help="print the benchmark JSON on stdout and nothing else")
    ben.add_argument("--quick", action="store_true",
                     help="small nets and short reaches (seconds, for tests)")
    ben.add_argument("--task1", action="store_true",
                     help="also run task 1 with the distal teacher beside feedback-error "
                          "learning (minutes)")
    ben.add_argument("--reproduce-out", default="out", metavar="DIR",
                     help="reproduce output folder whose models/ hold (or receive) the "
                          "kinematic nets for --task1 (default: out)")
    ben.add_argument("--out", metavar="FILE", help="also write the JSON to FILE")
    ben.set_defaults(func=_bench)
    sub.add_parser("sections", parents=[common],
                   help="list the reproduce sections").set_defaults(func=_list_sections)
    return parser


def _error_line(exc):
    from symmotor.reproduce.report import PlanError, SectionFailed
    from symmotor.reproduce.sweep import SweepFailed
    msg = " ".join(str(exc).split())
    if not isinstance(exc, (PlanError, SectionFailed, SweepFailed)):
        msg = f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__
    return f"symmotor: error: {msg}"


def main(argv=None):
    """Entry point of the ``symmotor`` console script; returns the exit status.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).
    """
    args = _parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt as exc:
        where = getattr(exc, "section", None)
        msg = (f"interrupted during section {where}; finished sections and checkpoints are "
               "intact" if where else "interrupted")
        print(f"symmotor: {msg}", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001  (every failure ends in one named line)
        from symmotor.reproduce.report import PlanError, SectionFailed
        if args.debug:
            if isinstance(exc, SectionFailed):
                for _, tb in exc.failures.values():
                    print(tb, file=sys.stderr)
            traceback.print_exc()
        print(_error_line(exc), file=sys.stderr)
        return 2 if isinstance(exc, PlanError) and not isinstance(exc, SectionFailed) else 1


if __name__ == "__main__":
    sys.exit(main())
