"""Has task 1's forward model learned the command's effect? Its sensitivity to the command
against the plant's, per seed, for each inverse-net velocity input.

For every seed, task 1's module is loaded from its finished checkpoint in a sweep's shared
models folder (``symmotor sweep task1 --seeds ... --shared DIR``; trained there if
missing) and :func:`symmotor.analysis.evidence.command_sensitivity` compares, along the 8
validation reaches in the null field, its derivative of the predicted hand acceleration
with respect to the command with the plant's. A forward model can only tell one field from
another through that derivative (contextual inference reads the forward models' errors).
Prints per seed the medians of the relative error and of the gain ``|J_fd| / |J_plant|``,
with task 1's final sigma^2.

``--refit A1,A2,...`` is an intervention on the learning, not on the net: a copy of the
forward net's weights is refitted by least squares (:meth:`RBFNet.fit_lstsq`) to the same
reaches' inputs and measured accelerations, plus, for an amplitude ``A > 0`` [rad], two
copies of every sample with the command moved by Gaussian noise of standard deviation
``A`` (seeded by the seed) and the plant's acceleration there
(:func:`symmotor.analysis.evidence.plant_acceleration`); then the sensitivity is measured
again (the trained weights are restored). ``A = 0`` asks what the reaches' own data hold;
``A > 0`` whether the net can represent the command's effect at all. Usage::

    python analysis/forward_evidence.py DIR --seeds 0-19 [--id-velocity measured,desired]
        [--refit 0,0.02] [--json]
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np

from symmotor.analysis.evidence import (command_sensitivity, forward_samples,
                                        plant_acceleration)
from symmotor.control.training import validate
from symmotor.recipes import controller_ik, single_module_task
from symmotor.reproduce.sweep import parse_seeds


def refit_samples(ctrl, amplitude, seed):
    """Inputs and targets of the least-squares refit: the null-field validation reaches'
    ``(x, xdot, u) -> xdd``, and for ``amplitude > 0`` two copies with ``u`` moved by
    Gaussian noise and the plant's acceleration there."""
    X, Y = forward_samples(validate(ctrl, field={"b_c": 0.0})["moves"])
    if amplitude == 0:
        return X, Y
    n = len(X)
    acc = plant_acceleration(ctrl.arm_params).map(n)
    rng = np.random.default_rng(seed)
    xs, ys = [X], [Y]
    for _ in range(2):
        moved = X[:, 4:] + rng.normal(0.0, amplitude, size=(n, 2))
        xs.append(np.hstack([X[:, :4], moved]))
        ys.append(np.asarray(acc(X[:, :2].T, X[:, 2:4].T, moved.T)).T)
    return np.vstack(xs), np.vstack(ys)


def seed_row(folder, seed, id_velocity, refits=()):
    """The task-1 module of ``seed`` (checkpoint in ``folder/seed-N``): sigma^2, the
    medians of :func:`command_sensitivity`, and those after each least-squares refit."""
    base = Path(folder) / f"seed-{seed}"
    ik = controller_ik(base / "models", seed=seed, quick=False)
    ctrl = single_module_task("task1", copy.deepcopy(ik), seed, False,
                              checkpoint=base / "checkpoints", id_velocity=id_velocity)[0]
    row = {"seed": seed, "id_velocity": id_velocity, "sigma2": float(ctrl.sig2[0]),
           **command_sensitivity(ctrl).median()["module_1"], "refit": {}}
    net = ctrl.modules[0].fd
    trained = net.W.copy()
    for a in refits:
        net.fit_lstsq(*refit_samples(ctrl, a, seed), ridge=1e-6)
        row["refit"][str(a)] = command_sensitivity(ctrl).median()["module_1"]
        net.W = trained
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="the sweep's shared models folder")
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--id-velocity", default="measured,desired")
    ap.add_argument("--refit", default="", help="command-noise amplitudes [rad] of the "
                    "least-squares refits, e.g. 0,0.02")
    ap.add_argument("--json", action="store_true", help="print only JSON on stdout")
    a = ap.parse_args(argv)
    refits = [float(v) for v in a.refit.split(",") if v.strip()]
    bad = [v for v in refits if not v >= 0]
    if bad:
        ap.error(f"--refit amplitudes must be >= 0, got {bad}")
    rows = []
    for v in a.id_velocity.split(","):
        for s in parse_seeds(a.seeds):
            rows.append(seed_row(a.folder, s, v, refits))
            print(f"seed {s} ({v}) done", file=sys.stderr, flush=True)
    if a.json:
        json.dump(rows, sys.stdout, indent=1)
        return 0
    extra = "".join(f" refit {x}: relative error / gain |" for x in refits)
    print("| id_velocity | seed | task-1 sigma^2 | relative error | gain |" + extra)
    print("|---|---|---|---|---|" + "---|" * len(refits))
    for r in rows:
        cells = "".join(f" {f['relative_error']:.3f} / {f['gain']:.3f} |"
                        for f in r["refit"].values())
        print(f"| {r['id_velocity']} | {r['seed']} | {r['sigma2']:.3g} | "
              f"{r['relative_error']:.3f} | {r['gain']:.3f} |" + cells)
    return 0


if __name__ == "__main__":
    sys.exit(main())
