"""Section ``bifurcation``: how the controller's rest point, its gating regimes and its
learning loop change with their parameters (pseudo-arclength continuation with
:mod:`symmotor.analysis.continuation`; beyond the thesis).

Three maps, at the thesis's size (two modules, 4096-node forward and 729-node inverse
nets; quick mode: 729-node forward nets and fewer points), each one library call:

1. Home posture, learning frozen: the rest point under the frozen blended command (5.8)
   continued in ``s``, ``lambda = (1 - s, s)``, from the task-1 module alone to the
   task-2 module alone, and in the curl gain ``b_c`` from 0 to 60 N s/m with each module alone
   (:func:`symmotor.analysis.restpoint.rest_point_maps`). Hopf points and their
   frequencies are located; one is confirmed by integrating the nonlinear arm on both
   sides.
2. Responsibility versus field strength
   (:func:`symmotor.analysis.regimes.gating_regimes`): with the weights frozen at the
   trained ``task3_stable`` modules, the periodic regimes of the gating over one cycle of
   the 8 centre-out reaches continued in ``b_c`` over [0, 60] N s/m, for consolidation
   and the thesis's soft-max (:data:`MAP_STRATEGIES`): which module is responsible at
   each field strength, folds, hysteresis, and a direct simulation of a slow ramp.
3. The learning loop (:func:`symmotor.analysis.armlinear.learning_loop_boundary`): the
   5 ms feedback-error loop (7.7) around the linearised arm at home, its stability
   boundary in ``(b_c, alpha_id)``, checked against the bisection of the spectral radius.

The modules come from the task sections' checkpoints (trained or loaded by their helpers).
"""
from __future__ import annotations

import time

import numpy as np

from symmotor.analysis.armlinear import learning_loop_boundary
from symmotor.analysis.regimes import gating_regimes
from symmotor.analysis.restpoint import rest_point_maps
from symmotor.model.arm import Arm
from symmotor.model.params import TargetParams
from symmotor.recipes import ALPHA, home_loop_limit, sizes
from symmotor.reproduce.report import section
from symmotor.reproduce.sections.gating import train_task3
from symmotor.reproduce.sections.tasks import two_module_controller
from symmotor.util.parallel import thread_map
from symmotor.util.plotting import plt

#: Largest curl gain of the maps [N s/m].
B_MAX = 60.0
#: ``b_c`` is continued in units of 10 N s/m (so that steps in state and parameter are
#: commensurate); ``alpha_id`` in units of 0.01.
B_UNIT, ALPHA_UNIT = 10.0, 0.01
#: The strategies of map 2, named: consolidation (the README's Bifurcations section reports
#: its maps) and the thesis's soft-max.
MAP_STRATEGIES = ("consolidating", "softmax")
#: b_c values at which the learning-loop curve is checked and reported [N s/m].
LIMIT_CHECKS = (0.0, 20.0, 40.0, 60.0)


def _budget(ctx):
    if ctx.quick:
        return {"home_step": 0.05, "home_max_step": 0.25, "gate_step": 0.3,
                "gate_max_step": 2.0, "gate_points": 30, "warm": 6, "newton": 4,
                "ramp_values": (0.0, 20.0, 40.0, 60.0), "ramp_cycles": 1, "hold_cycles": 2,
                "confirm_t": 4.0, "grid": 7}
    return {"home_step": 0.02, "home_max_step": 0.1, "gate_step": 0.2,
            "gate_max_step": 1.5, "gate_points": 80, "warm": 12, "newton": 12,
            "ramp_values": (0.0, 10.0, 15.0, 18.0, 19.0, 20.0, 21.0, 22.0, 25.0, 30.0, 40.0,
                            50.0, 60.0),
            "ramp_cycles": 8, "hold_cycles": 15, "confirm_t": 12.0, "grid": 61}


def _home(pair, bud):
    """Map 1: the rest point in s and in b_c, Hopf points, one confirmed."""
    return rest_point_maps(pair, "b_c", B_MAX, B_UNIT, bud["confirm_t"], label="b_c [N s/m]",
                           step=bud["home_step"], max_step=bud["home_max_step"],
                           max_points=400)


def _style(stable):
    return "-" if stable else "--"


def _legend(ax):
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    if unique:
        ax.legend(unique.values(), unique.keys(), fontsize=7)


def _home_figure(in_s, alone):
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    branch_s, err = in_s.branch, in_s.hand_error_mm
    b_branches = {i: rp.branch for i, rp in alone.items()}
    lead = branch_s.eigenvalues[:, 0].real
    for idx, stable in branch_s.runs():
        label = "stable" if stable else "unstable"
        axes[0].plot(branch_s.p[idx], err[idx], _style(stable), color="C0", label=label)
        axes[1].plot(branch_s.p[idx], lead[idx], _style(stable), color="C0", label=label)
    for sp in branch_s.special:
        if sp.kind == "hopf":
            axes[0].plot(sp.p, err[sp.index], "o", color="C3", label="Hopf point")
            axes[1].plot(sp.p, lead[sp.index], "o", color="C3", label="Hopf point")
            axes[1].annotate(f"{sp.data['frequency_hz']:.2f} Hz", (sp.p, lead[sp.index]),
                             textcoords="offset points", xytext=(5, 8), fontsize=8)
    for ax in axes[:2]:
        ax.set_xlabel("s  (lambda = (1 - s, s))")
    axes[0].set_ylabel("rest point |x - x_d| [mm]")
    axes[0].set_title("rest point at home, learning frozen, b_c = 0", fontsize=9)
    axes[1].axhline(0, color="k", lw=0.5)
    axes[1].set_ylabel("largest Re(eigenvalue) [1/s]")
    axes[1].set_title("task-1 module (s = 0) to task-2 module (s = 1)", fontsize=9)
    for i, br in b_branches.items():
        lead_b = br.eigenvalues[:, 0].real
        for idx, stable in br.runs():
            axes[2].plot(B_UNIT * br.p[idx], lead_b[idx], _style(stable), color=f"C{i}",
                         label=f"module {i} alone, " + ("stable" if stable else "unstable"))
        if br.eigenvalues.shape[1] > 2:  # the second pair (third eigenvalue by Re)
            axes[2].plot(B_UNIT * br.p, br.eigenvalues[:, 2].real, ":", color=f"C{i}",
                         lw=1, label=f"module {i} alone, next eigenvalue")
        for sp in br.special:
            if sp.kind == "hopf":
                ev = br.eigenvalues[sp.index]
                re = ev[np.argmin(np.abs(ev.real))].real
                axes[2].plot(B_UNIT * sp.p, re, "o", color="C3", label="Hopf point")
                axes[2].annotate(f"{sp.data['frequency_hz']:.2f} Hz", (B_UNIT * sp.p, re),
                                 textcoords="offset points", xytext=(5, 8), fontsize=8)
    axes[2].axhline(0, color="k", lw=0.5)
    axes[2].set_xlabel("curl gain b_c [N s/m]")
    axes[2].set_ylabel("largest Re(eigenvalue) [1/s]")
    axes[2].set_title("each module alone, in the curl gain", fontsize=9)
    for ax in axes:
        _legend(ax)
    fig.tight_layout()
    return fig


def _responsibility(ctx, name, bud):
    """Map 2 for one strategy: the gating regimes of the trained task-3 modules in b_c."""
    t0 = time.time()
    ctrl = train_task3(ctx, name)[0]
    reg = gating_regimes(
        ctrl, "b_c", (0.0, B_MAX), B_UNIT, warm=bud["warm"], newton=bud["newton"],
        grid=bud["grid"], hold_cycles=bud["hold_cycles"], ramp=bud["ramp_values"],
        ramp_cycles=bud["ramp_cycles"], step=bud["gate_step"],
        max_step=bud["gate_max_step"], max_points=bud["gate_points"],
        log=lambda m: ctx.log(f"[{name}] {m}"))
    res = reg.summary
    ctx.log(f"[{name}] {len(reg.branches)} branch(es), folds at b_c = {res['folds_b_c']}; "
            f"slow ramp ({len(res['ramp']['b_c'])} field values x {bud['ramp_cycles']} "
            "cycles) done")
    res["wall_s"] = time.time() - t0
    return res, reg.branches


def _learning_limit(ctx):
    """Map 3: the loop's stability boundary in (b_c, alpha_id), continued."""
    g2 = home_loop_limit(0.0, sizes(ctx.quick).id_nodes).g_norm2
    bound = learning_loop_boundary(g2, posture_q=Arm().ik(TargetParams().center),
                                   values=LIMIT_CHECKS, task_alpha=ALPHA.thesis_id,
                                   scale=B_UNIT, alpha_scale=ALPHA_UNIT)
    return bound.summary, bound.branch


def _responsibility_figure(maps):
    fig, axes = plt.subplots(1, len(maps), figsize=(6.5 * len(maps), 4), squeeze=False)
    for ax, (name, (res, branches)) in zip(axes[0], maps.items()):
        ramp_b, ramp_lam = np.asarray(res["ramp"]["b_c"]), res["ramp"]["lambda_end_of_block"]
        lam1s = [np.array(b["lambda"])[:, 0] for b in res["branches"]]
        for br, lam1 in zip(branches, lam1s):
            for idx, stable in br.runs():
                ax.plot(B_UNIT * br.p[idx], lam1[idx], _style(stable), color="C0",
                        label="fixed point, " + ("stable" if stable else "unstable"))
            for sp in br.special:
                ax.plot(B_UNIT * sp.p, lam1[sp.index], "o", color="C3",
                        label=sp.kind.replace("_", "-"))
        n_up = (len(ramp_b) + 1) // 2
        lam = np.asarray(ramp_lam)
        ax.plot(ramp_b[:n_up], lam[:n_up, 0], "^", color="C1", ms=5, label="ramp up")
        ax.plot(ramp_b[n_up - 1:], lam[n_up - 1:, 0], "v", color="C2", ms=5,
                label="ramp down")
        ax.set_ylim(-0.02, 1.02)
        if res["folds_b_c"]:  # zoom on the folds
            lo, hi = min(res["folds_b_c"]), max(res["folds_b_c"])
            pad = max(1.0, 0.5 * (hi - lo))
            ins = ax.inset_axes([0.5, 0.3, 0.35, 0.4])
            for br, lam1 in zip(branches, lam1s):
                for idx, stable in br.runs():
                    ins.plot(B_UNIT * br.p[idx], lam1[idx], _style(stable), color="C0")
                for sp in br.special:
                    if sp.kind == "fold":
                        ins.plot(B_UNIT * sp.p, lam1[sp.index], "o", color="C3", ms=4)
            ins.set_xlim(lo - pad, hi + pad)
            ins.set_ylim(-0.02, 1.02)
            ins.tick_params(labelsize=7)
            ins.set_title(f"folds at {lo:.2f} and {hi:.2f} N s/m", fontsize=7)
        ax.set_xlabel("curl gain b_c [N s/m]")
        ax.set_ylabel("lambda_1 (task-1 module) at the cycle's start")
        ax.set_title(f"{name} gating: periodic regimes of the 8-reach cycle, weights "
                     "frozen", fontsize=9)
        _legend(ax)
    fig.tight_layout()
    return fig


def _limit_figure(res, branch):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    if branch is not None:
        rho = np.abs(branch.eigenvalues[:, 0])
        for idx, stable in branch.runs():
            axes[0].plot(ALPHA_UNIT * branch.p[idx], rho[idx], _style(stable), color="C0",
                         label="x = 0, " + ("stable" if stable else "unstable"))
        for sp in branch.special:
            axes[0].plot(ALPHA_UNIT * sp.p, 1.0, "o", color="C3",
                         label=sp.kind.replace("_", "-"))
    axes[0].axhline(1, color="k", lw=0.5)
    axes[0].set_xlabel("alpha_id")
    axes[0].set_ylabel("spectral radius of the 5 ms loop")
    axes[0].set_title("feedback-error loop at home, b_c = 0", fontsize=9)
    b, al = np.asarray(res["b_c"]), np.asarray(res["alpha_id"])
    axes[1].plot(b, al, "-", color="C0", label="continued boundary")
    axes[1].fill_between(b, 0, al, color="C0", alpha=0.12, label="stable")
    for c in res["checks"]:
        axes[1].plot(c["b_c"], c["bisection"], "x", color="C3", ms=8,
                     label="bisection of the spectral radius")
    axes[1].axhline(0.01, color="C7", ls=":", label="tasks' alpha_id = 0.01")
    axes[1].set_xlabel("curl gain b_c [N s/m]")
    axes[1].set_ylabel("alpha_id at the stability boundary")
    axes[1].set_title(f"stability boundary ({res['kind'].replace('_', '-')} curve)",
                      fontsize=9)
    for ax in axes:
        _legend(ax)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- section
@section("bifurcation", title="Bifurcations: rest point, gating regimes and learning loop "
         "continued in their parameters", order=70, options=("strategy", "gating.*"),
         after=("task1", "task2", "task3_stable"))
def bifurcation(ctx):
    """Continuation of the three maps of the module docstring.

    Parameters
    ----------
    ctx : symmotor.reproduce.report.Context
        Run context; ``ctx.quick`` shrinks nets and point counts.
    """
    t0 = time.time()
    bud = _budget(ctx)
    pair = two_module_controller(ctx, [0.5, 0.5], True)
    fd_nodes, id_nodes = pair.modules[0].fd.grid.n_nodes, pair.modules[0].id.grid.n_nodes
    t_train = time.time() - t0

    # ---- 1. home posture -------------------------------------------------------------
    home, in_s, alone = _home(pair, bud)
    ctx.log(f"home: Hopf points in s {[round(h['s'], 4) for h in home['hopf']]} "
            f"({time.time() - t0:.0f} s)")
    ctx.savefig(_home_figure(in_s, alone), "bifurcation_home",
                "Rest point at home with learning frozen: continued in the blend s of the "
                "task-1 and task-2 modules (lambda = (1 - s, s)) and, for each module "
                "alone, in the curl gain. Solid: stable, dashed: unstable; dots: Hopf "
                "points with their frequency.")
    t_home = time.time() - t0 - t_train

    # ---- 2. responsibility versus field ------------------------------------------------
    chosen = ctx.options.get("strategy")
    names = [chosen] if chosen else list(MAP_STRATEGIES)
    # independent per strategy: side by side (thread_map), in order
    maps = dict(zip(names, thread_map(lambda name: _responsibility(ctx, name, bud), names)))
    ctx.savefig(_responsibility_figure(maps), "bifurcation_responsibility",
                "Periodic regimes of the gating over the 8-reach cycle (weights frozen at "
                "the trained task-3 modules) against the curl gain: lambda_1 of the task-1 "
                "module at the cycle's start. Solid: stable, dashed: unstable; dots: "
                "special points; triangles: direct simulation of a slow ramp up and down.")
    t_resp = time.time() - t0 - t_train - t_home

    # ---- 3. learning loop --------------------------------------------------------------
    limit, loop_branch = _learning_limit(ctx)
    ctx.log(f"learning loop: {limit.get('kind')} curve, {len(limit.get('b_c', []))} points")
    if limit.get("b_c"):
        ctx.savefig(_limit_figure(limit, loop_branch), "bifurcation_learning_limit",
                    "The 5 ms feedback-error loop (7.7) at home: spectral radius against "
                    "alpha_id at b_c = 0, and the stability boundary continued in "
                    "(b_c, alpha_id); crosses: bisection of the spectral radius.")

    # ---- report ------------------------------------------------------------------------
    _rows(ctx, home, maps, limit)
    ctx.note(_note(ctx, home, maps, limit, fd_nodes, id_nodes))
    resp = {name: m[0] for name, m in maps.items()}
    return {"home": home, "responsibility_vs_field": resp, "learning_limit": limit,
            "size": {"fd_nodes": fd_nodes, "id_nodes": id_nodes, "quick": bool(ctx.quick)},
            "timing_s": {"training_or_loading": t_train, "home": t_home,
                         "responsibility": t_resp,
                         "learning_limit": limit.get("wall_s", 0.0)},
            "wall_s": time.time() - t0}


def _fmt_list(values, fmt="{:.4g}"):
    return ", ".join(fmt.format(v) for v in values) if values else "none in range"


def _rows(ctx, home, maps, limit):
    ctx.row("home, learning frozen: Hopf points in s (lambda = (1 - s, s)), frequency", "-",
            "; ".join(f"s = {h['s']:.4f}, {h['frequency_hz']:.3f} Hz" for h in home["hopf"])
            or "none in [0, 1]")
    def kind(h):
        if h["stable_below"] is False and h["stable_above"] is False:
            return ", another pair unstable on both sides"
        return ", stabilising" if h["stable_above"] else ", destabilising"
    for key, m in home["b_c"].items():
        text = "; ".join(f"{h['b_c']:.3f} ({h['frequency_hz']:.3f} Hz{kind(h)})"
                         for h in m["hopf"])
        if not text:
            text = "none in range" + (f" ({'stable' if m['stable_at_0'] else 'unstable'} "
                                      "throughout)" if m["stable_at_0"] == m["stable_at_60"]
                                      else "")
        ctx.row(f"home, {key} alone: Hopf points in b_c [N s/m] (0-60)", "-", text)
    if "confirmation" in home:
        c = home["confirmation"]
        ctx.row("Hopf point confirmed by integration: envelope rate below / above [1/s]",
                "-", f"{c['below']['measured_rate']:.3g} (predicted "
                f"{c['below']['predicted_rate']:.3g}) / {c['above']['measured_rate']:.3g} "
                f"(predicted {c['above']['predicted_rate']:.3g})")
    for name, (res, _) in maps.items():
        ctx.row(f"[{name}] folds of the gating cycle map in b_c [N s/m]", "-",
                _fmt_list(res["folds_b_c"]))
        ctx.row(f"[{name}] hysteresis (continuation / slow ramp)", "-",
                f"{'yes' if res['hysteresis'] else 'no'} / "
                f"{'yes' if res['ramp']['hysteresis'] else 'no'}")
        rm = res["responsible_module"]
        ctx.row(f"[{name}] responsible module at b_c = 0 / 20 / 40 / 60 (ramp up)", "-",
                " / ".join(str(rm["module"][int(np.argmin(np.abs(np.asarray(rm['b_c']) - b)))])
                           for b in LIMIT_CHECKS))
        if res["lambda1_range"]:
            ctx.row(f"[{name}] lambda_1 over the stable regimes (0-60 N s/m)", "-",
                    f"{res['lambda1_range'][0]:.3f} - {res['lambda1_range'][1]:.3f} ("
                    f"{'partitioned' if res['partitioned'] else 'not partitioned'})")
        if res["hold"]:
            ctx.row(f"[{name}] direct runs from the fixed points: bistable between the "
                    "folds, one regime beyond each", "-",
                    "confirmed" if res["hold_confirms_folds"] else "not confirmed")
    if limit.get("checks"):
        ctx.row("feedback-error step limit alpha_id at b_c = 0 / 20 / 40 / 60 (continued)",
                "-", " / ".join(f"{c['continued']:.4g}" for c in limit["checks"]))
        ctx.row("same, largest relative difference from the bisection", "-",
                f"{max(c['relative_difference'] for c in limit['checks']):.2g}")
        ctx.row("the tasks' alpha_id = 0.01 destabilises the linearised loop above b_c "
                "[N s/m]", "-", limit["tasks_alpha_unstable_above_b_c"] or "never (0-60)")


def _note(ctx, home, maps, limit, fd_nodes, id_nodes):
    parts = [f"Size: {fd_nodes}-node forward and {id_nodes}-node inverse nets, two "
             f"modules{' (quick mode: reduced nets, fewer points)' if ctx.quick else ''}. "
             "Pseudo-arclength continuation with AD Jacobians (maps 1 and 3) and "
             "forward differences through the compiled reaches (map 2, chord "
             "corrections); special points located by Brent's method on sign-changing "
             "test functions."]
    if home["hopf"]:
        h = home["hopf"][0]
        parts.append(f"Home, learning frozen: the rest point changes stability at s = "
                     f"{h['s']:.4f} (lambda = ({1 - h['s']:.3f}, {h['s']:.3f})) through a "
                     f"Hopf point of {h['frequency_hz']:.3f} Hz "
                     f"({'stable above' if h['stable_above'] else 'unstable above'}).")
    else:
        parts.append("Home, learning frozen: no Hopf point for s in [0, 1].")
    if "confirmation" in home:
        c = home["confirmation"]
        parts.append(f"Integrating the nonlinear arm after a kick of 1e-4 rad "
                     f"({c['parameter']}): the oscillation {c['below']['oscillation']} at "
                     f"rate {c['below']['measured_rate']:.3g}/s below and "
                     f"{c['above']['oscillation']} at {c['above']['measured_rate']:.3g}/s "
                     "above the Hopf point ("
                     f"{'confirmed' if c['confirmed'] else 'NOT confirmed'}).")
    for name, (res, _) in maps.items():
        if res.get("jacobian_checks"):
            worst = max(c["multiplier_difference"] for c in res["jacobian_checks"])
            parts.append(f"[{name}] the difference Jacobian of the gating cycle map against "
                         "forward-mode AD through the controller's step at each branch's "
                         f"start: multipliers within {worst:.2g} ("
                         + ("reliable" if res["reliable"] else "NOT reliable") + ").")
        if not res["branches"]:
            parts.append(f"[{name}] gating cycle map: no periodic regime found ("
                         + "; ".join(res["errors"]) + ").")
            continue
        lo, hi = res["lambda1_range"] or (float("nan"), float("nan"))
        ramp = res["ramp"]
        half = (", lambda_1 = 1/2 at b_c = " + _fmt_list(res["lambda1_half_b_c"])
                if res["lambda1_half_b_c"] else "")
        parts.append(
            f"[{name}] gating cycle map (weights frozen, {res['state']['coordinates']}): "
            f"folds at b_c [N s/m]: {_fmt_list(res['folds_b_c'])}, hysteresis "
            f"{'yes' if res['hysteresis'] else 'no'}; lambda_1 of the stable regimes "
            f"{lo:.3f}-{hi:.3f} ({'partitioned' if res['partitioned'] else 'not partitioned'}"
            f"{half}). "
            f"Slow ramp ({ramp['cycles_per_value']} cycles of the 8 reaches per field value): "
            f"switches up within {ramp['switch_up_between']}, down within "
            f"{ramp['switch_down_between']} N s/m; the slowest relaxation of a stable "
            f"regime is |mu| = {res['slowest_multiplier']:.6f} per cycle (a variance "
            "filter (5.6), whose rate is gated by the module's lambda), so such a ramp is "
            "not quasi-static"
            + ("; near a fold the passage is slow as well." if res["folds_b_c"] else "."))
        if res["hold"]:
            parts.append(f"[{name}] started at the continued fixed points and held for "
                         f"{res['hold'][0]['cycles']} cycles: " + "; ".join(
                             f"b_c = {h['b_c']:.2f} ({h['where']}), module "
                             f"{h['start_module']} -> {h['end_module']}" for h in res["hold"])
                         + (" (as the folds predict)." if res["hold_confirms_folds"]
                            else " (NOT as the folds predict)."))
    if limit.get("checks"):
        parts.append(f"Learning loop: the stability boundary is a {limit['kind']} curve; "
                     "alpha_id at its b_c values: " + ", ".join(
                         f"{c['continued']:.4g} at {c['b_c']:g} N s/m" for c in limit["checks"])
                     + " (the bisection of the spectral radius agrees to "
                     f"{max(c['relative_difference'] for c in limit['checks']):.1g}); the "
                     "tasks' alpha_id = 0.01 lies beyond it above b_c = "
                     f"{limit['tasks_alpha_unstable_above_b_c'] or float('nan'):.4g} N s/m.")
    return " ".join(parts)
