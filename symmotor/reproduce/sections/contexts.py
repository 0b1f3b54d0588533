"""Section ``three_contexts``: three force-field contexts met in an order that is not
periodic, by a pool of modules (task 1's module and empty spares)."""
from __future__ import annotations

import time
from dataclasses import asdict

import numpy as np

from symmotor.analysis.lambdamap import lambda_fixed_point
from symmotor.analysis.retention import classify_contexts, engaged_modules
from symmotor.control import gating
from symmotor.control.protocol import Block, Protocol
from symmotor.control.training import train, validate
from symmotor.recipes import THESIS_TASKS, pool_task, single_module_reference
from symmotor.reproduce.report import option, section
from symmotor.reproduce.sections.gating import single_module_references, strategy_for
from symmotor.reproduce.sections.tasks import checkpoints, ik_model
from symmotor.util.parallel import thread_map
from symmotor.util.plotting import plt

#: The contexts: (name, curl gain b_c [N s/m]). Tasks 1 and 2 trained a module alone in
#: the first two; :func:`~symmotor.recipes.single_module_reference` trains one in the third.
CONTEXTS = (("null", 0.0), ("curl+40", 40.0), ("curl-40", -40.0))

#: The context of each block, in order: each context twice or more, not periodic. The
#: first block of a field neither module 1 nor a spare has met is a first exposure
#: (:data:`FIRST_EXPOSURE` reaches), every other block a re-exposure
#: (:data:`RE_EXPOSURE`).
SCHEDULE = ("curl+40", "null", "curl-40", "curl+40", "curl-40", "null")

#: Reaches of a first exposure: task 3's, in which an empty module learns the curl field.
FIRST_EXPOSURE = THESIS_TASKS["task3"][1]

#: Reaches of a re-exposure (those of the ``alternating`` blocks).
RE_EXPOSURE = 48

#: Strategies run by default, in report order.
STRATEGIES = ("contextual", "pooled")

#: Spare modules beside task 1's by default.
SPARES = 3

#: What the spares start from by default (``--set spare=empty|task1``;
#: :func:`~symmotor.recipes.pool_task`).
SPARE = "task1"

#: Outcome limits: a winner's mean lambda and its error against the context's reference.
LEVEL, RATIO = 0.9, 1.25


def _check_spares(key, value):
    if not value.isdigit() or int(value) < 1:
        raise ValueError("must be an integer >= 1")


def _check_spare(key, value):
    if value not in ("empty", "task1"):
        raise ValueError("must be 'empty' or 'task1'")


option("spares", _check_spares)
option("spare", _check_spare)


def schedule(ctx):
    """The protocol's blocks: ``(block name, context, b_c, reaches)`` in order (quick:
    16-reach first exposures, 8-reach re-exposures)."""
    first, again = (16, 8) if ctx.quick else (FIRST_EXPOSURE, RE_EXPOSURE)
    fields, seen, out = dict(CONTEXTS), {"null"}, []
    for k, name in enumerate(SCHEDULE):
        out.append((f"three_contexts_{k + 1}_{name}", name, fields[name],
                    again if name in seen else first))
        seen.add(name)
    return out


def _protocol(ctx, blocks, field=None):
    """The blocks as a :class:`Protocol` (``field``: every block in that field instead,
    named ``..._control``); a cue of 0 throughout (a cue would tell the field)."""
    return Protocol(tuple(
        Block(name if field is None else f"three_contexts_control_{k + 1}", reaches=reaches,
              field={"b_c": b_c if field is None else field}, seed=ctx.seed + 20 + k,
              record_every=1, cue=0.0)
        for k, (name, _, b_c, reaches) in enumerate(blocks)))


def references(ctx):
    """Each context's single-module error [mm]: an empty module trained alone in it, same
    seed (task 1 for the null field, task 2 for +40, :func:`single_module_reference` for
    -40), validated there with learning frozen."""
    t1, t2 = single_module_references(ctx)
    ref = single_module_reference({"b_c": -40.0}, ik_model(ctx), ctx.seed, ctx.quick,
                                  checkpoint=checkpoints(ctx), progress=ctx.progress)[0]
    return {"null": t1, "curl+40": t2,
            "curl-40": validate(ref, field={"b_c": -40.0})["rms_mm"]["total"]}


def _stability(ctrl, b_c):
    """The lambda cycle map's fixed point in field ``b_c`` (:func:`lambda_fixed_point`),
    with a complex leading multiplier written ``[re, im]`` and its modulus beside it."""
    fp = lambda_fixed_point(ctrl, field={"b_c": b_c}, max_cycles=12)
    mu = fp["multiplier"]
    fp["multiplier_abs"] = float(abs(mu))
    if isinstance(mu, complex):
        fp["multiplier"] = [mu.real, mu.imag]
    return fp


def evaluate(ctrl, refs):
    """Per context (learning frozen, gating on): the mean lambda, the winner (1-based),
    its error alone and its ratio to the reference, the lambda cycle map's stability;
    and the outcome (:func:`~symmotor.analysis.retention.classify_contexts`)."""
    out = {}
    for name, b_c in CONTEXTS:
        lam = validate(ctrl, field={"b_c": b_c}, gate=True)["lambda_mean"]
        win = int(np.argmax(lam))
        err = validate(ctrl, field={"b_c": b_c}, only=win)["rms_mm"]["total"]
        out[name] = {"winner": win + 1, "lambda": lam, "validation_rms_mm": err,
                     "error_ratio": err / refs[name], "stability": _stability(ctrl, b_c)}
    detail = classify_contexts({k: v["lambda"] for k, v in out.items()},
                               errors={k: v["validation_rms_mm"] for k, v in out.items()},
                               references=refs, level=LEVEL, ratio=RATIO)
    return out, detail


def _train(ctrl, protocol, ctx):
    """Train ``ctrl`` on ``protocol`` (checkpointed): the mean lambda of every set, the
    first / last set's RMS [mm] per block, and the simulated seconds."""
    lam, first, last, sim = [], [], [], 0.0
    for hist in train(ctrl, protocol, checkpoint=checkpoints(ctx), progress=ctx.progress):
        lam += hist["lambda_history"]
        first.append(1e3 * hist["recorded"][0][1])
        last.append(1e3 * hist["recorded"][-1][1])
        sim += hist["sim_s"]
    return lam, first, last, sim


def figure(blocks, lam, control, title):
    """Every module's mean lambda per set over the protocol (blocks shaded by context)
    and over the control session (the null field throughout)."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    colours = {"null": "C2", "curl+40": "C3", "curl-40": "C0"}
    for ax, hist, label in ((axes[0], lam, "protocol"), (axes[1], control, "control: null")):
        h = np.asarray(hist)
        sets = np.arange(1, len(h) + 1)
        for i in range(h.shape[1]):
            ax.plot(sets, h[:, i], color=f"C{i + 4}" if i else "k",
                    label=f"module {i + 1}" + (" (task 1)" if i == 0 else ""))
        start = 0
        for _, name, _, reaches in blocks:
            n = -(-reaches // 8)
            ax.axvspan(start + 0.5, start + n + 0.5, alpha=0.12,
                       color=colours[name] if label == "protocol" else colours["null"])
            if label == "protocol":
                ax.text(start + 0.5 + n / 2, 1.04, name, ha="center", fontsize=7)
            start += n
        ax.set_ylim(-0.02, 1.12)
        ax.set_ylabel(f"lambda ({label})")
    axes[0].legend(fontsize=7, loc="center right")
    axes[1].set_xlabel("set of 8 reaches")
    axes[0].set_title(title)
    fig.tight_layout()
    return fig


@section("three_contexts", title="Three contexts in a non-periodic order, a pool of modules",
         order=58, options=("strategy", "gating.*", "spares", "spare"), after=("task1", "task2"))
def three_contexts(ctx):
    """Task 1's module and ``--set spares=N`` spare modules (3; copies of task 1's module,
    or empty with ``--set spare=empty``: :data:`SPARE`) meet blocks of the null
    field and the curl fields of +40 and -40 N s/m (:data:`SCHEDULE`), with each strategy
    of :data:`STRATEGIES` (or the one of ``--set strategy=NAME``); then, learning frozen,
    which module each context recruits, its error alone against the context's
    single-module reference, the lambda cycle map's stability, and a control session in
    the null field alone."""
    t0 = time.time()
    chosen = ctx.options.get("strategy")
    names = [chosen] if chosen else list(STRATEGIES)
    unknown = [n for n in names if n not in gating.STRATEGIES]
    if unknown:
        raise ValueError(f"unknown strategy {unknown}; known: {sorted(gating.STRATEGIES)}")
    spares = int(ctx.options.get("spares", SPARES))
    spare = ctx.options.get("spare", SPARE)
    blocks = schedule(ctx)
    refs = references(ctx)

    def run(name):  # one strategy: the protocol, the evaluation, the control session
        w0 = time.time()
        ctrl = pool_task(ik_model(ctx), ctx.seed, ctx.quick, spares, strategy_for(ctx, name),
                         checkpoint=checkpoints(ctx), progress=ctx.progress,
                         spare=spare)
        control = ctrl.replace()
        lam, first, last, sim = _train(ctrl, _protocol(ctx, blocks), ctx)
        contexts, detail = evaluate(ctrl, refs)
        c_lam, _, _, c_sim = _train(control, _protocol(ctx, blocks, field=0.0), ctx)
        eng, c_eng = engaged_modules(lam), engaged_modules(c_lam)
        stable = all(c["stability"]["multiplier_abs"] < 1 and c["stability"]["reliable"]
                     for c in contexts.values())
        return {"contexts": contexts, "outcome": detail["outcome"], "outcome_detail": detail,
                "verdict": f"{detail['outcome']}; lambda cycle map "
                           + ("stable in every context" if stable else "not shown stable"),
                "modules_engaged": eng["count"], "engaged_modules": eng["engaged"],
                "peak_lambda": eng["peak_lambda"],
                "control_modules_engaged": c_eng["count"],
                "control_engaged_modules": c_eng["engaged"],
                "control_peak_lambda": c_eng["peak_lambda"],
                "first_set_rms_mm": first, "last_set_rms_mm": last,
                "lambda_history": lam, "control_lambda_history": c_lam,
                "gating_params": asdict(ctrl.strategy.params),
                "moves": sum(b[3] for b in blocks), "sim_s": sim + c_sim,
                "wall_s": time.time() - w0}

    out = {"contexts": dict(CONTEXTS), "spares": spares,
           "schedule": [{"block": b, "context": c, "b_c": f, "reaches": n}
                        for b, c, f, n in blocks],
           "single_module_rms_mm": refs, "strategies": {}}
    for name, res in zip(names, thread_map(run, names)):
        out["strategies"][name] = res
        ctx.savefig(figure(blocks, res["lambda_history"], res["control_lambda_history"],
                           f"three contexts, {name} gating, seed {ctx.seed}: "
                           f"{res['outcome']}"),
                    f"three_contexts_{name}_lambda",
                    f"Mean responsibility of every module per set of eight, {name} gating: "
                    "over the protocol (blocks shaded by context) and over the control "
                    "session in the null field.")
        for key, _ in CONTEXTS:
            c = res["contexts"][key]
            ctx.row(f"three_contexts [{name}] {key}: winner / lambda", "own module, >= 0.9",
                    f"{c['winner']} / {[round(v, 3) for v in c['lambda']]}")
            ctx.row(f"three_contexts [{name}] {key}: RMS, winner alone / reference [mm]",
                    f"<= {RATIO}x", f"{c['validation_rms_mm']:.3g} / {refs[key]:.3g} "
                    f"({c['error_ratio']:.3g}x)")
            fp = c["stability"]
            ctx.row(f"three_contexts [{name}] {key}: lambda cycle map, leading multiplier "
                    "(modulus)", "< 1",
                    f"{fp['multiplier_abs']:.3g}"
                    + ("" if fp["reliable"] else " (not reliable: see multiplier_error)"))
        ctx.row(f"three_contexts [{name}] spares engaged (peak lambda per module)", "-",
                f"{res['modules_engaged']} of {spares} "
                f"({', '.join(f'{p:.2f}' for p in res['peak_lambda'])})")
        ctx.row(f"three_contexts [{name}] control session (null only): spares engaged",
                "0", f"{res['control_modules_engaged']} of {spares} "
                f"({', '.join(f'{p:.2f}' for p in res['control_peak_lambda'])})")
        ctx.row(f"three_contexts [{name}] outcome", "retained",
                f"{res['outcome']}: {res['outcome_detail']['reason']}")
    ctx.note("Protocol: task 1's module (null field) and " + str(spares) + " spare modules "
             f"({'empty' if spare == 'empty' else 'copies of it'}, sigma^2 = 10), lambda(0) = [0.9, 0.1, 0, ...], meet blocks of "
             + ", ".join(f"{c} ({n})" for _, c, _, n in blocks)
             + " reaches (curl gains 0, +40, -40 N s/m), learning and gating on, no cue. A "
             "field's first exposure is as long as task 3 (an empty module learns it); "
             "re-exposures are as long as the alternating blocks. Then, learning frozen and "
             "the gating on, each context's mean lambda over the 8 targets; its winner "
             "(argmax) alone gives the error, against the same seed's single module trained "
             "alone in that context (tasks 1, 2, and a third for -40). Retained: every "
             f"context its own winner with lambda >= {LEVEL} and error <= {RATIO}x its "
             "reference; else blended (no winner at that level), shared (one module wins "
             "several contexts) or degraded. A spare is engaged when its set-mean lambda "
             "exceeded 0.5 in some set of training; the control session trains the same "
             "start in the null field alone for as many reaches, where no spare should be "
             "engaged. Stability: the lambda cycle map (weights frozen, sigma^2 held) from "
             "the final state, at most 12 cycles, leading multiplier in additive log-ratio "
             "coordinates.")
    out["wall_s"] = time.time() - t0
    out["sim_s"] = sum(r["sim_s"] for r in out["strategies"].values())
    return out
