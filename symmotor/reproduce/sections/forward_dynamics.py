"""Section ``forward_dynamics``: the forward dynamic model of section 7.4.1, Fig. 7-7 to 7-10.

Trains the 729-node and the 4096-node forward dynamic nets (5.1) on line in the
unperturbed context, as the thesis did, keeps the best validated weights, compares a
least-squares fit of the same nets, and also trains both sizes in the 40 N s/m curl field
for later tasks. Trained nets are saved under ``out/models/`` (``fd729.npz``,
``fd4096.npz``, ``fd729_curl.npz``, ``fd4096_curl.npz``).
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from symmotor.networks.dynamics import ForwardDynamicsParams, ForwardDynamicsTrainer
from symmotor.util.parallel import thread_map
from symmotor.util.plotting import plt
from symmotor.reproduce.report import section

THESIS = {729: {"x": 0.268, "y": 0.239}, 4096: {"x": 0.155, "y": 0.130}}
FIGS = {729: ("7-7", "7-8"), 4096: ("7-9", "7-10")}
CURL_B_C = 40.0


def history_figure(histories, title):
    """Validation RMS (norm of x and y, 8 trained targets) against moves, per model.

    Parameters
    ----------
    histories : dict
        Label -> (history list of :meth:`ForwardDynamicsTrainer.train`, best moves).
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = plt.subplots(figsize=(6.5, 3.5))
    for label, (hist, best) in histories.items():
        m = [h["moves"] for h in hist]
        line, = ax.plot(m, [h["score"] for h in hist], "-", lw=1, label=label)
        ax.plot(m, [np.hypot(h["rms_acc_rotated"]["x"], h["rms_acc_rotated"]["y"])
                    for h in hist], ":", color=line.get_color(), lw=1)
        sel = [h for h in hist if h["moves"] == best]
        if sel:
            ax.plot(best, sel[0]["score"], "o", color=line.get_color())
    ax.set_xlabel("training moves")
    ax.set_ylabel("validation RMS |(x, y)| [m/s$^2$]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return fig


def time_history_figure(run, axis, dt, title):
    """Actual (solid) and estimated (dotted) hand acceleration along the 16 validation
    reaches, end to end: the 8 targets, then the 8 rotated 22.5 deg (Fig. 7-7 to 7-10).

    Parameters
    ----------
    run : dict
        Output of :meth:`ForwardDynamicsTrainer.validation_run`.
    axis : {0, 1}
        0 for x, 1 for y.
    dt : float
        Sample interval [s].
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    a, e = run["xdd"][..., axis], run["xdd_hat"][..., axis]
    n, T = a.shape
    t = np.arange(n * T) * dt
    fig, ax = plt.subplots(figsize=(10, 3.2))
    ax.plot(t, a.ravel(), "k-", lw=0.9, label="actual")
    ax.plot(t, e.ravel(), "b:", lw=1.3, label="estimate")
    for k in range(1, n):
        ax.axvline(k * T * dt, color="0.85" if k != 8 else "0.5", lw=0.6)
    name = "xy"[axis]
    ax.set_xlabel("time, reaches end to end [s] (targets 1-8, then rotated 1-8)")
    ax.set_ylabel(f"$\\ddot{{{name}}}$ [m/s$^2$]")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="upper right")
    return fig


def _round(d):
    return {k: float(v) for k, v in d.items()}


def _train_model(ctx, params, label, lstsq_stride, do_lstsq, plain=True):
    tr = ForwardDynamicsTrainer(params, name=label)
    res = tr.train(progress=ctx.progress)
    # the history already holds the validation of the kept and of the last weights
    final = res.history[-1]
    best = next(h for h in res.history if h["moves"] == res.best_moves)
    zero = tr.validate(np.zeros_like(res.W_final))
    out = {"nodes": params.n_nodes, "b_c": params.p_field[0], "moves": params.moves,
           "best_moves": res.best_moves,
           "rms_acc": _round(best["rms_acc"]),
           "rms_acc_targets": _round(best["rms_acc_targets"]),
           "rms_acc_rotated": _round(best["rms_acc_rotated"]),
           "final_rms_acc": _round(final["rms_acc"]),
           "final_rms_acc_rotated": _round(final["rms_acc_rotated"]),
           "zero_weights_rms_acc": _round(zero["rms_acc"]),
           "zero_weights_score": zero["score"],
           "train_wall_s": res.train_wall_s, "sim_s": res.sim_s,
           "wall_per_sim_s": res.train_wall_s / max(res.sim_s, 1e-300),
           "updates_fraction_last": res.history[-1]["updates"] if res.history else 0.0,
           "domain": res.net.stats.to_dict(),
           "history": {"moves": [h["moves"] for h in res.history],
                       "score": [h["score"] for h in res.history]}}
    if do_lstsq:
        U, A = res.samples
        groups = np.arange(len(U)) // params.move.n_steps
        sub = slice(None, None, lstsq_stride)
        samples, groups = (U[sub], A[sub]), groups[sub]
        ls, info = tr.fit_lstsq(samples, groups=groups)
        v = tr.validate(ls.W)
        vp = tr.validate(tr.fit_lstsq(samples, ridge=0.0)[0].W) if plain else None
        out["lstsq_rms_acc"] = _round(v["rms_acc"])
        out["lstsq"] = {"ridge": info["ridge"], "cv": info["cv"], "samples": len(groups),
                        "rms_acc_targets": _round(v["rms_acc_targets"]),
                        "rms_acc_rotated": _round(v["rms_acc_rotated"]),
                        "plain_rms_acc_targets": vp and _round(vp["rms_acc_targets"]),
                        "plain_rms_acc_rotated": vp and _round(vp["rms_acc_rotated"])}
    path = ctx.out / "models" / f"{label}.npz"
    meta = {k: v for k, v in out.items() if k not in ("history", "lstsq", "domain")}
    meta["params"] = {**{f.name: getattr(params, f.name) for f in dataclasses.fields(params)
                         if f.name not in ("plant", "move", "targets")},
                      "plant": params.plant.describe(),
                      "move": dataclasses.asdict(params.move),
                      "targets": dataclasses.asdict(params.targets)}
    res.net.save(path, **meta)
    out["file"] = path.relative_to(ctx.out).as_posix()
    return tr, res, out


@section("forward_dynamics", title="Forward dynamic model (section 7.4.1, Fig. 7-7 to 7-10)",
         order=30)
def forward_dynamics(ctx):
    """Run the section: train, validate, fit, plot and save the forward dynamic nets.

    Parameters
    ----------
    ctx : symmotor.reproduce.report.Context
        Run context; ``ctx.quick`` trains 8 moves per net instead of 800.

    Returns
    -------
    dict
        ``models`` and ``models_curl`` (one dict per net), ``wall_s``, ``sim_s`` (all
        simulated training time), ``wall_per_sim_s`` (wall time per simulated second of
        training of the 4096-node net: 200 updates plus the arm).
    """
    t_start = time.time()
    moves = 8 if ctx.quick else ForwardDynamicsParams().moves
    stride = 8 if ctx.quick else 1
    out = {"models": [], "models_curl": []}
    histories, sim_s = {}, 0.0
    # The four nets are independent: trained side by side (thread_map; each reach is one
    # compiled kernel call), then reported in order.
    plans = [(ForwardDynamicsParams(nodes=nodes, moves=moves, seed=ctx.seed), "", True,
              not ctx.quick) for nodes in (3, 4)]
    plans += [(ForwardDynamicsParams(nodes=nodes, moves=moves, seed=ctx.seed,
                                     field={"b_c": CURL_B_C}), "_curl", False, False)
              for nodes in (3, 4)]
    trained = thread_map(lambda pl: _train_model(ctx, pl[0], f"fd{pl[0].n_nodes}{pl[1]}",
                                                 stride, pl[2], pl[3]), plans)
    for (params, *_), (tr, res, m) in zip(plans[:2], trained[:2]):
        n = params.n_nodes
        out["models"].append(m)
        sim_s += res.sim_s
        histories[f"{n} nodes"] = (res.history, res.best_moves)
        th = THESIS[n]
        for ax in "xy":
            ctx.row(f"forward dynamic net {n} nodes, RMS acc {ax} [m/s^2]", th[ax],
                    m["rms_acc"][ax])
        ctx.row("  same, rotated targets only, x / y [m/s^2]", "",
                f"{m['rms_acc_rotated']['x']:.3g} / {m['rms_acc_rotated']['y']:.3g}")
        ctx.row("  least squares, same net, x / y [m/s^2]",
                "≈0.2" if n == 729 else "",
                f"{m['lstsq_rms_acc']['x']:.3g} / {m['lstsq_rms_acc']['y']:.3g}")
        run = tr.validation_run(res.net.W)
        for axis, fig_no in enumerate(FIGS[n]):
            name = "xy"[axis]
            r = m["rms_acc"][name]
            ctx.savefig(time_history_figure(run, axis, params.move.dt,
                                            f"Fig. {fig_no}: {n} nodes, {name}-acceleration "
                                            f"(RMS {r:.3g} m/s$^2$)"),
                        f"fig{fig_no}_fd{n}_{name}",
                        f"Fig. {fig_no}: forward estimate of the {name} component of the "
                        f"hand acceleration, {n} nodes, unperturbed context; solid actual, "
                        f"dotted estimate; RMS {r:.3g} m/s^2 (thesis {THESIS[n][name]}).")
    for (params, *_), (_, res, m) in zip(plans[2:], trained[2:]):
        out["models_curl"].append(m)
        sim_s += res.sim_s
        histories[f"{params.n_nodes} nodes, curl"] = (res.history, res.best_moves)
    ctx.savefig(history_figure(histories, "validation during on-line training"),
                "fd_validation_history",
                "Validation RMS during on-line training (solid: 8 trained targets, what the "
                "best weights are selected on; dotted: the 8 rotated targets; dot: kept).")
    big = out["models"][1]
    out["sim_s"] = sim_s
    out["wall_per_sim_s"] = big["wall_per_sim_s"]
    ctx.row("wall time per simulated s of 4096-node forward training [s]", "",
            big["wall_per_sim_s"])
    m729, m4096 = out["models"]
    zero = m729["zero_weights_rms_acc"]
    rose = [m["nodes"] for m in out["models"]
            if max(m["history"]["score"], default=0) > m["zero_weights_score"]]
    early = ("" if not rose else
             f"Early in training the error of the {' and '.join(map(str, rose))}-node "
             "nets rises above that of zero weights (the acceleration itself, "
             f"{zero['x']:.2g} / {zero['y']:.2g} m/s^2): successive 5 ms samples are "
             "strongly correlated, so each update follows the current acceleration and "
             "disturbs the estimate elsewhere, until the weights cover all eight reaches. ")
    ctx.note(
        "On-line training as in section 7.4.1: the arm is driven open loop by the "
        "minimum-jerk equilibrium trajectory u(t) = IK(x_d(t)) (analytic IK, joint "
        "coordinates in rad) from rest at (0, 0.35) m, 1.2 s per reach, to the 8 targets "
        f"in random sets of eight; {moves} reaches per net (the thesis: about 100 per "
        "target). Every 5 ms the net takes one gradient step (3.6)/(5.10) with "
        "alpha_fd = 0.2 on the error between the true hand acceleration (4.3) and its "
        "estimate, skipped inside the boundary layer ||e|| < 0.17 m/s^2 (the tolerance "
        "7.4.1 states for the 4096-node net; used for both sizes). All weights "
        "start at zero. Arm: RK4 with 1 ms substeps, u recomputed at every stage.")
    ctx.note(
        "Validation (section 7.4.1): the time history of the estimate along reaches to the "
        "8 targets and the 8 targets rotated 22.5 deg; RMS per axis over all 240 samples "
        "of each reach. On-line training does not settle: the net was "
        "validated after every set of eight reaches and the weights with the lowest RMS "
        "on the 8 trained targets were kept (729 nodes: after "
        f"{m729['best_moves']} reaches, 4096: after {m4096['best_moves']}). The table's "
        "'RMS acc' pools both sets; the rotated set alone is the held-out number. The "
        "last weights are worse: 729 nodes "
        f"{m729['final_rms_acc']['x']:.3g} / {m729['final_rms_acc']['y']:.3g}, 4096 nodes "
        f"{m4096['final_rms_acc']['x']:.3g} / {m4096['final_rms_acc']['y']:.3g} m/s^2. "
        + early +
        "Pooled over eight equally spaced directions the RMS is almost "
        "rotation invariant, so the rotated targets differ little from the trained ones.")
    plain = m729["lstsq"]["plain_rms_acc_rotated"]
    plain = (f" (729 nodes, rotated targets: {plain['x']:.3g} / {plain['y']:.3g} m/s^2)"
             if plain else " (not run in quick mode)")
    ctx.note(
        "Least squares: the same net fitted on the distinct training samples (one reach "
        "per target: repeated open-loop reaches repeat their samples exactly"
        + (", every 8th sample in quick mode" if ctx.quick else "") + "). These "
        "samples lie on eight curves in the 6-D domain, so the activation matrix is "
        "numerically rank deficient and the plain minimum-norm fit interpolates the "
        f"trained reaches and extrapolates badly{plain}. The reported fit "
        "adds a ridge term chosen by leave-one-reach-out cross-validation on the training "
        f"reaches only (729: {m729['lstsq']['ridge']:g}, 4096: "
        f"{m4096['lstsq']['ridge']:g}); the rotated reaches play no part in it.")
    ctx.note(
        "Speed: one reach is one call of a compiled loop over the 240 steps of the 5 ms "
        "step (arm RK4 + network update, the weights updated in place; an InplaceKernel "
        "of the CasADi step); the four nets train two at a time, one per core. "
        f"4096 nodes: {1e3 * big['wall_per_sim_s']:.3g} ms of wall time per simulated "
        f"second of training (729 nodes: {1e3 * m729['wall_per_sim_s']:.3g} ms), "
        "validation excluded. Curl-field nets (b_c = 40 N s/m, counter-clockwise) were "
        "trained the same way for later tasks: "
        + "; ".join(f"{m['nodes']} nodes {m['rms_acc']['x']:.3g} / "
                    f"{m['rms_acc']['y']:.3g} m/s^2" for m in out["models_curl"]) + ".")
    out["wall_s"] = time.time() - t_start
    return out
