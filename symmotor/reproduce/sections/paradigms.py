"""Section ``paradigms``: the classical motor-adaptation paradigms run on the controller
with every gating strategy - adaptation and after-effects, savings, anterograde and
retrograde interference, spontaneous and evoked recovery, environmental consistency - the
two-state model fitted to each strategy's spontaneous-recovery series, and what carries
each recovery effect (expression or weights)."""
from __future__ import annotations

import copy
import time

import numpy as np
from matplotlib.ticker import MaxNLocator

from symmotor.analysis import twostate
from symmotor.control import paradigms as pd
from symmotor.control.protocol import Block, Protocol
from symmotor.recipes import task_controller
from symmotor.reproduce.report import section
from symmotor.reproduce.sections.gating import strategy_for
from symmotor.reproduce.sections.tasks import _single, ik_model
from symmotor.util.parallel import thread_map
from symmotor.util.plotting import plt

#: Strategies in the report's order; ``fixed`` runs one module, ``contextual`` three (a
#: pool), the others two.
ORDER = ("fixed", "softmax", "bayes", "consolidating", "pooled", "cued", "contextual")

#: Record keys kept in the stored series.
KEYS = ("phase", "kind", "b_c", "goal", "max_perp_mm", "early_perp_mm", "adaptation_index",
        "probe_index", "lam")

COLORS = {"fixed": "C0", "softmax": "C1", "bayes": "C2", "consolidating": "C3",
          "pooled": "C5", "cued": "C4", "contextual": "C6"}
PHASE_COLORS = {"A": "C3", "adapt": "C3", "readapt": "C3", "retest": "C3", "pair": "C3",
                "naive": "C3", "B": "C0", "clamp": "0.6", "after": "0.6"}
#: Environment colours of the consistency figure.
ENV_COLORS = {"consistent": "C3", "random": "0.45"}


def _strategies(ctx):
    chosen = ctx.options.get("strategy")
    return [chosen] if chosen else list(ORDER)


#: Spare modules beside the task-1 module: none for ``fixed``; two (a pool, one spare per
#: new context, A and B) for a strategy that recruits (``Strategy.recruits``); one for the
#: others.
POOL = 2


def _spares(strategy):
    if strategy.name == "fixed":
        return 0
    return POOL if strategy.recruits else 1


def _factory(ctx, name, c1):
    """A function returning the controller of ``name`` in its starting state: the task-1
    module alone for ``fixed`` (lambda = 1); for the others the task-1 module and
    spare copies of it (:data:`POOL` for contextual inference, one for the others) that are marked uncertain
    (sigma^2 = 10, as the empty module of task 3), so that all know the arm in the null
    field and a spare can take a new context; lambda(0) = [.9, .1, 0, ...]; consolidation
    credits module 1 with its task-1 use and the spares with none. One controller is
    built (its compiled step is reused); each call restores the start. ``c1`` is the
    task-1 controller."""
    ik = ik_model(ctx)
    plant = pd.paradigm_plant()
    strategy = strategy_for(ctx, name)
    s1 = float(c1.sig2[0])
    spares = _spares(strategy)
    modules = [copy.deepcopy(c1.modules[0]) for _ in range(1 + spares)]
    lam = [1.0] if not spares else [0.9, 0.1] + [0.0] * (spares - 1)
    ctrl = task_controller(modules, ik, lam, [s1] + [10.0] * spares, strategy, plant=plant)
    ctrl.z = strategy.initial_state(ctrl.n, use=c1.z)
    start = ctrl.state

    def make():
        ctrl.state = start
        return ctrl
    return make


def _trim(rec, phases=None):
    keep = [i for i, p in enumerate(rec["phase"]) if phases is None or p in phases]
    return {k: [rec[k][i] for i in keep] for k in KEYS}


def _triplets(rec):
    """The triplets of a consistency record (its channel trials and the field trials
    between them), with the keys of :data:`KEYS`."""
    keep = [i for i, b in enumerate(rec["block"])
            if ".channel" in b or ".triplet" in b]
    return {k: [rec[k][i] for i in keep] for k in KEYS}


def _environment(rec, phase):
    """Switch statistics of an environment's own field trials (triplets left out), and
    the sign of the field trial before each triplet (0: none)."""
    own = [(b, bc) for b, bc, p in zip(rec["block"], rec["b_c"], rec["phase"])
           if p == phase and ".channel" not in b and ".triplet" not in b]
    signs = np.sign([bc for _, bc in own])
    before, last = [], 0.0
    for b, bc, p in zip(rec["block"], rec["b_c"], rec["phase"]):
        if p != phase:
            continue
        if ".channel" in b:
            if int(b.rsplit("channel", 1)[1]) % 2 == 0:
                before.append(int(last))
        elif ".triplet" not in b:
            last = float(np.sign(bc))
    return {"trials": int(signs.size), "positive": int(np.sum(signs > 0)),
            "switch_rate": float(np.mean(signs[1:] != signs[:-1])) if signs.size > 1
            else 0.0, "sign_before_triplet": before}


def _mechanisms(ctrl, states):
    """What carries the index change of spontaneous recovery (over the clamp, from the
    state after B) and of evoked recovery (over the pair and the channel trials after it,
    from the state after the clamp): :func:`~symmotor.control.paradigms.mechanism` of
    the gated and the per-module indices (all 8 directions) and lambda at the two ends,
    with the per-module weight changes (:func:`~symmotor.control.paradigms.weight_changes`).
    The A module is the one whose own index after A is largest. Leaves the controller in
    the last state probed."""
    pairs = pd.expand(Block("probe", reaches=8, order="fixed"))

    def indices(state):
        ctrl.state = state
        return (pd.probe_mean(ctrl, pairs),
                [pd.probe_mean(ctrl, pairs, only=i) for i in range(ctrl.n)])

    a_module = int(np.argmax(indices(states["A"])[1]))
    out = {}
    for key, (s0, s1) in (("spontaneous_recovery", (states["B"], states["clamp"])),
                          ("evoked_recovery", (states["clamp"], states["evoked"]))):
        (g0, m0), (g1, m1) = indices(s0), indices(s1)
        m = pd.mechanism(s0.lam, s1.lam, g0, g1, m0, m1, a_module)
        out[key] = {**m, "weight_change": pd.weight_changes(s0, s1),
                    "lambda_start": [float(v) for v in s0.lam],
                    "lambda_end": [float(v) for v in s1.lam],
                    "module_index_start": m0, "module_index_end": m1,
                    "expressed_end": int(np.argmax(s1.lam))}
    return out


def _run(ctx, name, sz, c1):
    """Every paradigm for one strategy from the task-1 controller ``c1``; returns the
    series of each phenomenon, the spontaneous-recovery record, the modules' indices,
    the wall time and the extra diagnostics (the consistency environments and the
    recovery mechanisms)."""
    make = _factory(ctx, name, c1)
    seed = ctx.seed
    t0 = time.time()
    prog = None

    # Every protocol starts with the same baseline block: run it once (with the probes of
    # the recovery paradigm, which leave the state alone) and start each from its end.
    ctrl = make()
    base, rest = pd.recovery_protocol(sz, seed)
    rec_b = pd.run_protocol(ctrl, base, probe=pd.recovery_probes, progress=prog)
    after_base = ctrl.state

    def from_baseline(protocol):
        if protocol.blocks[0].describe() != base.blocks[0].describe():
            raise AssertionError("the paradigms' baselines differ")
        ctrl.state = after_base
        return pd.concat(rec_b, pd.run_protocol(ctrl, Protocol(protocol.blocks[1:]),
                                                progress=prog))

    rec_a = from_baseline(pd.adaptation_protocol(sz, seed))
    ctx.log(f"{name}: adaptation / savings {time.time() - t0:.0f} s")
    rec_nb = from_baseline(pd.exposure_protocol(-sz.b_c, sz, seed))
    modules = {"interference": {}, "recovery": {}}
    ctrl.state = after_base
    parts = [rec_b]
    for block in pd.interference_protocol(sz, seed).blocks[1:]:
        parts.append(pd.run_protocol(ctrl, block, progress=prog))
        if block.name in ("A", "B"):
            _module_indices(ctrl, f"after {block.name}", modules["interference"],
                            ctx.quick)
    rec_i = pd.concat(*parts)
    ctx.log(f"{name}: interference {time.time() - t0:.0f} s")

    ctrl.state = after_base
    parts = [rec_b]
    states = {}
    for block in rest.blocks:
        parts.append(pd.run_protocol(ctrl, block, probe=pd.recovery_probes,
                                     stop={"B": pd.index_at_or_below(0.0)}))
        states[block.name] = ctrl.state
        _module_indices(ctrl, f"after {block.name}", modules["recovery"], ctx.quick)
    rec_d = pd.concat(*parts)
    after_clamp = ctrl.state
    evoked, control = pd.evoked_protocols(sz, seed)
    branches = {}
    for key, state, prot in (("evoked", after_clamp, evoked), ("control", after_clamp, control),
                             ("naive_evoked", after_base, evoked),
                             ("naive_control", after_base, control)):
        ctrl.state = state
        branches[key] = _trim(pd.run_protocol(ctrl, prot))
        if key == "evoked":
            states["evoked"] = ctrl.state
    ctx.log(f"{name}: recovery {time.time() - t0:.0f} s")

    consistency, environments = {}, {}
    for phase, prot in zip(pd.CONSISTENCY_PHASES, pd.consistency_protocols(sz, seed)):
        rec = from_baseline(prot)
        consistency[phase] = _triplets(rec)
        environments[phase] = _environment(rec, phase)
    ctx.log(f"{name}: consistency {time.time() - t0:.0f} s")
    extra = {"consistency": environments, "mechanism": _mechanisms(ctrl, states)}

    series = {
        "adaptation": {"trials": _trim(rec_a, ("baseline", "adapt"))},
        "after_effects": {"trials": _trim(rec_a, ("baseline", "adapt", "washout"))},
        "savings": {"trials": _trim(rec_a)},
        "anterograde": {"naive": _trim(rec_nb), "interference": _trim(rec_i,
                                                                      ("baseline", "A", "B"))},
        "retrograde": {"trials": _trim(rec_i)},
        "spontaneous_recovery": {"trials": _trim(rec_d)},
        "evoked_recovery": {"trials": _trim(rec_d, ("baseline", "A")), **branches},
        "consistency": consistency,
    }
    return series, rec_d, modules, time.time() - t0, extra


def _two_state_inputs(rec):
    """Schedule (field in index units, clamp mask) and observations of the
    spontaneous-recovery record: the probes over every direction after trial n (state
    n + 1)."""
    kind = np.array(rec["kind"])
    field = np.array(rec["b_c"], float) / pd.REFERENCE_B_C
    clamp = kind == "channel"
    pr = np.array(rec["probe_index"], float)
    obs = np.flatnonzero(np.isfinite(pr))
    return field, clamp, pr[obs], obs + 1


def _fit(rec):
    field, clamp, y, obs = _two_state_inputs(rec)
    res = twostate.fit(y, field, clamp, obs)
    one = twostate.fit_single(y, field, clamp, obs)
    sim = twostate.simulate(res.params, field, clamp)
    return res, one, sim


def _washout(t):
    """How complete the washout was: last-set mean |max perp| and early signed error of
    the baseline and of the washout [mm]."""
    out = {}
    for p in ("baseline", "washout"):
        e = pd.select(t, "max_perp_mm", p, "field")[-8:]
        early = pd.select(t, "early_perp_mm", p, "field")[-8:]
        out[p] = {"abs_max_perp_mm": float(np.abs(e).mean()),
                  "early_perp_mm": float(early.mean())}
    return out


def published_recovery(sz):
    """The spontaneous-recovery effect of the two-state model with the published
    parameters on this paradigm, its B phase ended by the same rule (output <= 0): the
    reference a human-like learner gives for the criterion."""
    p = twostate.PUBLISHED
    f = [0.0] * sz.baseline + [1.0] * sz.long_a
    while True:
        x = twostate.simulate(p, f, np.zeros(len(f), bool))["x"]
        if x[-1] <= 0 or len(f) > sz.baseline + sz.long_a + sz.max_b:
            break
        f.append(-1.0)
    n_b = len(f) - sz.baseline - sz.long_a
    f += [0.0] * sz.clamp
    clamp = np.r_[np.zeros(len(f) - sz.clamp, bool), np.ones(sz.clamp, bool)]
    x = twostate.simulate(p, f, clamp)["x"]
    end_a = sz.baseline + sz.long_a
    return {"effect": float(x[-sz.clamp - 1:-1].mean() / x[end_a]), "b_trials": n_b}


def _module_indices(ctrl, when, out, quick=False):
    """Each module's adaptation index alone (all 8 directions), recorded under ``when``
    (not in quick runs)."""
    if ctrl.n > 1 and not quick:
        pairs = pd.expand(Block("probe", reaches=8, order="fixed"))
        out[when] = [pd.probe_mean(ctrl, pairs, only=i) for i in range(ctrl.n)]


# -- figures ------------------------------------------------------------------------------
def _layout(fig, top=0.5, bottom=0.55, left=0.09, right=0.98, hspace=0.4, wspace=0.15):
    """Fixed margins (``top``, ``bottom`` in inches; cheaper than tight_layout)."""
    h = fig.get_figheight()
    fig.subplots_adjust(top=1 - top / h, bottom=bottom / h, left=left, right=right,
                        hspace=hspace, wspace=wspace)


def _shade(ax, phases, x0=0):
    start = 0
    for k in range(1, len(phases) + 1):
        if k == len(phases) or phases[k] != phases[start]:
            c = PHASE_COLORS.get(phases[start])
            if c:
                ax.axvspan(x0 + start + 0.5, x0 + k + 0.5, color=c, alpha=0.08, lw=0)
            start = k


def _adaptation_fig(out, names):
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 1.9 * len(names) + 0.6),
                             sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        t = out[name]["savings"]["trials"]
        e = np.array(t["early_perp_mm"])
        kind = np.array(t["kind"])
        n = np.arange(1, len(e) + 1)
        _shade(ax, t["phase"])
        f = kind == "field"
        ax.plot(n[f], e[f], ".", ms=2.5, color=COLORS.get(name, "C7"))
        ax.plot(n[kind == "catch"], e[kind == "catch"], "v", ms=5, mfc="none", color="k",
                label="catch trials")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel("early perp.\nerror [mm]")
        ax.set_title(f"{name}", fontsize=9, loc="left")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("trial (baseline | curl A + catch | washout | curl A again)")
    fig.suptitle("Adaptation, after-effects and savings: signed perpendicular error over "
                 "the first half of each reach", fontsize=10)
    _layout(fig)
    return fig


def _curve(errors, goals, ref_e, ref_g, smooth=8):
    a = pd.normalised_adaptation(errors, goals, ref_e, ref_g)
    k = np.ones(smooth) / smooth
    return np.convolve(a, k, mode="valid")


def _exposure(t, phase):
    keep = [i for i, (p, k) in enumerate(zip(t["phase"], t["kind"]))
            if p == phase and k == "field"]
    return np.array([t["max_perp_mm"][i] for i in keep]), [t["goal"][i] for i in keep]


def _comparison_fig(out, names):
    fig, axes = plt.subplots(2, len(names), figsize=(2.6 * len(names), 5.2), sharey=True,
                             squeeze=False)
    for j, name in enumerate(names):
        s = out[name]["savings"]["trials"]
        e1, g1 = _exposure(s, "adapt")
        e2, g2 = _exposure(s, "readapt")
        ax = axes[0, j]
        ax.plot(_curve(e1, g1, e1, g1), color="k", label="first exposure")
        ax.plot(_curve(e2, g2, e1, g1), color=COLORS.get(name, "C7"), label="second exposure")
        ax.set_title(f"savings: {name}", fontsize=9)
        ax = axes[1, j]
        nb, ib = out[name]["anterograde"]["naive"], out[name]["anterograde"]["interference"]
        e0, g0 = _exposure(nb, "naive")
        eb, gb = _exposure(ib, "B")
        ax.plot(_curve(e0, g0, e0, g0), color="k", label="B naive")
        ax.plot(_curve(eb, gb, e0, g0), color=COLORS.get(name, "C7"), label="B after A")
        ax.set_title(f"anterograde: {name}", fontsize=9)
        for ax in axes[:, j]:
            ax.axhline(0.5, color="gray", ls=":", lw=0.8)
            ax.set_xlabel("trial")
    for ax in axes[:, 0]:
        ax.set_ylabel("adaptation\n1 - |e| / |e naive|")
        ax.legend(fontsize=7)
    axes[0, 0].set_ylim(-1.5, 1.05)
    fig.suptitle("Learning curves (running mean of 8 trials); dotted: the 50 % criterion",
                 fontsize=10)
    _layout(fig, hspace=0.55, left=0.07)
    return fig


def _recovery_fig(out, fits, names):
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.0 * len(names) + 0.6),
                             sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        t = out[name]["spontaneous_recovery"]["trials"]
        field, clamp, y, obs = _two_state_inputs(t)
        _shade(ax, t["phase"])
        ai = np.array(t["adaptation_index"], float)
        ax.plot(np.flatnonzero(clamp), ai[clamp], "x", ms=2.5, color="0.4",
                label="channel trials")
        ax.plot(obs, y, "o", ms=3, color=COLORS.get(name, "C7"), label="probes (8 directions)")
        if name in fits:
            sim = fits[name]["sim"]
            n = np.arange(len(sim["x"]))
            ax.plot(n, sim["x"], "k-", lw=1, label="two-state fit")
            ax.plot(n, sim["x_f"], "k:", lw=0.8, label="fast")
            ax.plot(n, sim["x_s"], "k--", lw=0.8, label="slow")
        ev = out[name]["evoked_recovery"]
        x0 = len(field)
        for key, style in (("evoked", "^"), ("control", "o")):
            ai = np.array(ev[key]["adaptation_index"], float)
            m = np.isfinite(ai)
            ax.plot(x0 + 1 + np.flatnonzero(m), ai[m], style, ms=2.5, mfc="none",
                    color="k" if key == "control" else "C3",
                    label="after two A trials" if key == "evoked" else "control")
        lam = np.array(t["lam"])
        if lam.shape[1] > 1:
            ax.plot(np.arange(len(lam)), lam[:, 1], color="0.5", lw=0.6,
                    label="lambda of module 2")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel("adaptation\nindex")
        ax.set_ylim(-1.1, 1.3)
        ax.set_title(name, fontsize=9, loc="left")
    axes[0, 0].legend(fontsize=6, ncol=3, loc="upper right")
    axes[-1, 0].set_xlabel("trial (baseline | long A | short B until index 0 | channel "
                           "trials | evoked branch)")
    fig.suptitle("Spontaneous and evoked recovery, with the two-state fit", fontsize=10)
    _layout(fig)
    return fig


def _consistency_fig(out, names):
    fig, axes = plt.subplots(1, len(names), figsize=(2.4 * len(names) + 0.6, 2.9),
                             sharey=True, squeeze=False)
    for ax, name in zip(axes[0], names):
        ser = out[name]["consistency"]
        for phase in pd.CONSISTENCY_PHASES:
            sta = pd.single_trial_adaptation(ser[phase], phase)
            k = np.arange(1, len(sta) + 1)
            ax.plot(k, sta, "o-", ms=3, lw=0.8, color=ENV_COLORS[phase],
                    label=f"{phase} (mean {sta.mean():.3g})")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("triplet")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=6)
    axes[0, 0].set_ylabel("single-trial adaptation\n(index after - before)")
    fig.suptitle("Environmental consistency: single-trial adaptation of each "
                 "channel - field (+b_c) - channel triplet", fontsize=10)
    _layout(fig, left=0.07, bottom=0.6)
    return fig


def _mechanism_cell(m):
    a = m["a_module"]
    wc = m["weight_change"]
    return (f"{m['carried_by']}: index {m['index_start']:.3g} -> {m['index_end']:.3g}, "
            f"lambda predicts {m['expression_change']:+.3g}, module indices "
            f"{m['weights_change']:+.3g}; lambda_A (module {a + 1}) "
            f"{m['lambda_A_start']:.2f} -> {m['lambda_A_end']:.2f}; relative weight change "
            "W / V per module " + ", ".join(f"{w:.2g} / {v:.2g}"
                                            for w, v in zip(wc["W"], wc["V"])))


def _matrix(out, names):
    lines = ["| phenomenon (criterion) | " + " | ".join(names) + " |",
             "|---|" + "---|" * len(names)]
    for ph, c in pd.CRITERIA.items():
        cells = [f"{out[ph][n]['effect']:.3g} {'yes' if out[ph][n]['shown'] else 'no'}"
                 for n in names]
        rel = ">" if c.above else "<"
        lines.append(f"| {ph} ({rel} {c.threshold:g}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@section("paradigms", title="Motor-adaptation paradigms with every gating strategy",
         order=65, options=("strategy", "gating.*"), after=("task1",))
def paradigms(ctx):
    """Adaptation, after-effects, savings, interference, spontaneous and evoked recovery
    on the controller (curl field 40 N s/m, catch and channel trials), each strategy from
    the same starting modules and seed; the two-state model fitted to the recovery
    series."""
    t0 = time.time()
    sz = pd.QUICK_SIZES if ctx.quick else pd.PARADIGM_SIZES
    names = _strategies(ctx)
    res, raw, fits, walls = {ph: {} for ph in pd.CRITERIA}, {}, {}, {}
    two_state, diagnostics = {}, {}
    c1 = _single(ctx, "task1")[0]
    # the strategies are independent: run side by side (thread_map), reported in order
    runs = thread_map(lambda name: _run(ctx, name, sz, c1), names)
    for name, (series, rec_d, modules, wall, extra) in zip(names, runs):
        walls[name] = wall
        raw[name] = series
        for ph, ser in series.items():
            effect, shown = pd.evaluate(ph, ser)
            res[ph][name] = {"series": ser, "effect": effect, "shown": shown}
        fit, one, sim = _fit(rec_d)
        fits[name] = {"sim": sim}
        two_state[name] = {**{k: fit.params[k] for k in twostate.NAMES},
                           "rmse": fit.rmse, "ci95": fit.ci95, "n_obs": fit.n_obs,
                           "at_bound": list(fit.at_bound), "one_state": one}
        ph = np.array(rec_d["phase"])
        lam = np.array(rec_d["lam"])
        diagnostics[name] = {
            "b_trials": int(np.sum(ph == "B")),
            "lambda_module2_mean": {p: float(lam[ph == p, -1].mean()) for p in
                                    ("baseline", "A", "B", "clamp")} if lam.shape[1] > 1
            else None,
            "washout": _washout(series["savings"]["trials"]),
            "module_index": modules if name != "fixed" else None,
            "wall_s": wall, **extra}
    out = {ph: res[ph] for ph in pd.CRITERIA}
    ctx.savefig(_adaptation_fig(raw, names), "paradigms_adaptation",
                "Early signed perpendicular error of every reach (mean over the first half "
                "of the path; positive: to the left, the way the counter-clockwise field "
                "pushes) through baseline, curl field with catch trials (triangles), "
                "washout and the curl field again; one row per strategy.")
    ctx.savefig(_comparison_fig(raw, names), "paradigms_learning_curves",
                "Savings (first vs second exposure to A) and anterograde interference "
                "(naive B vs B after A): adaptation 1 - |max perpendicular error| / that "
                "of the target's first naive reach, running mean of 8 trials.")
    ctx.savefig(_recovery_fig(raw, fits, names), "paradigms_recovery",
                "Adaptation index through the long A, the short B and the channel trials "
                "(probes: channel trials to all 8 targets with learning off), with the "
                "two-state fit (solid: output; dotted: fast; dashed: slow; the process with "
                "the smaller retention A is called fast), the responsibility of module 2 "
                "(grey line) and, after the clamp, the channel trials after two A trials "
                "and without them.")
    ctx.savefig(_consistency_fig(raw, names), "paradigms_consistency",
                "Single-trial adaptation (adaptation index of the channel trial after one "
                "+b_c trial minus that of the channel trial before it, same target) of "
                "each triplet, in the consistent environment (the field's sign switches "
                "with probability 0.1 per trial) and in the random one (0.9), both run "
                "from the state after the baseline.")
    criteria = {ph: {"statement": c.statement, "threshold": c.threshold,
                     "shown_if": "above" if c.above else "below"}
                for ph, c in pd.CRITERIA.items()}
    ctx.note("Criteria (fixed before the runs; `shown` follows from the stored series by "
             "the functions in `symmotor.control.paradigms.CRITERIA`): "
             + "; ".join(f"**{ph}** - {c.statement}" for ph, c in pd.CRITERIA.items())
             + ".")
    ctx.note("Set-up: the controller of the tasks on the plant curl field + channel "
             f"(k = {pd.CHANNEL_K:g} N/m, b = {pd.CHANNEL_B:g} N s/m), field A = "
             f"+{sz.b_c:g} N s/m, B = -{sz.b_c:g}; `fixed` runs the task-1 module alone "
             "(lambda = 1), every other strategy the task-1 module and a spare copy of it "
             "marked uncertain (lambda(0) = [.9, .1], sigma^2 = [task 1, 10]; "
             "consolidation credits only module 1 with its task-1 use); same seed and "
             "target orders for all. Cue (read by `cued` only): b_c / 40 of the block "
             "(catch trials keep their block's cue; the channel trials after B have cue "
             "0). Adaptation "
             "index: slope of the lateral force into the channel on the force that "
             "cancels 40 N s/m at the measured velocity; in the spontaneous-recovery "
             "paradigm it is measured by probes (channel trials with learning off, state "
             "restored, to all 8 targets, averaged) after every set of 8 in baseline and "
             "A and after every reach of B, which ends at the first probe <= 0. Phase "
             "lengths: "
             + ", ".join(f"{k} {v}" for k, v in vars(sz).items()) + ".")
    ctx.note("Effect x strategy (effect, criterion met):\n\n" + _matrix(out, names))
    ctx.note("Environmental consistency: after the baseline, "
             f"{sz.consistency} field trials of +-{sz.b_c:g} N s/m (half of each sign; "
             "the same targets in the same order) whose sign switches with probability "
             f"{sz.switch_consistent:g} per trial (consistent) or {sz.switch_random:g} "
             f"(random), each with the same {sz.triplets} triplets (channel, +b_c, "
             "channel to one target, cue 0 on the channel trials) from trial "
             f"{sz.triplet_from} on; both environments start from the state after the "
             "baseline. Switch rates drawn: " + ", ".join(
                 f"{ph} {diagnostics[names[0]]['consistency'][ph]['switch_rate']:.2f}"
                 for ph in pd.CONSISTENCY_PHASES) + ".")
    ctx.note("Mechanism of the recovery effects (`diagnostics.<strategy>.mechanism`): "
             "over the clamp (spontaneous recovery, from the state after B) and over the "
             "two A trials and the channel trials after them (evoked recovery, from the "
             "state after the clamp), the change D of the gated adaptation index (probes, "
             "all 8 directions) against the change that the responsibilities predict with "
             "every module's own index frozen at the start, sum_i (lambda_end,i - "
             "lambda_start,i) I_start,i; `carried_by` is `expression` if that accounts "
             f"for more than {pd.MECHANISM_FRACTION:.0%} of D, `weights` otherwise, and "
             f"`none` if |D| < {pd.MECHANISM_TOL:g} "
             "(`symmotor.control.paradigms.mechanism`). The A module is the one whose own "
             "index after A is largest; weight changes are relative Frobenius norms "
             "||W_end - W_start|| / ||W_start|| per module (inverse W, forward V).")
    pub = twostate.PUBLISHED
    ref = published_recovery(sz)
    for name in names:
        for ph, c in pd.CRITERIA.items():
            cell = res[ph][name]
            rel = ">" if c.above else "<"
            ctx.row(f"paradigms [{name}] {ph}", f"{rel} {c.threshold:g}",
                    f"{cell['effect']:.3g} ({'shown' if cell['shown'] else 'not shown'})")
        ts = two_state[name]
        ctx.row(f"paradigms [{name}] two-state fit A_f / B_f / A_s / B_s; RMSE",
                f"{pub['A_f']} / {pub['B_f']} / {pub['A_s']} / {pub['B_s']} (published)",
                " / ".join(f"{ts[k]:.3g} (at its bound)" if k in ts["at_bound"] else
                           f"{ts[k]:.3g} +- {ts['ci95'][k]:.2g}" for k in twostate.NAMES)
                + f"; {ts['rmse']:.3g} (one state: {ts['one_state']['rmse']:.3g})")
        for ph, m in diagnostics[name]["mechanism"].items():
            ctx.row(f"paradigms [{name}] mechanism of {ph}",
                    f"expression if lambda accounts for > {pd.MECHANISM_FRACTION:.0%} of "
                    "the index change", _mechanism_cell(m))
    ctx.note("Two-state model: published values A_f 0.92, B_f 0.03, A_s 0.996, B_s 0.004 "
             "(Smith, Ghazizadeh and Shadmehr 2006, PLoS Biology 4(6): e179, the "
             "parameters of their model of human force-field adaptation). Fits here: `scipy.optimize.least_squares` on "
             "the adaptation-index series of the spontaneous-recovery paradigm (the probes "
             "over all 8 directions in baseline, A, B and the clamp), five starts, bounds "
             "[0, 1], 95 % intervals from the Jacobian; the one-state RMSE is given for "
             "comparison. The published model on this paradigm (its B ended by the same "
             f"rule, after {ref['b_trials']} trials) has a spontaneous-recovery effect of "
             f"{ref['effect']:.2f}; the B phases here lasted "
             + ", ".join(f"{diagnostics[n]['b_trials']} ({n})" for n in names) + " trials.")
    out["two_state_fit"] = two_state
    out["published_two_state_recovery"] = ref
    out["criteria"] = criteria
    out["diagnostics"] = diagnostics
    out["strategies"] = names
    out["sizes"] = vars(sz)
    out["wall_s"] = time.time() - t0
    return out
