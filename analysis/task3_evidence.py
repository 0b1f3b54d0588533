"""The evidence of task 3's first reaches: which module predicts better, and which gains
the responsibility.

Rebuilds a seed's task-3 start (task 1's trained module, an empty module of variance 10,
lambda(0) = [.9, .1]) from the seed's trained models in a sweep's shared folder (task 1
is loaded from its checkpoint; task 3 is simulated again, without checkpoints) and runs
the first sets of task 3 reach by reach, printing per reach:

- the target, lambda_1 at the start and at the end of the reach;
- ``sq``: each module's squared forward-model error ``||xdd - xdd_hat_i||^2`` [m^2/s^4],
  averaged over the reach (the empty module predicts zero, so its error is the hand's
  squared acceleration);
- ``e``: the per-module negative log-likelihood ``sq_i / (2 sig2_i) + log sig2_i`` of
  :meth:`symmotor.control.gating.Bayes.evidence`
  (:func:`~symmotor.control.gating.neg_log_likelihood`), averaged over the reach;
- each module's filtered variance after the reach.

Usage::

    python analysis/task3_evidence.py sweeps/models --seed 3 --strategy consolidating \
        --sets 1 [--set gating.usage_scale=200 ...]

The models must be those of the kernel in use (``SYMMOTOR_KERNEL=reference`` for the
README's sweeps).
"""
from __future__ import annotations

import argparse
import tempfile
from dataclasses import fields
from pathlib import Path

import numpy as np

from symmotor.control.gating import GatingParams, get_strategy, neg_log_likelihood
from symmotor.recipes import controller_ik, task3_controller, thesis_task


def evidence_rows(models, checkpoints, seed, strategy, n_sets):
    """Per-reach rows (dicts) of the first ``n_sets`` sets of task 3 for ``seed`` and
    ``strategy`` (a name or a Strategy), from the kinematic nets in ``models`` and task 1
    in ``checkpoints``."""
    ctrl = task3_controller(controller_ik(models, seed=seed), seed, strategy,
                            checkpoint=checkpoints)
    spec = thesis_task("task3", seed, False, cue=1.0)
    starts, goals = spec.pairs()
    rows = []
    for k, j in enumerate(spec.schedule()[:8 * n_sets]):
        sig2 = ctrl.sig2.copy()
        r = ctrl.run_move(starts[j], goals[j], field=spec.field, cue=spec.cue)
        u = np.hstack([r["x"], r["xdot"], r["u"]])
        sq = [np.sum((r["xdd"] - np.asarray(m.fd.predict(u)).reshape(r["xdd"].shape)) ** 2,
                     axis=1) for m in ctrl.modules]
        rows.append({"reach": k, "target": int(j), "lam1": (float(r["lam"][0, 0]),
                                                             float(r["lam"][-1, 0])),
                     "sq": [float(s.mean()) for s in sq],
                     "e": [float(np.mean(neg_log_likelihood(s, v))) for s, v in zip(sq, sig2)],
                     "sig2": [float(v) for v in ctrl.sig2]})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", help="a sweep's shared folder (holds seed-<s>/)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--strategy", default="consolidating")
    ap.add_argument("--sets", type=int, default=1, help="sets of eight reaches (default 1)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a gating option, e.g. gating.usage_scale=200 (repeatable)")
    a = ap.parse_args(argv)
    seed_dir = Path(a.models).resolve() / f"seed-{a.seed}"
    if not (seed_dir / "checkpoints").is_dir():
        ap.error(f"no trained models for seed {a.seed} in {seed_dir}")
    options = dict(kv.split("=", 1) for kv in a.set)
    known = {f"gating.{f.name}" for f in fields(GatingParams)}
    bad = sorted(set(options) - known)
    if bad:
        ap.error(f"unknown option(s) {bad}; --set takes {sorted(known)}")
    strategy = get_strategy(a.strategy).with_params(
        **{k[len("gating."):]: float(v) for k, v in options.items()})
    with tempfile.TemporaryDirectory() as tmp:
        # Task 1 is loaded from links to its checkpoint files: nothing is written beside them.
        checkpoints = Path(tmp)
        for f in (seed_dir / "checkpoints").glob("task1-*.npz"):
            (checkpoints / f.name).symlink_to(f)
        rows = evidence_rows(seed_dir / "models", checkpoints, a.seed, strategy, a.sets)
    print(f"seed {a.seed}, {a.strategy} {options or ''}\n")
    print("| reach | target | lambda_1 start -> end | sq module 1 / 2 | e module 1 / 2 | "
          "sigma^2 module 1 / 2 |\n|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['reach']} | {r['target']} | {r['lam1'][0]:.3f} -> {r['lam1'][1]:.3f} | "
              f"{r['sq'][0]:.2f} / {r['sq'][1]:.2f} | {r['e'][0]:.2f} / {r['e'][1]:.2f} | "
              f"{r['sig2'][0]:.2f} / {r['sig2'][1]:.2f} |")


if __name__ == "__main__":
    main()
