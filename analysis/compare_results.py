"""Compare two runs' ``results.json``: every numeric leaf, section by section.

Usage::

    python analysis/compare_results.py BEFORE/results.json AFTER/results.json \
        [--tol 0] [--sections a,b] [--digits 4] [--show 10]

For every section in both files it prints the number of numeric leaves compared, how many
differ by more than ``--tol`` (relative to the larger magnitude; 0 means bit for bit),
the largest relative difference, and the leaves whose ``--digits``-significant-digit
rendering differs (the report prints numbers with 4), leaving out values below 1e-12 in
both runs (rounding noise around zero) and counting them apart. Timing keys (any key
containing ``wall``, ``cpu_s``, ``build_s``, ``timing_s``, ``products_per_s``) are
skipped; strings and booleans that differ are listed too. Exit code 1 when a leaf
differs beyond ``--tol`` or is missing.

This is the check behind "a change of speed changes no number": run ``symmotor
reproduce`` before and after into two folders and compare with ``--tol 0``.
"""
from __future__ import annotations

import argparse
import json
import sys

from symmotor.reproduce.compare import NOISE, compare


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--tol", type=float, default=0.0,
                    help="relative tolerance (default 0: bit for bit)")
    ap.add_argument("--sections", help="comma-separated sections (default: all of BEFORE)")
    ap.add_argument("--digits", type=int, default=4, help="significant digits (default 4)")
    ap.add_argument("--show", type=int, default=10, help="differences listed per section")
    args = ap.parse_args(argv)
    with open(args.before) as f:
        a = json.load(f)
    with open(args.after) as f:
        b = json.load(f)
    if args.sections:
        names = args.sections.split(",")
        unknown = [n for n in names if n not in a]
        if unknown:
            ap.error(f"--sections: {unknown} not in {args.before}; it has {sorted(a)}")
        a = {n: a[n] for n in names}
    report = compare(a, b, args.tol, args.digits)
    total = {"leaves": 0, "differ": 0, "missing": 0}
    for section, rep in report.items():
        if "leaves" not in rep:
            print(f"{section}: missing in {args.after}")
            total["missing"] += 1
            continue
        total["leaves"] += rep["leaves"]
        total["differ"] += rep["differ"]
        total["missing"] += len(rep["missing"])
        print(f"{section}: {rep['leaves']} numeric leaves, {rep['differ']} differ beyond "
              f"{args.tol:g}, largest relative difference {rep['max_rel']:.2g}, "
              f"{len(rep['digits_differ'])} differ at {args.digits} significant digits"
              f" ({rep['noise']} more below {NOISE:g} in both), {len(rep['other'])} "
              f"other leaves differ, {len(rep['missing'])} missing")
        for path, x, y in (rep["digits_differ"] + rep["other"])[:args.show]:
            print(f"    {path}: {x!r} -> {y!r}")
    print(f"all: {total['leaves']} numeric leaves, {total['differ']} differ beyond "
          f"{args.tol:g}, {total['missing']} missing")
    return 1 if total["differ"] or total["missing"] else 0


if __name__ == "__main__":
    sys.exit(main())
