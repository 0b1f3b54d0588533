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
import math
import sys

SKIP = ("wall", "cpu_s", "build_s", "timing_s", "products_per_s", "_s_runs")
NOISE = 1e-12


def leaves(tree, path=""):
    """``(path, value)`` of every leaf of ``tree`` (timing keys skipped)."""
    if isinstance(tree, dict):
        for key, sub in tree.items():
            if not any(s in str(key) for s in SKIP):
                yield from leaves(sub, f"{path}.{key}" if path else str(key))
    elif isinstance(tree, list):
        for i, sub in enumerate(tree):
            yield from leaves(sub, f"{path}[{i}]")
    else:
        yield path, tree


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def compare(a, b, tol=0.0, digits=4):
    """Per section of ``a``: a dict with ``leaves``, ``differ``, ``max_rel``,
    ``digits_differ`` (list of (path, a, b)), ``noise`` (pairs below 1e-12), ``other``
    (non-numeric leaves that differ) and ``missing`` (paths of ``a`` absent in ``b``)."""
    out = {}
    for section, tree in a.items():
        if section not in b:
            out[section] = {"missing": [section]}
            continue
        other = dict(leaves(b[section], section))
        rep = {"leaves": 0, "differ": 0, "max_rel": 0.0, "digits_differ": [], "noise": 0,
               "other": [], "missing": []}
        for path, x in leaves(tree, section):
            if path not in other:
                rep["missing"].append(path)
                continue
            y = other[path]
            if not (_is_number(x) and _is_number(y)):
                if x != y:
                    rep["other"].append((path, x, y))
                continue
            rep["leaves"] += 1
            if x == y or (math.isnan(x) and math.isnan(y)):
                continue
            scale = max(abs(x), abs(y))
            rel = abs(x - y) / scale if scale > 0 else math.inf
            if rel > tol:
                rep["differ"] += 1
            if scale < NOISE:
                rep["noise"] += 1
                continue
            rep["max_rel"] = max(rep["max_rel"], rel)
            if f"{x:.{digits}g}" != f"{y:.{digits}g}":
                rep["digits_differ"].append((path, x, y))
        out[section] = rep
    return out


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
