"""Two runs' ``results.json`` compared leaf by leaf: the check that a change of speed or
structure changes no number.

:func:`leaves` walks a results tree, leaving out the keys that hold timings
(:data:`TIMING_KEYS`); :func:`numeric_leaves` keeps its numbers; :func:`compare` reports,
per section, how many numeric leaves differ beyond a relative tolerance and which differ at
the printed digits. ``python analysis/compare_results.py A/results.json B/results.json``
is the command line.

Examples
--------
>>> a = {"s": {"x": 1.0, "wall_s": 3.0, "v": [1, 2.5]}}
>>> b = {"s": {"x": 1.0, "wall_s": 9.0, "v": [1, 2.6]}}
>>> numeric_leaves(a) == {"s.x": 1.0, "s.v[0]": 1, "s.v[1]": 2.5}
True
>>> compare(a, b)["s"]["differ"]
1
"""
from __future__ import annotations

import math

__all__ = ["TIMING_KEYS", "NOISE", "leaves", "numeric_leaves", "compare"]

#: Parts of the keys that hold timings (never compared).
TIMING_KEYS = ("wall", "cpu_s", "build_s", "timing_s", "products_per_s", "_s_runs")
#: Values below this in both runs are rounding noise around zero, counted apart.
NOISE = 1e-12


def leaves(tree, path=""):
    """``(path, value)`` of every leaf of ``tree`` (timing keys skipped)."""
    if isinstance(tree, dict):
        for key, sub in tree.items():
            if not any(s in str(key) for s in TIMING_KEYS):
                yield from leaves(sub, f"{path}.{key}" if path else str(key))
    elif isinstance(tree, list):
        for i, sub in enumerate(tree):
            yield from leaves(sub, f"{path}[{i}]")
    else:
        yield path, tree


def numeric_leaves(tree):
    """``{path: number}`` of every numeric leaf of ``tree`` (timing keys left out)."""
    return {path: v for path, v in leaves(tree) if _is_number(v)}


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
