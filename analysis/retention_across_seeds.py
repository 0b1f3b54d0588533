"""Task 3's outcome across seeds: tables and figures from ``task3_stable`` sweeps.

Reads the stores of one or more ``symmotor sweep task3_stable ... --grid strategy=...``
folders (and optionally a ``task1,...`` sweep over the same seeds) and writes
``<report-dir>/retention_across_seeds.md`` with

- the outcome counts per strategy (retained, degraded, swapped, merged, blended; the
  classifier :func:`symmotor.analysis.retention.classify_outcome`),
- per strategy and context: the error with the winning module alone (mean, sd, 95 % CI
  over the seeds), its ratio to the same seed's single-module task, the winning module,
  the largest lambda cycle-map multiplier,
- a figure of the error ratios per seed and strategy against the 1.25x limit, coloured by
  outcome, and, with ``--tasks``, the outcome against task 1's final filtered variance.

Every number comes from the stores (:func:`symmotor.reproduce.sweep.load_store`,
:func:`symmotor.reproduce.sweep.summarise`); nothing is simulated here.

Usage::

    python analysis/retention_across_seeds.py SWEEP_DIR [SWEEP_DIR...] [--tasks DIR]
        [--report-dir DIR]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from symmotor.analysis.retention import OUTCOMES
from symmotor.reproduce.sweep import load_store, summarise
from symmotor.util.plotting import plt

COLOURS = dict(zip(OUTCOMES, ("C2", "C1", "C3", "C4", "C7")))


def per_seed(folder):
    """Rows (strategy, seed, outcome, winners, errors, ratios, lambdas, multipliers) of the
    ok jobs of one sweep folder."""
    ds = load_store(Path(folder) / "sweep.zarr")
    if "strategy" not in ds.dims:
        raise ValueError(f"{folder}: not a sweep over --grid strategy=...")
    rows = []
    for name in ds["strategy"].values:
        sub = ds.sel(strategy=name)
        for i, seed in enumerate(sub["seed"].values):
            if str(sub["status"].values[i]) != "ok":
                continue
            get = lambda key: sub[f"task3_stable.{key}"].values[i]  # noqa: E731
            refs = [float(get("single_module_rms_mm.task1")),
                    float(get("single_module_rms_mm.task2"))]
            err = [float(get("validation_rms_mm.context1")),
                   float(get("validation_rms_mm.context2"))]
            rows.append({
                "strategy": str(name), "seed": int(seed), "outcome": str(get("outcome")),
                "winners": [int(sub[f"task3_stable.comparison.{name}.winner.{k}"].values[i])
                            for k in ("context1", "context2")],
                "errors": err, "ratios": [e / r for e, r in zip(err, refs)],
                "lambda": [float(get("lambda_context1.0")), float(get("lambda_context2.1"))],
                "multipliers": [float(get(f"stability.{k}.multiplier"))
                                for k in ("context1", "context2")]})
    return ds, rows


def _ci_text(st):
    if not st["n"]:
        return "-"
    if st["n"] < 2:
        return f"{st['mean']:.3g}"
    lo, hi = st["ci95"]
    return f"{st['mean']:.3g} +- {st['sd']:.2g} [{lo:.3g}, {hi:.3g}]"


def tables(stores, rows):
    """Markdown: outcome counts, then errors and ratios per strategy and context."""
    names = list(dict.fromkeys(r["strategy"] for r in rows))
    out = ["| strategy | seeds | " + " | ".join(OUTCOMES) + " |",
           "|---|---|" + "---|" * len(OUTCOMES)]
    for n in names:
        mine = [r for r in rows if r["strategy"] == n]
        counts = [sum(r["outcome"] == o for r in mine) for o in OUTCOMES]
        seeds = sorted(r["seed"] for r in mine)
        out.append(f"| {n} | {len(mine)} ({seeds[0]}-{seeds[-1]}) | "
                   + " | ".join(str(c) for c in counts) + " |")
    out += ["", "| strategy | context | RMS, winning module alone [mm] (mean +- sd [95 % CI]) "
            "| ratio to the single-module task (median, max) | winner: module 1 / 2 "
            "| largest lambda cycle multiplier |", "|---|---|---|---|---|---|"]
    for ds in stores:
        summary = summarise(ds, variables=["task3_stable.validation_rms_mm.*"])
        for n in [str(s) for s in ds["strategy"].values]:
            mine = [r for r in rows if r["strategy"] == n]
            for k, key in enumerate(("context1", "context2")):
                st = summary["stats"][f"task3_stable.validation_rms_mm.{key}"][
                    f"strategy={n}"]
                ratio = [r["ratios"][k] for r in mine]
                win = [r["winners"][k] for r in mine]
                mu = [abs(r["multipliers"][k]) for r in mine]
                if not mine:
                    continue
                out.append(f"| {n} | {key} | {_ci_text(st)} | {np.median(ratio):.3g}, "
                           f"{max(ratio):.3g} | {win.count(1)} / {win.count(2)} | "
                           f"{max(mu):.3g} |")
    return "\n".join(out)


def ratio_figure(rows):
    """Error ratio per seed, strategy and context, coloured by outcome."""
    names = list(dict.fromkeys(r["strategy"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for k, ax in enumerate(axes):
        for j, n in enumerate(names):
            for r in (r for r in rows if r["strategy"] == n):
                ax.scatter(j + 0.25 * (np.random.default_rng(r["seed"]).random() - 0.5),
                           r["ratios"][k], color=COLOURS.get(r["outcome"], "k"), s=18)
        ax.axhline(1.25, color="gray", ls=":", lw=1)
        ax.set_xticks(range(len(names)), names)
        ax.set_yscale("log")
        ax.set_title(f"context {k + 1}: error / single-module task {k + 1}")
    for o, c in COLOURS.items():
        axes[1].scatter([], [], color=c, label=o, s=18)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    return fig


def variance_figure(rows, tasks_dir):
    """Outcome of each seed against task 1's final filtered variance sigma^2."""
    ds = load_store(Path(tasks_dir) / "sweep.zarr")
    sig = {int(s): float(v) for s, v, st in zip(ds["seed"].values,
                                                ds["task1.sigma2_final.0"].values,
                                                ds["status"].values) if str(st) == "ok"}
    names = list(dict.fromkeys(r["strategy"] for r in rows))
    fig, ax = plt.subplots(figsize=(7, 2.6))
    for j, n in enumerate(names):
        for r in (r for r in rows if r["strategy"] == n and r["seed"] in sig):
            ax.scatter(sig[r["seed"]], j, color=COLOURS.get(r["outcome"], "k"), s=22)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("task 1: final filtered variance sigma^2 of module 1 [m^2/s^4]")
    for o, c in COLOURS.items():
        ax.scatter([], [], color=c, label=o, s=18)
    ax.legend(fontsize=7, ncol=5, loc="upper center", bbox_to_anchor=(0.5, 1.3))
    fig.tight_layout()
    return fig, sig


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweeps", nargs="+", help="task3_stable sweep folders")
    ap.add_argument("--tasks", help="a sweep folder of task1 over the same seeds")
    ap.add_argument("--report-dir", default="retention_report")
    args = ap.parse_args(argv)
    out = Path(args.report_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    stores, rows = [], []
    for folder in args.sweeps:
        ds, r = per_seed(folder)
        stores.append(ds)
        rows += r
    text = ["# Task 3 across seeds", "", "Sweeps: " + ", ".join(args.sweeps), "",
            tables(stores, rows), ""]
    fig = ratio_figure(rows)
    fig.savefig(out / "figures" / "retention_ratios.png", dpi=110)
    text += ["![error ratios](figures/retention_ratios.png)", ""]
    if args.tasks:
        fig, sig = variance_figure(rows, args.tasks)
        fig.savefig(out / "figures" / "retention_vs_task1_variance.png", dpi=110)
        text += ["![outcome against task 1's variance]"
                 "(figures/retention_vs_task1_variance.png)", ""]
    text += ["| strategy | seed | outcome | winners | ratios | lambda (own module) |",
             "|---|---|---|---|---|---|"]
    text += [f"| {r['strategy']} | {r['seed']} | {r['outcome']} | {r['winners']} | "
             f"{r['ratios'][0]:.3g} / {r['ratios'][1]:.3g} | {r['lambda'][0]:.3g} / "
             f"{r['lambda'][1]:.3g} |" for r in sorted(rows, key=lambda r: (r['strategy'],
                                                                             r['seed']))]
    (out / "retention_across_seeds.md").write_text("\n".join(text) + "\n")
    print(f"wrote {out / 'retention_across_seeds.md'}", file=sys.stderr)


if __name__ == "__main__":
    main()
