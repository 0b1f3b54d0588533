"""Task 1's two regimes across seeds: why the final forward-model variance is bimodal.

Across seeds, task 1's final filtered variance sigma^2 of the forward model falls into two
groups (0.2-0.4 and 2.0-2.6 m^2/s^4 for seeds 0-19 of the thesis set-up). This script
rebuilds every seed's trained task-1 controller from its checkpoint (nothing is retrained)
and computes, per seed:

- ``sig2``: the module's final sigma^2;
- ``fd_rms_all``, ``fd_rms_without_target``, ``fd_rms_target``: the RMS error (x, y)
  [m/s^2] of the forward estimate over one frozen reach (learning off, task 1's field) to
  each of the 8 targets, to the 7 targets other than target 2, and to target 2 only;
  ``target_max_acc`` and ``target_max_err_mm``: target 2's largest true hand acceleration
  and hand error;
- ``max_re``: target 2's loop instability, the largest real part [1/s] of the eigenvalues
  of the frozen-time linearised closed loop d sdot / d s (the arm under
  u = psi_k(x_d) + W g_id(x, xdot, x_d)) at the desired state (q_d, dq_d) of the
  minimum-jerk path at t = 0.2, 0.25, ..., 0.8 s, with the seed's trained inverse weights
  W; ``hz`` and ``t_max``: that mode's frequency and time;
- ``max_re_velocity_fixed``: the same with the inverse net's hand-velocity input held at
  the desired velocity (so it does not feed back), and ``max_re_no_id`` with W = 0;

and over the seeds the correlation of ``max_re`` with ``sig2`` and the two groups (split at
the largest gap of sigma^2). What the numbers show: in poor seeds the reach to target 2
oscillates at about 6 Hz, the forward net cannot follow the oscillation and its error on
that one reach sets sigma^2 (without target 2 good and poor seeds have the same forward
error); the oscillation is an unstable mode of the loop through the inverse model's
hand-velocity input (max Re about 20-28 1/s in poor seeds, 2-8 in good ones), which
disappears when that input is held fixed. ``--target K`` analyses another target instead.

``--cross A,B ...`` (off by default; each pair retrains task 1's 650 reaches, 10 s to
2 minutes depending on the machine) retrains task 1 from empty modules with the kinematic
net of seed A and the target order of seed B, which separates the two ingredients of a
seed; ``A,A`` reproduces seed A's sweep run exactly.

``--id-velocity desired`` analyses the runs of ``symmotor sweep task1 --set
id_velocity=desired`` (the inverse net fed the desired hand velocity,
:class:`~symmotor.control.controller.ControllerParams`): their controllers are rebuilt with
that setting, so the fingerprint names their checkpoints; their loop has no velocity path
(``max_re_velocity_fixed`` equals ``max_re``).

The controllers are rebuilt read-only: the kinematic nets are loaded with
:func:`symmotor.networks.kinematics.load_models` (never trained), and the task-1 state is
read from the checkpoint named by the fingerprint
(:func:`symmotor.control.training.checkpoint_fingerprint`) of the seed's task-1 run, so a
checkpoint written with other settings is reported (the seed is skipped) instead of used;
nothing is written to the sweep folders.

Usage::

    python analysis/task1_regimes.py SWEEP_DIR [SWEEP_DIR...] [--seeds 0-19]
        [--figure PNG] [--good SEED] [--poor SEED] [--cross A,B ...]
        [--id-velocity {measured,desired}] [--json]
    python analysis/task1_regimes.py SWEEP_DIR --figure docs/figures/task1_regimes.png
    python analysis/task1_regimes.py SWEEP_DIR --json > task1_regimes.json
    python analysis/task1_regimes.py SWEEP_DIR --seeds 0,1,6 --cross 1,1 1,6 6,1

Each ``SWEEP_DIR`` holds, per seed, ``seed-N/models/controller/`` (the kinematic nets) and
``seed-N/checkpoints/task1-*.npz``: the layout of ``symmotor sweep --shared SWEEP_DIR``.
Rebuilding and analysing one seed takes about a second. Progress goes to stderr; with
``--json`` stdout holds only the JSON document, otherwise a table. The figure shows (left)
target 2's true y-acceleration and the forward estimate for a good and a poor seed (the
smallest and the largest sigma^2 unless ``--good`` / ``--poor``) and (right) sigma^2
against ``max_re`` for every seed, labelled by seed.

From a notebook::

    from analysis.task1_regimes import seed_folders, seed_metrics, correlation
    rows = [seed_metrics(d, s)[0] for s, d in seed_folders(["SWEEP_DIR"]).items()]
    correlation(rows)
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

from symmotor.analysis.reach import reach_stability
from symmotor.control.controller import ID_VELOCITY
from symmotor.control.state import ControllerState
from symmotor.control.training import checkpoint_fingerprint, train, validate
from symmotor.model.simulate import rms_error
from symmotor.networks.kinematics import KinematicParams, load_models
from symmotor.recipes import (CONTROLLER_WORKSPACE, empty_module, sizes,
                              task_controller, task_params, thesis_task)
from symmotor.reproduce.sweep import parse_seeds

#: The reach whose loop instability is analysed: target 2 (index 1), up-right.
TARGET = 2
#: Frozen times along the desired path [s] at which the loop is linearised.
TIMES = np.round(np.arange(0.2, 0.8 + 1e-9, 0.05), 6)


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def seed_folders(folders, seeds=None):
    """``{seed: folder}`` of the ``seed-N`` folders found in the sweep folders.

    Parameters
    ----------
    folders : list of path
        Sweep folders (``symmotor sweep --shared`` layout).
    seeds : list of int, optional
        Keep only these (all found by default). A seed in several folders is taken from
        the first one.

    Returns
    -------
    dict
        Sorted by seed.
    """
    found = {}
    for folder in folders:
        for d in sorted(Path(folder).glob("seed-*")):
            m = re.fullmatch(r"seed-(\d+)", d.name)
            if m and d.is_dir() and int(m.group(1)) not in found:
                found[int(m.group(1))] = d
    if seeds is not None:
        missing = [s for s in seeds if s not in found]
        if missing:
            raise ValueError(f"no seed-N folder for seeds {missing} in {list(folders)}")
        found = {s: found[s] for s in seeds}
    return dict(sorted(found.items()))


def load_ik(seed_dir, seed):
    """The controller's inverse kinematic net psi_k of one seed, loaded read-only.

    Parameters
    ----------
    seed_dir : path
        ``seed-N`` folder holding ``models/controller/{fk,ik}.npz``.
    seed : int
        The run's seed (part of the nets' training parameters).

    Returns
    -------
    RBFNet

    Raises
    ------
    ValueError
        If the nets are missing, damaged or were trained with other parameters (they are
        never retrained here).
    """
    kp = KinematicParams(seed=seed, workspace_lower=CONTROLLER_WORKSPACE[0],
                         workspace_upper=CONTROLLER_WORKSPACE[1])
    folder = Path(seed_dir) / "models" / "controller"
    models = load_models(folder, kp)
    if models is None:
        raise ValueError(f"{folder}: no kinematic nets trained with seed {seed}")
    return models.ik


def empty_task1_controller(ik, id_velocity="measured"):
    """Task 1's one-module controller (fixed lambda = 1) with empty weights; its inverse
    net sees the ``id_velocity`` hand velocity (:func:`symmotor.recipes.task_params`)."""
    return task_controller([empty_module(*sizes())], ik, [1.0], [1.0], "fixed",
                           params=task_params(id_velocity=id_velocity))


def rebuild(seed_dir, seed, id_velocity="measured"):
    """Seed ``seed``'s trained task-1 controller, loaded from its checkpoint (read-only).

    Parameters
    ----------
    seed_dir : path
        ``seed-N`` folder (``models/controller/``, ``checkpoints/task1-<fp>.npz``).
    seed : int
        The run's seed.
    id_velocity : {"measured", "desired"}
        The inverse net's velocity input of the run (``symmotor sweep task1 --set
        id_velocity=...``); it is part of the checkpoint's fingerprint.

    Returns
    -------
    ctrl : Controller
        With the trained state.
    spec : Block
        Task 1's block for this seed (:func:`symmotor.recipes.thesis_task`).
    path : Path
        The checkpoint read.

    Raises
    ------
    ValueError
        If no complete checkpoint with this run's fingerprint exists (naming the other
        ``id_velocity`` when the folder holds its run).
    """
    ik = load_ik(seed_dir, seed)
    ctrl = empty_task1_controller(ik, id_velocity)
    spec = thesis_task("task1", seed)
    fp = checkpoint_fingerprint(ctrl, spec)
    path = Path(seed_dir) / "checkpoints" / f"{spec.name}-{fp}.npz"
    if not path.exists():
        others = sorted(p.name for p in path.parent.glob(f"{spec.name}-*.npz"))
        hint = [f"; it holds the run with id_velocity={v!r} (--id-velocity {v})"
                for v in ID_VELOCITY if v != id_velocity and
                (path.parent / f"{spec.name}-"
                 f"{checkpoint_fingerprint(empty_task1_controller(ik, v), spec)}.npz").exists()]
        raise ValueError(f"{path}: missing (fingerprint {fp} of this run with "
                         f"id_velocity={id_velocity!r}; the folder holds "
                         f"{others or 'no task-1 checkpoint'}{''.join(hint)})")
    state, meta = ControllerState.load(path)
    if meta.get("fingerprint") != fp or not meta.get("history", {}).get("complete"):
        raise ValueError(f"{path}: not a complete task-1 run with fingerprint {fp}")
    ctrl.state = state
    return ctrl, spec, path


def frozen_reaches(ctrl, spec):
    """One reach to every target of ``spec`` with learning frozen.

    Returns
    -------
    dict
        ``t`` (n_steps,), and ``x``, ``xd``, ``xdd``, ``xdd_hat``, ``xdot``, ``u``, each
        (n_targets, n_steps, 2).
    """
    starts, goals = spec.pairs()
    saved = ctrl.state
    runs = [ctrl.run_move(a, g, field=spec.field, learn=False) for a, g in zip(starts, goals)]
    ctrl.state = saved
    out = {k: np.stack([r[k] for r in runs]) for k in ("x", "xd", "xdd", "xdd_hat",
                                                        "xdot", "u")}
    out["t"] = runs[0]["t"]
    return out


def fd_rms(runs, targets):
    """RMS error (x, y) [m/s^2] of the forward estimate over the reaches ``targets``
    (0-based indices), pooled over all their steps."""
    idx = list(targets)
    _, ax = rms_error(runs["xdd_hat"][idx], runs["xdd"][idx])
    return [float(ax[0]), float(ax[1])]


def path_instability(ctrl, spec, target=TARGET, times=TIMES):
    """Largest real part of the linearised loop's eigenvalues along one desired path
    (:func:`symmotor.analysis.reach.reach_stability`).

    Parameters
    ----------
    ctrl : Controller
        Trained controller (its inverse weights W are used).
    spec : Block
        Gives the reach (start, goal) and the field.
    target : int
        1-based target number.
    times : array-like
        Frozen times on the 1 s minimum-jerk path [s].

    Returns
    -------
    dict
        ``max_re`` [1/s], ``t_max`` [s] and ``hz`` (|Im| / 2 pi of that eigenvalue) with
        the trained W; ``max_re_velocity_fixed`` with the inverse nets' velocity input
        held at the desired velocity; ``max_re_no_id`` with W = 0; ``growth`` of the
        time-varying linearisation over ``times``; ``destabilising``, the input path
        whose cutting makes the loop stable.
    """
    starts, goals = spec.pairs()
    rep = reach_stability(ctrl, starts[target - 1], goals[target - 1], field=spec.field,
                          times=times)
    return {"max_re": rep.max_re, "t_max": rep.t_max, "hz": rep.hz,
            "max_re_velocity_fixed": rep.held["velocity"],
            "max_re_no_id": rep.held["inverse_model"], "growth": rep.growth,
            "destabilising": list(rep.destabilising)}


def seed_metrics(seed_dir, seed, target=TARGET, times=TIMES, id_velocity="measured"):
    """All per-seed numbers of the module docstring.

    Parameters
    ----------
    seed_dir : path
        ``seed-N`` folder.
    seed : int
        The run's seed.
    target : int
        1-based target analysed (2).
    times : array-like
        Linearisation times [s].
    id_velocity : {"measured", "desired"}
        The inverse net's velocity input of the run (:func:`rebuild`).

    Returns
    -------
    row : dict
        ``seed``, ``checkpoint``, ``sig2``, ``fd_rms_all``, ``fd_rms_without_target``,
        ``fd_rms_target`` ([x, y] m/s^2), ``target_max_acc`` (largest true |xdd| on the
        target's reach, m/s^2), ``target_max_err_mm`` (largest |x - x_d|),
        ``validation_rms_mm`` (all 8 reaches) and the entries of :func:`path_instability`.
    target_run : dict
        The target's frozen reach: ``t``, ``xdd``, ``xdd_hat`` (n_steps, 2).
    """
    ctrl, spec, path = rebuild(seed_dir, seed, id_velocity)
    runs = frozen_reaches(ctrl, spec)
    k = target - 1
    n = runs["xdd"].shape[0]
    rest = [j for j in range(n) if j != k]
    tot_mm, _ = rms_error(runs["x"], runs["xd"])
    row = {"seed": int(seed), "checkpoint": str(path), "sig2": float(ctrl.sig2[0]),
           "fd_rms_all": fd_rms(runs, range(n)),
           "fd_rms_without_target": fd_rms(runs, rest),
           "fd_rms_target": fd_rms(runs, [k]),
           "target_max_acc": float(np.linalg.norm(runs["xdd"][k], axis=1).max()),
           "target_max_err_mm": float(1e3 * np.linalg.norm(runs["x"][k] - runs["xd"][k],
                                                            axis=1).max()),
           "validation_rms_mm": 1e3 * tot_mm}
    row.update(path_instability(ctrl, spec, target, times))
    return row, {"t": runs["t"], "xdd": runs["xdd"][k], "xdd_hat": runs["xdd_hat"][k]}


def correlation(rows, key="max_re"):
    """Pearson correlation of ``row[key]`` with ``row["sig2"]`` over the seeds (None for
    fewer than 3 seeds or a constant column)."""
    if len(rows) < 3:
        return None
    a = np.array([[r[key], r["sig2"]] for r in rows], float)
    if np.ptp(a[:, 0]) == 0 or np.ptp(a[:, 1]) == 0:
        return None
    return float(np.corrcoef(a.T)[0, 1])


def regimes(rows):
    """The two groups of seeds, split at the largest gap of sigma^2.

    Returns
    -------
    dict or None
        ``threshold`` (middle of the gap), and for ``good`` (low sigma^2) and ``poor``:
        ``seeds``, ``sig2`` and ``max_re`` ranges [min, max]. None for fewer than 2 seeds.
    """
    if len(rows) < 2:
        return None
    srt = sorted(rows, key=lambda r: r["sig2"])
    s2 = np.array([r["sig2"] for r in srt])
    i = int(np.argmax(np.diff(s2)))
    out = {"threshold": float(0.5 * (s2[i] + s2[i + 1]))}
    for name, grp in (("good", srt[:i + 1]), ("poor", srt[i + 1:])):
        out[name] = {"seeds": sorted(r["seed"] for r in grp),
                     "sig2": [min(r["sig2"] for r in grp), max(r["sig2"] for r in grp)],
                     "max_re": [min(r["max_re"] for r in grp),
                                max(r["max_re"] for r in grp)]}
    return out


def cross_pair(ik_dir, ik_seed, order_seed, target=TARGET, times=TIMES,
               id_velocity="measured"):
    """Retrain task 1 from empty modules with the kinematic net of one seed and the target
    order of another (650 reaches: 10 s to 2 minutes; nothing is written).

    Parameters
    ----------
    ik_dir : path
        ``seed-A`` folder of the kinematic net.
    ik_seed : int
        A, the seed of the kinematic net.
    order_seed : int
        B: task 1's block of seed B sets the order of the reaches.
    target, times
        As in :func:`path_instability`, applied to the retrained controller.
    id_velocity : {"measured", "desired"}
        The inverse net's velocity input of the retrained controller.

    Returns
    -------
    dict
        ``ik``, ``order``, ``sig2`` (final), ``sig2_per_set``, ``fd_rms`` [x, y] and
        ``rms_mm`` of a frozen validation, ``max_re`` of the retrained W, ``seconds``.
    """
    t0 = time.time()
    ctrl = empty_task1_controller(load_ik(ik_dir, ik_seed), id_velocity)
    spec = thesis_task("task1", order_seed)
    per_set = []
    train(ctrl, spec, on_set=lambda c, blk, k: per_set.append(float(c.sig2[0])))
    v = validate(ctrl, field=spec.field)
    return {"ik": int(ik_seed), "order": int(order_seed), "sig2": float(ctrl.sig2[0]),
            "sig2_per_set": per_set, "fd_rms": [v["fd_rms_acc"]["x"], v["fd_rms_acc"]["y"]],
            "rms_mm": v["rms_mm"]["total"],
            "max_re": path_instability(ctrl, spec, target, times)["max_re"],
            "seconds": time.time() - t0}


def pick_examples(rows, good=None, poor=None):
    """``(good, poor)`` seeds for the figure: the given ones, else the seeds with the
    smallest and the largest sigma^2."""
    by = sorted(rows, key=lambda r: r["sig2"])
    return (by[0]["seed"] if good is None else good,
            by[-1]["seed"] if poor is None else poor)


def _label_points(ax, points, fontsize=7):
    """Label scatter points, moving a label to another side of its point when it would
    overlap a label already placed or another point (greedy, in display pixels)."""
    ax.figure.canvas.draw()   # fixes the limits, so data -> pixel is final
    pt = ax.figure.dpi / 72   # pixels per point
    offsets = [(3, 3), (3, -9), (-11, 3), (-11, -9), (3, 10), (-11, 10), (9, -3),
               (-17, -3)]
    dots = [ax.transData.transform((x, y)) for x, y, _ in points]
    placed = []   # (left, bottom, width) of the labels, pixels
    for x, y, text in sorted(points, key=lambda p: (-p[1], p[0])):
        px, py = ax.transData.transform((x, y))
        w, h = 5 * pt * len(text), 7 * pt

        def free(off):
            cx, cy = px + off[0] * pt, py + off[1] * pt
            labels = all(cx + w < qx or qx + qw < cx or abs(cy - qy) > h
                         for qx, qy, qw in placed)
            hit = any(cx - 2 * pt < dx < cx + w + 2 * pt and cy - 2 * pt < dy < cy + h
                      for dx, dy in dots if (dx, dy) != (px, py))
            return labels and not hit

        best = next((off for off in offsets if free(off)), offsets[0])
        placed.append((px + best[0] * pt, py + best[1] * pt, w))
        ax.annotate(text, (x, y), fontsize=fontsize, textcoords="offset points",
                    xytext=best)


def regimes_figure(rows, target_runs, good, poor, target=TARGET):
    """Left: the target's true y-acceleration and the forward estimate for one good and
    one poor seed (learning frozen). Right: sigma^2 against the target's loop instability
    for every seed, labelled by seed (open grey markers: velocity input held fixed).

    Parameters
    ----------
    rows : list of dict
        From :func:`seed_metrics`.
    target_runs : dict
        ``{seed: target_run}`` from :func:`seed_metrics`.
    good, poor : int
        Seeds shown on the left.
    target : int
        1-based target number (for the labels).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from symmotor.util.plotting import plt

    sig = {r["seed"]: r["sig2"] for r in rows}
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    for s, c in ((good, "C0"), (poor, "C3")):
        run = target_runs[s]
        ax[0].plot(run["t"], run["xdd"][:, 1], c, lw=1.2,
                   label=f"seed {s} (sigma^2 {sig[s]:.2f}): true")
        ax[0].plot(run["t"], run["xdd_hat"][:, 1], c, ls="--", lw=1.0,
                   label=f"seed {s}: forward estimate")
    ax[0].set(xlabel="t [s]", ylabel="hand y-acceleration [m/s^2]",
              title=f"target {target} reach, learning frozen")
    ax[0].legend(fontsize=7)
    x = [r["max_re"] for r in rows]
    y = [r["sig2"] for r in rows]
    ax[1].scatter([r["max_re_velocity_fixed"] for r in rows], y, facecolors="none",
                  edgecolors="0.6", s=22, label="velocity input of W held fixed")
    ax[1].scatter(x, y, color="C0", s=22, label="trained loop")
    ax[1].axvline(0, color="gray", ls=":", lw=1)
    rho = correlation(rows)
    ax[1].set(xlabel=f"target {target}: max Re eig of the linearised loop [1/s]",
              ylabel="final sigma^2 [m^2/s^4]",
              title=f"{len(rows)} seeds" + ("" if rho is None else f", corr {rho:.2f}"))
    ax[1].legend(fontsize=7, loc="center left")
    fig.tight_layout()
    _label_points(ax[1], [(r["max_re"], r["sig2"], str(r["seed"])) for r in rows])
    return fig


def table(rows, target=TARGET):
    """Plain-text table of the per-seed numbers (rows of :func:`seed_metrics`)."""
    head = (f"{'seed':>4} {'sig2':>6}  {'fd RMS x/y: all':>15} {f'without T{target}':>11} "
            f"{f'T{target} only':>11}  {'max|xdd|':>8} {'err mm':>6}  {'maxRe':>6} {'Hz':>4} "
            f"{'v fixed':>7} {'W=0':>6}")
    out = [head]
    for r in rows:
        f = lambda v: f"{v[0]:.2f}/{v[1]:.2f}"  # noqa: E731
        out.append(f"{r['seed']:>4} {r['sig2']:>6.2f}  {f(r['fd_rms_all']):>15} "
                   f"{f(r['fd_rms_without_target']):>11} {f(r['fd_rms_target']):>11}  "
                   f"{r['target_max_acc']:>8.1f} {r['target_max_err_mm']:>6.1f}  "
                   f"{r['max_re']:>6.1f} {r['hz']:>4.1f} {r['max_re_velocity_fixed']:>7.1f} "
                   f"{r['max_re_no_id']:>6.1f}")
    return "\n".join(out)


def main(argv=None):
    """Rebuild the seeds, print the table or the JSON, optionally the cross experiment and
    the figure.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments.

    Returns
    -------
    int
        Exit status.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweeps", nargs="+", help="folders of seed-N/{models,checkpoints}")
    ap.add_argument("--seeds", help="e.g. 0-19 or 0,1,6 (default: every seed-N found)")
    ap.add_argument("--target", type=int, default=TARGET,
                    help="1-based target analysed (default 2)")
    ap.add_argument("--step", type=float, default=0.05,
                    help="spacing of the linearisation times in t = 0.2-0.8 s (0.05)")
    ap.add_argument("--figure", help="write the figure to this PNG")
    ap.add_argument("--good", type=int, help="good seed shown in the figure "
                    "(default: smallest sigma^2)")
    ap.add_argument("--poor", type=int, help="poor seed shown in the figure "
                    "(default: largest sigma^2)")
    ap.add_argument("--cross", nargs="+", metavar="A,B", default=[],
                    help="retrain task 1 with the kinematic net of seed A and the target "
                    "order of seed B (10 s to 2 min per pair)")
    ap.add_argument("--id-velocity", choices=ID_VELOCITY, default="measured",
                    help="the inverse net's velocity input of the runs analysed (the "
                    "sweep's --set id_velocity=...; default measured)")
    ap.add_argument("--json", action="store_true", help="print only JSON on stdout")
    args = ap.parse_args(argv)
    if not 1 <= args.target <= 8:
        ap.error("--target must be in 1-8")
    try:
        pairs = [tuple(int(v) for v in p.split(",")) for p in args.cross]
        if any(len(p) != 2 for p in pairs):
            raise ValueError
    except ValueError:
        ap.error(f"--cross takes pairs A,B of seeds, got {args.cross}")
    times = np.round(np.arange(0.2, 0.8 + 1e-9, args.step), 6)
    t_start = time.time()
    try:
        folders = seed_folders(args.sweeps, parse_seeds(args.seeds) if args.seeds else None)
        ik_dirs = seed_folders(args.sweeps, sorted({a for a, _ in pairs}))
    except ValueError as exc:
        ap.error(str(exc))
    if not folders:
        ap.error(f"no seed-N folders in {args.sweeps}")
    for s in (args.good, args.poor):
        if s is not None and s not in folders:
            ap.error(f"--good/--poor seed {s} is not among the seeds analysed")
    rows, target_runs, failed = [], {}, {}
    for seed, d in folders.items():
        t0 = time.time()
        try:
            row, run = seed_metrics(d, seed, args.target, times, args.id_velocity)
        except ValueError as exc:
            failed[seed] = str(exc)
            _log(f"seed {seed}: skipped: {exc}")
            continue
        rows.append(row)
        target_runs[seed] = run
        _log(f"seed {seed}: sigma^2 {row['sig2']:.2f}, max Re {row['max_re']:.1f} 1/s "
             f"({time.time() - t0:.1f} s)")
    if not rows:
        _log("no seed could be rebuilt")
        return 1
    cross = []
    for a, b in pairs:
        _log(f"cross: kinematic net of seed {a}, order of seed {b}: retraining task 1")
        c = cross_pair(ik_dirs[a], a, b, args.target, times, args.id_velocity)
        cross.append(c)
        _log(f"cross {a},{b}: sigma^2 {c['sig2']:.2f}, max Re {c['max_re']:.1f} 1/s "
             f"({c['seconds']:.0f} s)")
    doc = {"sweeps": [str(s) for s in args.sweeps], "target": args.target,
           "id_velocity": args.id_velocity,
           "times": times.tolist(), "seeds": rows, "failed": failed,
           "correlation_max_re_sig2": correlation(rows),
           "max_re_velocity_fixed_range": [min(r["max_re_velocity_fixed"] for r in rows),
                                           max(r["max_re_velocity_fixed"] for r in rows)],
           "regimes": regimes(rows), "cross": cross}
    if args.figure:
        present = {r["seed"] for r in rows}
        good, poor = pick_examples(rows, args.good, args.poor)
        bad = [s for s in (good, poor) if s not in present]
        if bad:
            _log(f"no figure: seeds {bad} could not be rebuilt")
            return 1
        fig = regimes_figure(rows, target_runs, good, poor, args.target)
        Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.figure, dpi=110)
        doc["figure"] = {"path": str(args.figure), "good": good, "poor": poor}
        _log(f"wrote {args.figure}")
    doc["wall_s"] = time.time() - t_start
    if args.json:
        print(json.dumps(doc, indent=1))
    else:
        print(f"target {args.target}: frozen forward-model RMS [m/s^2] and loop "
              "instability max Re [1/s]")
        print(table(rows, args.target))
        rg = doc["regimes"]
        rho, vr = doc["correlation_max_re_sig2"], doc["max_re_velocity_fixed_range"]
        print("corr(max Re, sigma^2) = " + ("-" if rho is None else f"{rho:.3f}")
              + f"; velocity input held fixed: max Re {vr[0]:.1f} to {vr[1]:.1f} 1/s")
        if rg:
            for name in ("good", "poor"):
                g = rg[name]
                print(f"{name}: seeds {g['seeds']}, sigma^2 {g['sig2'][0]:.2f}-"
                      f"{g['sig2'][1]:.2f}, max Re {g['max_re'][0]:.1f}-{g['max_re'][1]:.1f}")
        if "figure" in doc:
            print(f"figure {doc['figure']['path']}: good seed {doc['figure']['good']}, "
                  f"poor seed {doc['figure']['poor']}")
        for c in cross:
            print(f"cross ik {c['ik']} order {c['order']}: sigma^2 {c['sig2']:.2f}, "
                  f"fd RMS {c['fd_rms'][0]:.2f}/{c['fd_rms'][1]:.2f}, max Re "
                  f"{c['max_re']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
