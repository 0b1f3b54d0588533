"""Has task 1's forward model learned the command's effect? Its sensitivity to the command
against the plant's, per seed, for each inverse-net velocity input.

For every seed, task 1's module is loaded from its finished checkpoint in a sweep's shared
models folder (``symmotor sweep task1 --seeds ... --shared DIR``; trained there if
missing) and :func:`symmotor.analysis.evidence.command_sensitivity` compares, along the 8
validation reaches in the null field, its derivative of the predicted hand acceleration
with respect to the command with the plant's. A forward model can only tell one field from
another through that derivative (contextual inference reads the forward models' errors).
Prints per seed the medians of the relative error and of the gain ``|J_fd| / |J_plant|``,
with task 1's final sigma^2. Usage::

    python analysis/forward_evidence.py DIR --seeds 0-19 [--id-velocity measured,desired]
        [--json]
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

from symmotor.analysis.evidence import command_sensitivity
from symmotor.recipes import controller_ik, single_module_task
from symmotor.reproduce.sweep import parse_seeds


def seed_row(folder, seed, id_velocity):
    """The task-1 module of ``seed`` (checkpoint in ``folder/seed-N``): sigma^2 and the
    medians of :func:`command_sensitivity`."""
    base = Path(folder) / f"seed-{seed}"
    ik = controller_ik(base / "models", seed=seed, quick=False)
    ctrl = single_module_task("task1", copy.deepcopy(ik), seed, False,
                              checkpoint=base / "checkpoints", id_velocity=id_velocity)[0]
    med = command_sensitivity(ctrl).median()["module_1"]
    return {"seed": seed, "id_velocity": id_velocity, "sigma2": float(ctrl.sig2[0]), **med}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="the sweep's shared models folder")
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--id-velocity", default="measured,desired")
    ap.add_argument("--json", action="store_true", help="print only JSON on stdout")
    a = ap.parse_args(argv)
    rows = []
    for v in a.id_velocity.split(","):
        for s in parse_seeds(a.seeds):
            rows.append(seed_row(a.folder, s, v))
            print(f"seed {s} ({v}) done", file=sys.stderr, flush=True)
    if a.json:
        json.dump(rows, sys.stdout, indent=1)
        return 0
    print("| id_velocity | seed | task-1 sigma^2 | relative error | gain |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['id_velocity']} | {r['seed']} | {r['sigma2']:.3g} | "
              f"{r['relative_error']:.3f} | {r['gain']:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
