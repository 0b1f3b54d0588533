"""Sections ``task3_stable`` and ``alternating``: gating that retains two behaviours
(thesis section 9.2, MOSAIC, HMM priors)."""
from __future__ import annotations

import time
from dataclasses import asdict, fields

import numpy as np

from symmotor.analysis import atrest, cyclemap, retention
from symmotor.analysis.evidence import context_evidence
from symmotor.analysis.lambdamap import lambda_fixed_point
from symmotor.analysis.retention import classify_outcome, intermediate_expression
from symmotor.control import gating
from symmotor.control.protocol import Block, Protocol
from symmotor.control.training import train, validate
from symmotor.recipes import pool_task, task3_controller, thesis_task
from symmotor.reproduce.report import section
from symmotor.reproduce.sections.tasks import (THESIS, _lambda_fig, _single, checkpoints,
                                               id_velocity, ik_model)
from symmotor.util.parallel import thread_map
from symmotor.util.plotting import plt

#: |mu| up to 1 + NEUTRAL_TOL counts as neutral (finite-difference monodromy products).
NEUTRAL_TOL = 1e-2

#: Strategies compared in ``task3_stable``, in report order. The first,
#: :class:`~symmotor.control.gating.Pooled`, is the section's result (``strategy``) and the
#: one ``alternating`` and the learning-on cycle maps run beside the thesis's soft-max: of
#: these it retains both contexts on the most seeds (README, Retention across seeds).
#: ``alternating`` runs contextual inference
#: (:class:`~symmotor.control.contextual.Contextual`) beside them.
TASK3_STRATEGIES = ("pooled", "contextual", "consolidating", "bayes", "cued", "softmax")


def strategy_for(ctx, name):
    """Strategy ``name`` with its own constants (:attr:`Strategy.defaults
    <symmotor.control.gating.Strategy>`) and the run's ``--set gating.FIELD=VALUE``
    overrides."""
    names = {f.name for f in fields(gating.GatingParams)}
    over = {k[len("gating."):]: float(v) for k, v in ctx.options.items()
            if k.startswith("gating.")}
    bad = sorted(set(over) - names)
    if bad:
        raise ValueError(f"unknown gating option(s) {bad}; known: {sorted(names)}")
    return gating.get_strategy(name).with_params(**over)


#: The two validation contexts of task 3: (name, curl gain b_c, cue).
CONTEXTS = (("context1", 0.0, 0.0), ("context2", 40.0, 1.0))


#: Empty modules of task 3's start for a strategy that recruits from a pool
#: (``Strategy.recruits``, e.g. :class:`~symmotor.control.contextual.Contextual`): task 3's
#: empty module and one more,
#: for a context that neither trained module explains (the half-strength field of
#: ``alternating``). The other strategies start from task 3's pair.
POOL = 2


def task3_start(ctx, name):
    """Task 3's controller for strategy ``name``: the task-1 module and task 3's empty
    module (:func:`~symmotor.recipes.task3_controller`), or :data:`POOL` empty modules for
    a strategy that recruits (:func:`~symmotor.recipes.pool_task`, the same first two)."""
    strategy = strategy_for(ctx, name)
    if strategy.recruits:
        return pool_task(ik_model(ctx), ctx.seed, ctx.quick, POOL, strategy,
                         checkpoint=checkpoints(ctx), progress=ctx.progress,
                         id_velocity=id_velocity(ctx))
    return task3_controller(ik_model(ctx), ctx.seed, strategy, ctx.quick,
                            checkpoint=checkpoints(ctx), progress=ctx.progress,
                            id_velocity=id_velocity(ctx))


def train_task3(ctx, name, traced=False):
    """Task 3 with strategy ``name`` (from :func:`task3_start`); with ``traced`` every set
    is run (no checkpoint) and recorded by :func:`symmotor.analysis.retention.trace`
    (returned as the fifth item)."""
    ctrl = task3_start(ctx, name)
    spec = thesis_task("task3", ctx.seed, ctx.quick, name=f"task3_{name}", cue=1.0)
    t0 = time.time()
    rows = None
    if traced:
        out = retention.trace(ctrl, spec, {k: {"field": {"b_c": b}, "cue": c}
                                           for k, b, c in CONTEXTS}, progress=ctx.progress)
        hist, rows = out["history"], out["trace"]
    else:
        hist = train(ctrl, spec, checkpoint=checkpoints(ctx), progress=ctx.progress)
    return ctrl, spec, hist, time.time() - t0, rows


def _cycle_proof(ctx, ctrl, b_c, lam):
    """Leading multipliers of the 8-reach cycle map of the whole slow state (weights,
    lambda, sigma^2, z) with learning on, at the partitioned state of a context.

    The smooth continuous form is used (boundary layers off, chapter 8): with them on the
    map is not differentiable. ``LM-shifted`` Arnoldi finds the modes the cycle changes
    most (largest |mu - 1|), and the (lambda, sigma^2) block is formed column by column
    (2N monodromy-vector products, central differences)."""
    cont = atrest.continuous_form(ctrl)
    cmap = cyclemap.CycleMap(cont, field={"b_c": b_c}, learn=True, gate=True, log=ctx.log)
    y = cmap.with_state(cmap.pack(cont), lam=lam)
    sp = cyclemap.cycle_spectrum(cmap, y, k=4 if not ctx.quick else 2, selection="LM-shifted",
                           method="fd", maxiter=60 if not ctx.quick else 10)
    mu = np.asarray(sp.multipliers)
    gate_mu = np.asarray([complex(*m) for m in sp.gating_block["multipliers"]])
    # Step study of the exact block: the same products at a 10x larger step.
    coarse = np.linalg.eigvals(cmap.block_jacobian(y, ["lambda", "sigma2"], method="fd",
                                                   h=1e-5))
    gate_err = float(max(np.min(np.abs(coarse - m)) for m in gate_mu))
    return {"active_multipliers": [[float(m.real), float(m.imag)] for m in mu],
            "gating_block_step_difference": gate_err,
            "reliable": bool(sp.arnoldi_converged and gate_err <= 1e-3 * max(
                1.0, float(np.max(np.abs(gate_mu))))),
            "active_blocks": [sp.block_names[int(np.argmax(r))] for r in sp.shares],
            "max_abs_active": float(np.max(np.abs(mu))) if mu.size else None,
            "gating_block_multipliers": [[float(m.real), float(m.imag)] for m in gate_mu],
            "max_abs_gating": float(np.max(np.abs(gate_mu))),
            "converged": sp.converged, "arnoldi_converged": sp.arnoldi_converged,
            "arnoldi_note": sp.arnoldi_note, "products": sp.products}


def _winner(ctrl, b_c, cue):
    """Mean lambda per module in the context of field ``b_c`` and cue ``cue`` (learning
    frozen, gating on), the winning module (1-based) and the RMS error [mm] with it alone."""
    v = validate(ctrl, field={"b_c": b_c}, gate=True, cue=cue)
    win = int(np.argmax(v["lambda_mean"]))
    return (v["lambda_mean"], win + 1,
            validate(ctrl, field={"b_c": b_c}, only=win)["rms_mm"]["total"])


def _outcome(ctrl, references):
    """:func:`classify_outcome` of ``ctrl`` in the two contexts, against the single-module
    errors ``references`` (no stability: for the alternating blocks)."""
    won = [_winner(ctrl, b_c, cue) for _, b_c, cue in CONTEXTS]
    return classify_outcome(won[0][0], won[1][0], errors=[w[2] for w in won],
                            references=references)


def single_module_references(ctx):
    """The seed's single-module errors [mm]: task 1's module in the null field, task 2's
    in the curl field (the yardsticks of the outcome)."""
    return (validate(_single(ctx, "task1")[0], field={"b_c": 0.0})["rms_mm"]["total"],
            validate(_single(ctx, "task2")[0], field={"b_c": 40.0})["rms_mm"]["total"])


def _evaluate(ctrl, references):
    """Mean lambda per context (learning frozen, gating on), each context's error with its
    winning module alone, the outcome (:func:`classify_outcome`, against the single-module
    errors ``references``) and, beside it, the lambda cycle map's fixed point and
    multiplier."""
    out = {"lambda": {}, "winner": {}, "validation_rms_mm": {}, "stability": {}}
    for key, b_c, cue in CONTEXTS:
        lam, win, err = _winner(ctrl, b_c, cue)
        out["lambda"][key], out["winner"][key], out["validation_rms_mm"][key] = lam, win, err
        # From the controller's final training state: context 2 starts where it was
        # trained, context 1 must switch.
        out["stability"][key] = lambda_fixed_point(ctrl, field={"b_c": b_c}, cue=cue,
                                                   max_cycles=12)
    stab = out["stability"]
    keys = ("context1", "context2")
    out["outcome_detail"] = classify_outcome(
        *(out["lambda"][k] for k in keys), errors=[out["validation_rms_mm"][k] for k in keys],
        references=references)
    out["outcome"] = out["outcome_detail"]["outcome"]
    stable = all(abs(stab[k]["multiplier"]) < 1 and stab[k]["reliable"] for k in stab)
    out["verdict"] = (f"{out['outcome']}; lambda cycle map "
                      + ("stable in both contexts" if stable else "not shown stable"))
    return out


def trace_figure(rows, references, title):
    """Four panels over the sets of a traced task 3: lambda_1; sigma^2 per module (log);
    the relative change of module 1's inverse and forward weights (the module trained in
    context 1); each module's RMS error alone in each context against 1.25x the
    single-module references."""
    sets = [r["set"] for r in rows]
    fig, axes = plt.subplots(4, 1, figsize=(7, 9), sharex=True)
    axes[0].plot(sets, [r["lam"][0] for r in rows], label="lambda_1 (module 1)")
    axes[0].set_ylabel("responsibility")
    axes[0].set_ylim(-0.02, 1.02)
    n = len(rows[0]["lam"])
    for i in range(n):
        axes[1].semilogy(sets, [r["sig2"][i] for r in rows], label=f"module {i + 1}")
        for key, style in (("context1", "-"), ("context2", ":")):
            axes[3].plot(sets, [r[key]["rms_mm"][i] for r in rows], style, color=f"C{i}",
                         label=f"module {i + 1} alone, {key}")
    for j, (part, style) in enumerate((("inverse", "-"), ("forward", "--"))):
        axes[2].plot(sets, [r["weight_change"][0][j] for r in rows], style, color="C0",
                     label=f"module 1, {part} weights")
    for k, (ref, style) in enumerate(zip(references, ("-", ":"))):
        axes[3].axhline(1.25 * ref, color="gray", ls=style, lw=0.8,
                        label=f"1.25x task {k + 1}")
    axes[1].set_ylabel("sigma^2")
    axes[2].set_ylabel("relative change")
    axes[3].set_ylabel("RMS [mm]")
    axes[3].set_yscale("log")
    axes[3].set_xlabel("set of 8 reaches")
    for ax in axes:
        ax.legend(fontsize=7, loc="best")
    axes[0].set_title(title)
    fig.tight_layout()
    return fig


@section("task3_stable", title="Task 3 with gating that retains two behaviours", order=56,
         options=("strategy", "gating.*", "cycle_proof", "trace", "id_velocity"),
         after=("task1", "task2"))
def task3_stable(ctx):
    """Task 3 (task-1 module + empty module, curl field) with each gating strategy of
    :data:`TASK3_STRATEGIES` (or the one of ``--set strategy=NAME``); the first is the
    reported one.

    ``--set id_velocity=desired`` feeds the inverse nets the desired velocity (tasks 1
    and 3; :attr:`ControllerParams.id_velocity
    <symmotor.control.controller.ControllerParams>`). ``--set cycle_proof=off`` skips
    the learning-on cycle maps (the costliest part; for sweeps that run them on a subset
    of seeds). ``--set trace=on`` records every set of training (lambda, sigma^2, z,
    weight changes, each module's errors alone in each context:
    ``comparison.<strategy>.trace``) and draws it."""
    t0 = time.time()
    proof = ctx.options.get("cycle_proof", "on") == "on"
    traced = ctx.options.get("trace", "off") == "on"
    chosen = ctx.options.get("strategy")
    names = [chosen] if chosen else list(TASK3_STRATEGIES)
    unknown = [n for n in names if n not in gating.STRATEGIES]
    if unknown:
        raise ValueError(f"unknown strategy {unknown}; known: {sorted(gating.STRATEGIES)}")
    t1, t2 = single_module_references(ctx)
    comparison = {}

    def run(name):  # one strategy: training, evaluation, cycle proof (no figures)
        ctrl, spec, hist, wall, rows = train_task3(ctx, name, traced)
        ev = _evaluate(ctrl, (t1, t2))
        ev["evidence"] = context_evidence(ctrl, {k: {"b_c": b} for k, b, _ in CONTEXTS},
                                          drivers=(0, 1)).to_dict()
        if proof and name in (names[0], "contextual", "softmax"):
            for key, b_c in (("context1", 0.0), ("context2", 40.0)):
                ev["stability"][key]["cycle"] = _cycle_proof(
                    ctx, ctrl, b_c, ev["stability"][key]["lambda"])
        return spec, hist, wall, rows, ev
    # The strategies are independent: run side by side (thread_map), reported in order.
    for name, (spec, hist, wall, rows, ev) in zip(names, thread_map(run, names)):
        if rows is not None:
            ev["trace"] = rows
            ctx.savefig(trace_figure(rows, (t1, t2), f"task 3, {name} gating, seed "
                                     f"{ctx.seed}: {ev['outcome']}"),
                        f"task3_stable_{name}_trace",
                        f"Task 3 set by set, {name} gating: responsibilities, variances, "
                        "weight changes, and each module's error alone in each context.")
        if "cycle" in ev["stability"]["context1"]:
            cyc = [ev["stability"][k]["cycle"] for k in ("context1", "context2")]
            worst = max(max(c["max_abs_active"] or 0.0, c["max_abs_gating"]) for c in cyc)
            ev["cycle_verdict"] = (
                f"learning on: largest |mu| of the active slow modes and the (lambda, "
                f"sigma^2) block {worst:.4g} "
                + ("(inside the unit circle up to the neutral directions)"
                   if worst <= 1 + NEUTRAL_TOL else "(outside the unit circle)")
                + ("" if all(c["arnoldi_converged"] for c in cyc) else
                   " [not reliable: Arnoldi not converged]")
                + ("" if all(c["gating_block_step_difference"] <= 1e-3 * max(
                    1.0, c["max_abs_gating"]) for c in cyc) else
                   " [not reliable: the (lambda, sigma^2) block changes by more than 1e-3 "
                   "between difference steps 1e-6 and 1e-5]"))
        ev.update(moves=len(spec.schedule()), wall_s=wall, sim_s=hist["sim_s"],
                  lambda_history=hist["lambda_history"])
        comparison[name] = ev
        ctx.savefig(_lambda_fig(hist["lambda_history"], f"task 3, {name} gating"),
                    f"task3_stable_{name}_lambda",
                    f"Mean responsibility per set of eight in the curl field, {name} gating.")
        for key in ("context1", "context2"):
            ctx.row(f"task3_stable [{name}] lambda in {key}", "-" if name != "softmax"
                    else str(THESIS["task3"]["lambda"]),
                    str([round(v, 3) for v in ev["lambda"][key]]))
            ctx.row(f"task3_stable [{name}] {key} RMS, winning module alone [mm]",
                    f"<= {1.25 * (t1 if key == 'context1' else t2):.3g} (1.25x task "
                    f"{1 if key == 'context1' else 2})", ev["validation_rms_mm"][key])
            fp = ev["stability"][key]
            ctx.row(f"task3_stable [{name}] {key} lambda cycle fixed point / multiplier",
                    "-", f"{fp['lambda'][0]:.3g} / {fp['multiplier']:.3g}"
                    + ("" if fp["reliable"] else " (not reliable: see multiplier_error)"))
            if "cycle" in fp:
                cy = fp["cycle"]
                act = ", ".join(f"{abs(complex(*m)):.3g} ({blk})" for m, blk in
                                zip(cy["active_multipliers"], cy["active_blocks"]))
                ctx.row(f"task3_stable [{name}] {key} |mu| of the most active slow modes, "
                        "learning on", "-", (act or "none") + cy["arnoldi_note"])
                ctx.row(f"task3_stable [{name}] {key} |mu| of the (lambda, sigma^2) block",
                        "-", ", ".join(f"{abs(complex(*m)):.4g}"
                                       for m in cy["gating_block_multipliers"]))
        fav = [[ev["evidence"][k][f"module_{d}"]["favoured"] for d in (1, 2)]
               for k in ("context1", "context2")]
        ctx.row(f"task3_stable [{name}] module favoured by the forward models' likelihood "
                "in context 1 / 2, module 1 or 2 driving alone", "1, 1 / 2, 2",
                f"{fav[0][0]}, {fav[0][1]} / {fav[1][0]}, {fav[1][1]}")
        ctx.row(f"task3_stable [{name}] outcome", "retained",
                f"{ev['outcome']}: {ev['outcome_detail']['reason']}")
        ctx.row(f"task3_stable [{name}] verdict (outcome; stability beside it)", "-",
                ev["verdict"])
        if "cycle_verdict" in ev:
            ctx.row(f"task3_stable [{name}] cycle map, learning on", "-", ev["cycle_verdict"])
    best = names[0]
    res = {"strategy": best, "outcome": comparison[best]["outcome"],
           "gating_params": asdict(strategy_for(ctx, best).params),
           "lambda_context1": comparison[best]["lambda"]["context1"],
           "lambda_context2": comparison[best]["lambda"]["context2"],
           "validation_rms_mm": comparison[best]["validation_rms_mm"],
           "stability": {"verdict": comparison[best]["verdict"],
                         "cycle_verdict": comparison[best].get("cycle_verdict"),
                         **comparison[best]["stability"]},
           "moves": comparison[best]["moves"],
           "single_module_rms_mm": {"task1": t1, "task2": t2},
           "comparison": comparison, "wall_s": time.time() - t0,
           "sim_s": sum(c["sim_s"] for c in comparison.values())}
    ctx.note("Validation: the 8 targets with learning frozen and the gating running "
             "(mean lambda over the reaches), then each context's error with its winning "
             "module alone. Stability: the map of lambda over one cycle of the 8 reaches "
             "(weights frozen, sigma^2 held) iterated to its fixed point; its multiplier "
             "(log-odds coordinates, forward-mode AD through the controller's step, "
             "cross-checked by differences and the iteration's contraction) inside the "
             "unit circle means a stable periodic regime of the gating (of the frozen "
             "models: with learning on, the module responsible in training also tracks "
             "within each reach, so training's regime can differ). For the reported "
             "strategy and the thesis's soft-max, also the cycle map of the whole slow "
             "state with learning on (boundary layers off, so that it is differentiable): "
             "the most active modes (largest |mu - 1|, Arnoldi on monodromy-vector "
             "products) and the whole (lambda, sigma^2) block; weight "
             "directions the reaches do not excite keep |mu| = 1 (neutral: the networks "
             "are over-parameterised). Evidence (every strategy): each module's forward-model "
             "error and likelihood in each context with module 1 or 2 driving alone "
             "(symmotor.analysis.evidence.context_evidence), and the module the likelihood "
             "favours: a strategy can only express the module its evidence favours. "
             "Context cue (cued strategy only): 0 without field, 1 in the curl field.")
    return res


#: The half-strength block of the alternating schedule, between the two contexts.
HALF = ("half", 20.0, 0.5)
#: Blocks of the alternating-context schedule: (label, field strength, cue).
BLOCKS = (("null", 0.0, 0.0), ("curl", 40.0, 1.0), ("null", 0.0, 0.0), ("curl", 40.0, 1.0),
          HALF, ("null", 0.0, 0.0))


@section("alternating", title="Alternating contexts after task 3", order=57,
         options=("strategy", "gating.*"), after=("task3_stable",))
def alternating(ctx):
    """Blocks of reaches switching between the null and curl fields (and the half-strength
    field of task 4) with learning on, from the task-3 modules of each strategy."""
    t0 = time.time()
    chosen = ctx.options.get("strategy")
    names = [chosen] if chosen else [TASK3_STRATEGIES[0], "contextual", "softmax"]
    block_moves = 16 if ctx.quick else 48
    out = {"blocks": [b[0] for b in BLOCKS], "block_moves": block_moves, "strategies": {}}
    refs = single_module_references(ctx)
    for name in names:
        ctrl = train_task3(ctx, name)[0]
        outcome_before = _outcome(ctrl, refs)
        retention = lambda: {  # noqa: E731
            "module1_context1": validate(ctrl, field={"b_c": 0.0}, only=0)["rms_mm"]["total"],
            "module2_context2": validate(ctrl, field={"b_c": 40.0}, only=1)["rms_mm"]["total"]}
        before = retention()
        protocol = Protocol(tuple(
            Block(f"alt_{k}", reaches=block_moves, field={"b_c": b_c}, seed=ctx.seed + 10 + k,
                  record_every=1, cue=cue) for k, (label, b_c, cue) in enumerate(BLOCKS)))
        lam_t, first, last = [], [], []
        for hist in train(ctrl, protocol):
            lam_t += hist["lambda_history"]
            first.append(1e3 * hist["recorded"][0][1])
            last.append(1e3 * hist["recorded"][-1][1])
        after = retention()
        outcome_after = _outcome(ctrl, refs)
        half_end = lam_t[(BLOCKS.index(HALF) + 1) * (block_moves // 8) - 1]
        out["strategies"][name] = {"first_set_rms_mm": first, "last_set_rms_mm": last,
                                   "half_end_lambda": half_end,
                                   "half_expressed_by": intermediate_expression(half_end),
                                   "retention_ratio": {k: after[k] / before[k]
                                                       for k in before},
                                   "lambda_history": lam_t, "validation_before": before,
                                   "validation_after": after,
                                   "outcome_before": outcome_before["outcome"],
                                   "outcome_after": outcome_after["outcome"],
                                   "outcome_detail_before": outcome_before,
                                   "outcome_detail_after": outcome_after}
        fig, ax = plt.subplots(figsize=(7, 3))
        h = np.asarray(lam_t)
        ax.plot(np.arange(1, len(h) + 1) * 8, h[:, 0], label="lambda_1 (module 1)")
        sets = block_moves // 8
        for k, (label, _, _) in enumerate(BLOCKS):
            ax.axvspan(k * sets * 8, (k + 1) * sets * 8, alpha=0.1,
                       color={"null": "C2", "curl": "C3", "half": "C4"}[label])
            ax.text((k + 0.5) * sets * 8, 1.03, label, ha="center", fontsize=8)
        ax.set_ylim(-0.02, 1.1)
        ax.set_xlabel("moves")
        ax.set_ylabel("responsibility")
        ax.set_title(f"alternating contexts, {name} gating")
        ctx.savefig(fig, f"alternating_{name}", f"Responsibility of module 1 over blocks of "
                    f"{block_moves} reaches, {name} gating.")
        for k, (label, _, _) in enumerate(BLOCKS):
            ctx.row(f"alternating [{name}] block {k + 1} ({label}) first / last set RMS [mm]",
                    "-", f"{first[k]:.3g} / {last[k]:.3g}")
        for key in before:
            ctx.row(f"alternating [{name}] {key} before / after [mm]", "-",
                    f"{before[key]:.3g} / {after[key]:.3g}")
        ctx.row(f"alternating [{name}] half-strength block: lambda at its end, expressed by",
                "a blend (each of modules 1, 2 in [0.3, 0.7]) or a module of its own",
                f"{[round(v, 2) for v in half_end]}: "
                f"{out['strategies'][name]['half_expressed_by']}")
        ctx.row(f"alternating [{name}] outcome before / after the blocks", "retained",
                f"{outcome_before['outcome']} / {outcome_after['outcome']}: "
                f"{outcome_after['reason']}")
    ctx.note("Savings: the first set of each re-exposure against the first exposure; "
             "retention: each module alone in its own context before and after all blocks; "
             "outcome: which module wins each context and its error against the seed's "
             "single-module tasks, as in task3_stable, before and after the blocks.")
    out["wall_s"] = time.time() - t0
    return out
