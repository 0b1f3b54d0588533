"""Sections ``inverse_dynamics`` (7.4.2) and ``task1`` ... ``task4`` (7.5, chapter 8)."""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np

from symmotor.control.controller import Controller, ControllerParams
from symmotor.control.training import train, validate
from symmotor.recipes import (ALPHA, controller_ik, empty_module, home_loop_limit, sizes,
                              single_module_task, task_controller, task_params,
                              thesis_task, two_module_task)
from symmotor.reproduce.report import section
from symmotor.util.plotting import paths_figure, plt

THESIS = {
    "inverse_dynamics": {"x": 3.02, "y": 1.81},
    "task1": {"total": 4.56, "x": 3.68, "y": 2.70, "sigma2": 0.30},
    "task2": {"total": 6.36, "x": 5.07, "y": 2.81, "sigma2": 0.72},
    # Validation figures of task 3 are x / y [mm] (7.5.2); those of task 4 totals (7.5.3).
    "task3": {"total": 7.60, "lambda": [0.55, 0.45],
              "module1_context1": (15.9, 9.56), "module2_context2": (7.87, 5.08)},
    "task4": {"x": 5.15, "y": 2.92, "module1_context1": 5.28, "module2_context2": 6.71},
}


def ik_model(ctx):
    """The controller's learned inverse kinematic net for this run (trained once, then
    loaded from ``OUT/models/controller``)."""
    return controller_ik(ctx.out / "models", seed=ctx.seed, quick=ctx.quick,
                         progress=ctx.progress)


def checkpoints(ctx):
    """This run's checkpoint folder."""
    return ctx.out / "checkpoints"


def _paths_fig(x, xd, title):
    goals = np.asarray(xd)[:, -1, :]
    fig = paths_figure(SimpleNamespace(x=np.asarray(x), xd=np.asarray(xd), targets=goals),
                       title)
    ax = fig.axes[0]
    for k in range(len(goals)):  # the 4 mm tolerance band around each straight path
        a, b = np.asarray(xd)[k, 0], goals[k]
        d = (b - a) / max(np.linalg.norm(b - a), 1e-12)
        n = np.array([-d[1], d[0]]) * 0.004
        for s in (1, -1):
            ax.plot([a[0] + s * n[0], b[0] + s * n[0]], [a[1] + s * n[1], b[1] + s * n[1]],
                    ":", color="gray", lw=0.7)
    return fig


def _lambda_fig(history, title):
    h = np.asarray(history)
    fig, ax = plt.subplots(figsize=(6, 3))
    for i in range(h.shape[1]):
        ax.plot(np.arange(1, len(h) + 1) * 8, h[:, i], label=f"module {i + 1}")
    ax.set_xlabel("moves")
    ax.set_ylabel("responsibility")
    ax.set_ylim(-0.02, 1.02)
    ax.legend()
    ax.set_title(title)
    return fig


@section("inverse_dynamics", title="Inverse dynamic model, preliminary (7.4.2, Fig. 7-12)",
         order=40)
def inverse_dynamics(ctx):
    """Feedback-error learning of one 729-node inverse model with a plain 4 mm boundary
    layer, ~150 passes over the 8 targets (1200 reaches): first with the thesis's
    alpha_id = 0.1, then with a step chosen from the linearised loop's limit."""
    t0 = time.time()
    ik = ik_model(ctx)
    limit = home_loop_limit(0.0)
    chosen = 0.01 if limit.alpha_limit is None else round(0.5 * limit.alpha_limit, 3)
    runs, sim_s = {}, 0.0
    for alpha in (ALPHA.preliminary_id, chosen):
        params = ControllerParams(alpha_id=alpha, alpha_fd=0.0, ramp_id=0.0)
        ctrl = Controller([empty_module(2, 3)], ik=ik, params=params, strategy="fixed",
                          lam=[1.0], sig2=[1.0])
        spec = thesis_task("task1", ctx.seed, ctx.quick, name="inverse_dynamics",
                           reaches=16 if ctx.quick else 1200)
        try:
            hist = train(ctrl, spec, progress=ctx.progress)
        except FloatingPointError as exc:
            runs[alpha] = {"diverged": str(exc)}
            ctx.log(f"alpha_id={alpha} diverged: {exc}")
            continue
        sim_s += hist["sim_s"]
        val = validate(ctrl, field={"b_c": 0.0})
        runs[alpha] = {"rms_mm": {"x": val["rms_mm"]["x"], "y": val["rms_mm"]["y"]},
                       "training_rms_mm": [r[1] * 1e3 for r in hist["recorded"]],
                       "moves": len(spec.schedule())}
        if alpha == chosen:
            ctrl.modules[0].id.save(ctx.out / "models" / "id_preliminary.npz",
                                    alpha_id=alpha)
            ctx.savefig(_paths_fig(val["x"], val["xd"],
                                   f"Fig. 7-12: after preliminary training, alpha_id={alpha}"),
                        "fig7-12_inverse_dynamics", "Fig. 7-12: hand paths with the 4 mm "
                        "band (dotted) after feedback-error training, learning frozen.")
    thesis_run = runs[ALPHA.preliminary_id]
    ctx.row("feedback-error step limit alpha_id, no field / curl 40 (linearised loop)", "-",
            f"{limit.alpha_limit:.3g} / {home_loop_limit(40.0).alpha_limit:.3g}")
    ctx.row("preliminary inverse model, thesis alpha_id = 0.1", "3.02 / 1.81 mm",
            "diverged" if "diverged" in thesis_run else
            "{x:.3g} / {y:.3g} mm".format(**thesis_run["rms_mm"]))
    for k in ("x", "y"):
        ctx.row(f"preliminary inverse model RMS {k}, alpha_id = {chosen} [mm]",
                THESIS["inverse_dynamics"][k], runs[chosen]["rms_mm"][k])
    ctx.note(f"The 5 ms feedback-error loop is an integral controller with gain "
             f"alpha ||g||^2 per step (||g||^2 = {limit.g_norm2:.2f} at home); linearised "
             f"about the home posture it loses stability at alpha_id = "
             f"{limit.alpha_limit:.3g} without field. The thesis's 0.1 is "
             f"run as printed and reported; the reported reproduction uses half the limit, "
             f"{chosen}. RMS over the 8 targets with learning frozen; learned inverse "
             "kinematic model (section 7.3); the inverse model in the loop at every RK4 "
             "stage.")
    return {"rms_mm": runs[chosen]["rms_mm"], "moves": runs[chosen]["moves"],
            "alpha_id": chosen, "alpha_limit": limit.to_dict(),
            "thesis_alpha_0.1": thesis_run, "sim_s": sim_s, "wall_s": time.time() - t0}


def id_velocity(ctx):
    """The inverse nets' velocity input of this run's tasks (``--set id_velocity=...``,
    :attr:`ControllerParams.id_velocity <symmotor.control.controller.ControllerParams>`;
    ``"measured"`` by default)."""
    return ctx.options.get("id_velocity", "measured")


def _velocity_note(ctx, name):
    if id_velocity(ctx) != "measured":
        ctx.note(f"{name}: the inverse nets' velocity input is the {id_velocity(ctx)} hand "
                 f"velocity (--set id_velocity={id_velocity(ctx)}; the thesis's controller "
                 f"feeds them the measured one).")


def _single(ctx, name):
    """Task 1 or 2 trained (or loaded from its finished checkpoint)."""
    t0 = time.time()
    ctrl, hist = single_module_task(name, ik_model(ctx), ctx.seed, ctx.quick,
                                    checkpoint=checkpoints(ctx), progress=ctx.progress,
                                    id_velocity=id_velocity(ctx))
    return ctrl, thesis_task(name, ctx.seed, ctx.quick), hist, time.time() - t0


def _task_result(ctx, name, spec, hist, wall, ctrl, validation):
    last = hist["recorded"][-1]
    res = {"moves": len(spec.schedule()),
           "rms_mm": {"total": 1e3 * last[1], "x": 1e3 * last[2], "y": 1e3 * last[3]},
           "lambda_final": ctrl.lam.tolist(), "sigma2_final": ctrl.sig2.tolist(),
           "lambda_history": hist["lambda_history"],
           "validation_rms_mm": validation, "wall_s": wall, "sim_s": hist["sim_s"],
           "outside_domain": {f"{kind}{i + 1}": getattr(m, kind).stats.to_dict()
                              ["fraction_outside"] for i, m in enumerate(ctrl.modules)
                              for kind in ("fd", "id")}}
    p = hist["paths"]
    fig_no = {"task1": "7-19", "task2": "7-20"}.get(name, "")
    ctx.savefig(_paths_fig(p["x"], p["xd"], f"{'Fig. ' + fig_no + ': ' if fig_no else ''}"
                           f"{name}, last recorded set"),
                f"fig{fig_no}_{name}_paths" if fig_no else f"{name}_paths", f"{name}: hand paths of the last recorded set of eight "
                "with the 4 mm band.")
    if ctrl.n > 1:
        fig_no = {"task3": "7-21", "task3_nudged": "8-3", "task4": "7-24"}[name]
        ctx.savefig(_lambda_fig(hist["lambda_history"], f"Fig. {fig_no}: {name}, "
                                "responsibilities"),
                    f"fig{fig_no}_{name}_lambda", f"{name}: mean responsibility over each set of eight reaches.")
    return res


def _single_section(ctx, name, fig):
    ctrl, spec, hist, wall = _single(ctx, name)
    v = validate(ctrl, field=spec.field)
    res = _task_result(ctx, name, spec, hist, wall, ctrl, {"context": v["rms_mm"]})
    res["alpha_fd"] = ALPHA.tasks_fd
    res["fd_rms_acc_frozen"] = v["fd_rms_acc"]
    ctx.row(f"{name} forward model RMS acc x / y, learning frozen [m/s^2]", "-",
            "{x:.3g} / {y:.3g}".format(**v["fd_rms_acc"]))
    if name == "task1" and not ctx.quick:
        # The thesis's literal alpha_fd, same schedule, for comparison (not checkpointed).
        alt = task_controller([empty_module(*sizes(ctx.quick))], ik_model(ctx), [1.0], [1.0],
                              "fixed", params=task_params(ALPHA.thesis_fd, id_velocity(ctx)))
        train(alt, spec, progress=ctx.progress)
        va = validate(alt, field=spec.field)
        res["alpha_fd_0.2"] = {"sigma2": float(alt.sig2[0]), "fd_rms_acc_frozen":
                               va["fd_rms_acc"], "rms_mm": va["rms_mm"]}
        ctx.row("task1 with thesis alpha_fd = 0.2: sigma^2 / frozen FD RMS x [m/s^2]",
                "0.30 / -", f"{alt.sig2[0]:.3g} / {va['fd_rms_acc']['x']:.3g}")
    for k in ("total", "x", "y"):
        ctx.row(f"{name} RMS position error {k} [mm]", THESIS[name][k], res["rms_mm"][k])
    ctx.row(f"{name} filtered variance sigma^2 [m^2/s^4]", THESIS[name]["sigma2"],
            float(ctrl.sig2[0]))
    ctx.note(f"{name}: figure {fig} of the thesis; RMS of the last recorded set "
             "(every fourth set of eight).")
    _velocity_note(ctx, name)
    return res


@section("task1", title="Task 1: one module, unperturbed (Fig. 7-19)", order=50,
         after=("inverse_dynamics",), options=("id_velocity",))
def task1(ctx):
    """Task 1: one empty module trained ~650 reaches without a field (7.5.1)."""
    return _single_section(ctx, "task1", "7-19")


@section("task2", title="Task 2: one module, curl field 40 N s/m (Fig. 7-20)", order=51,
         after=("inverse_dynamics",), options=("id_velocity",))
def task2(ctx):
    """Task 2: one empty module trained ~650 reaches in the 40 N s/m curl field (7.5.1)."""
    return _single_section(ctx, "task2", "7-20")


def two_module_controller(ctx, lam0, second_from_task2, strategy="softmax"):
    """This run's start of tasks 3 and 4 (:func:`symmotor.recipes.two_module_task`): tasks
    1 and 2 from the run's checkpoints, its learned inverse kinematic net."""
    return two_module_task(ik_model(ctx), lam0, ctx.seed, ctx.quick, second_from_task2,
                           strategy, checkpoint=checkpoints(ctx), progress=ctx.progress,
                           id_velocity=id_velocity(ctx))


def _two_module(ctx, name, lam0, second_from_task2):
    ctrl = two_module_controller(ctx, lam0, second_from_task2)
    spec = thesis_task(name, ctx.seed, ctx.quick)
    t0 = time.time()
    hist = train(ctrl, spec, checkpoint=checkpoints(ctx), progress=ctx.progress)
    wall = time.time() - t0
    figs = {"task3": ("7-22", "7-23"), "task4": ("7-25", "7-26")}.get(name)
    val, val_xy = {}, {}
    for key, i, b_c in (("module1_context1", 0, 0.0), ("module2_context2", 1, 40.0)):
        v = validate(ctrl, field={"b_c": b_c}, only=i)
        val[key], val_xy[key] = v["rms_mm"]["total"], v["rms_mm"]
        if figs:
            fig_no = figs[i]
            ctx.savefig(_paths_fig(v["x"], v["xd"], f"Fig. {fig_no}: {name}, module {i + 1} "
                                   f"alone in context {i + 1}"),
                        f"fig{fig_no}_{name}_{key}", f"Fig. {fig_no}: validation of {name}, "
                        f"module {i + 1} alone in context {i + 1}, learning frozen.")
    val["blended_context"] = validate(ctrl, field=spec.field)["rms_mm"]["total"]
    res = _task_result(ctx, name, spec, hist, wall, ctrl, val)
    res["validation_rms_mm_xy"] = val_xy
    _velocity_note(ctx, name)
    return res


def _two_module_rows(ctx, name, res, thesis_key):
    th = THESIS[thesis_key]
    ctx.row(f"{name} RMS position error [mm]", th.get("total", "-"), res["rms_mm"]["total"])
    ctx.row(f"{name} final responsibilities", th.get("lambda", "-"),
            str([round(v, 3) for v in res["lambda_final"]]))
    for k in ("module1_context1", "module2_context2"):
        xy = res["validation_rms_mm_xy"][k]
        if isinstance(th[k], tuple):
            ctx.row(f"{name} validation {k} x / y [mm]", f"{th[k][0]} / {th[k][1]}",
                    f"{xy['x']:.3g} / {xy['y']:.3g}")
        else:
            ctx.row(f"{name} validation {k} [mm]", th[k], xy["total"])


@section("task3", title="Task 3: task-1 module + empty module in the curl field (Fig. 7-21-7-24)",
         order=52, after=("task1",), options=("id_velocity",))
def task3(ctx):
    """Task 3: the task-1 module and an empty one, lambda(0) = [.9, .1], curl field (7.5.2)."""
    res = _two_module(ctx, "task3", [0.9, 0.1], False)
    _two_module_rows(ctx, "task3", res, "task3")
    return res


@section("task3_nudged", title="Task 3 rerun with lambda(0) = [.01, .99] (Fig. 8-3)", order=53,
         after=("task1",), options=("id_velocity",))
def task3_nudged(ctx):
    """Task 3 rerun from lambda(0) = [.01, .99] (chapter 8)."""
    res = _two_module(ctx, "task3_nudged", [0.01, 0.99], False)
    _two_module_rows(ctx, "task3_nudged", res, "task3")
    return res


@section("task4", title="Task 4: modules of tasks 1 and 2 in the 20 N s/m field (Fig. 7-25, 7-26)",
         order=54, after=("task1", "task2"), options=("id_velocity",))
def task4(ctx):
    """Task 4: modules of tasks 1 and 2 in the half-strength 20 N s/m field (7.5.3)."""
    res = _two_module(ctx, "task4", [0.9, 0.1], True)
    ctx.row("task4 RMS position error x [mm]", THESIS["task4"]["x"], res["rms_mm"]["x"])
    ctx.row("task4 RMS position error y [mm]", THESIS["task4"]["y"], res["rms_mm"]["y"])
    ctx.row("task4 final responsibilities", "-",
            str([round(v, 3) for v in res["lambda_final"]]))
    for k in ("module1_context1", "module2_context2"):
        ctx.row(f"task4 validation {k} [mm]", THESIS["task4"][k],
                res["validation_rms_mm"][k])
    return res
