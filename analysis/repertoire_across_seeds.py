"""The repertoire across seeds: how often each strategy keeps its contexts, from sweeps of
``task3_stable``, ``alternating``, ``three_contexts`` and ``paradigms``.

Reads the finished jobs of one or more sweep folders (``OUT/jobs/*/results.json`` with
their ``job.json``: seed and grid point) and prints, per section and strategy, the count of
seeds meeting each target with its 95 % Wilson interval, separately for the seeds on which
constants were chosen (``--chosen``, default 0-19) and the held-out ones (a grid axis
other than the strategy, e.g. ``id_velocity``, is named beside the strategy):

- ``task3_stable``: outcome ``retained``; the largest lambda cycle-map multiplier; where
  the job reports it, whether the forward models' likelihood favours each context's own
  module with module 1 or 2 driving, and whether task 1's module has sigma^2 <= 0.5;
- ``alternating``: outcome ``retained`` after the blocks; the half-strength block
  expressed as a blend or by a module of its own; both retention ratios <= 1.25;
- ``three_contexts``: outcome ``retained``; exactly one module engaged per new context
  (2) and none in the control session; the largest multiplier;
- ``paradigms``: each phenomenon shown by ``paradigms.CRITERIA``; the recovery effects
  carried by expression.

Nothing is simulated here. Usage::

    python analysis/repertoire_across_seeds.py SWEEP_DIR [SWEEP_DIR...] [--chosen 0-19]
        [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from symmotor.reproduce.sweep import parse_seeds


def wilson(k, n, z=1.96):
    """95 % Wilson score interval of ``k`` successes in ``n`` trials, as fractions."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def _jobs(folders):
    for folder in folders:
        for res in sorted(Path(folder).glob("jobs/*/results.json")):
            job = json.loads((res.parent / "job.json").read_text())
            if job.get("status") == "ok":
                yield job, json.loads(res.read_text())


def _task3(r, s):
    st = r["comparison"][s]
    mu = max(abs(v["multiplier"]) for v in st["stability"].values())
    out = {"retained": st["outcome"] == "retained", "max_multiplier": mu}
    ev = st.get("evidence")
    if ev:   # which module the forward models' likelihood favours, modules 1 / 2 driving
        for c, own in (("context1", 1), ("context2", 2)):
            out[f"{c}_favours_module_{own}"] = all(
                ev[c][f"module_{d}"]["favoured"] == own for d in (1, 2))
        out["task1_module_sigma2_le_0.5"] = ev["sig2"][0] <= 0.5
    return out


def _alternating(r, s):
    st = r["strategies"][s]
    return {"retained": st["outcome_after"] == "retained",
            "half_blend_or_own": st["half_expressed_by"] in ("blend", "own module"),
            "retention_within_1.25": max(st["retention_ratio"].values()) <= 1.25}


def _three(r, s):
    st = r["strategies"][s]
    mu = max(c["stability"]["multiplier_abs"] for c in st["contexts"].values())
    return {"retained": st["outcome"] == "retained",
            "one_module_per_new_context": st["modules_engaged"] == 2,
            "control_engages_none": st["control_modules_engaged"] == 0,
            "max_multiplier": mu}


def _paradigms(r, s):
    out = {}
    for p, v in r.items():
        if isinstance(v, dict) and s in v and isinstance(v[s], dict) and "shown" in v[s]:
            out[p] = bool(v[s]["shown"])
    mech = r.get("diagnostics", {}).get(s, {}).get("mechanism", {})
    for p, m in mech.items():
        out[f"{p}_by_expression"] = m.get("carried_by") == "expression"
    return out


READERS = {"task3_stable": _task3, "alternating": _alternating,
           "three_contexts": _three, "paradigms": _paradigms}


def tally(folders, chosen):
    """``{section: {strategy: {"chosen"|"held-out": {metric: [values per seed]}}}}``."""
    out = {}
    for job, res in _jobs(folders):
        group = "chosen" if job["seed"] in chosen else "held-out"
        for sec, read in READERS.items():
            if sec not in res:
                continue
            r = res[sec]
            names = (r.get("comparison") or r.get("strategies") or {})
            names = names if isinstance(names, (dict, list)) else {}
            other = ", ".join(f"{k}={v}" for k, v in sorted(job.get("point", {}).items())
                              if k != "strategy")
            for s in names:
                label = f"{s} ({other})" if other else s
                for k, v in read(r, s).items():
                    (out.setdefault(sec, {}).setdefault(label, {}).setdefault(group, {})
                     .setdefault(k, []).append((job["seed"], v)))
    return out


def table(t):
    """Markdown lines of :func:`tally`."""
    lines = []
    for sec, by in sorted(t.items()):
        lines += [f"### {sec}", "", "| strategy | seeds | metric | count (95 % CI) |",
                  "|---|---|---|---|"]
        for s, groups in sorted(by.items()):
            for g, metrics in sorted(groups.items()):
                for k, vals in metrics.items():
                    v = [x for _, x in vals]
                    if isinstance(v[0], bool):
                        lo, hi = wilson(sum(v), len(v))
                        cell = f"{sum(v)} of {len(v)} ({lo:.2f}-{hi:.2f})"
                    else:
                        cell = f"largest {max(v):.3g} (median {np.median(v):.3g})"
                    lines.append(f"| {s} | {g} | {k} | {cell} |")
        lines.append("")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--chosen", default="0-19", help="seeds constants were chosen on")
    ap.add_argument("--json", action="store_true", help="print only JSON on stdout")
    a = ap.parse_args(argv)
    t = tally(a.folders, set(parse_seeds(a.chosen)))
    if a.json:
        json.dump(t, sys.stdout, indent=1)
    else:
        print("\n".join(table(t)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
