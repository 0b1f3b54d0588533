"""Section ``full_controller``: the chapter-8 stability analysis on the full controller.

What the thesis could not do (chapter 8 stops at the 12-state toy system): the coupled
state equations (8.1)-(8.9) with the real arm and the trained networks of the tasks, at
the thesis's size (two modules, 4096-node forward and 729-node inverse nets: 19,308 states;
quick mode: 729-node forward nets, 5,840 states).

* At rest, home posture, ``x_d`` = home: equilibria by Newton (neutral directions held),
  the complete spectrum from the low-rank factorisation ``A = J^ D``
  (:func:`symmotor.analysis.restspectrum.low_rank_spectrum`), cross-checked by seeded Arnoldi on
  Jacobian-vector products; the same with the boundary layers on.
* Along motion, context one, one cycle of the 8 centre-out reaches: the periodic reaching
  cycle of the gating with the weights frozen (Floquet multipliers), the same with
  sigma^2 frozen (the thesis's idealisation), the leading multipliers of the full cycle
  map with learning on (seeded Arnoldi on monodromy-vector products,
  :mod:`symmotor.analysis.cyclemap`) at the .5/.5 and at a partitioned state, and the
  responsibilities over repeated cycles.

The modules come from the task sections' checkpoints (trained or loaded by their helpers).
"""
from __future__ import annotations

import time

import numpy as np

from symmotor.analysis import atrest, cyclemap, restspectrum
from symmotor.analysis import stability as st
from symmotor.util.plotting import plt
from symmotor.control.coupled import StateLayout
from symmotor.reproduce.report import section
from symmotor.control.training import train
from symmotor.recipes import thesis_task
from symmotor.reproduce.sections.tasks import checkpoints, two_module_controller

BLOCK_ORDER = ("arm", "w1", "w2", "v1", "v2", "lambda", "sigma2")
PARTITIONED = (0.99, 0.01)
PARTITION_LEVEL = 0.75  # lambda_1 >= this (or <= 1 - this) counts as partitioned


def _budget(ctx):
    """Arnoldi and cycle budgets: quick mode seconds, full mode a few minutes."""
    if ctx.quick:
        return {"k": 2, "ncv": 5, "maxiter": 2, "tol": 1e-3, "cycles": 2, "warm": 1,
                "newton": 5, "newton_tol": 1e-7, "arnoldi_rest": 4}
    return {"k": 4, "ncv": 12, "maxiter": 25, "tol": 1e-5, "cycles": 40, "warm": 10,
            "newton": 12, "newton_tol": 1e-10, "arnoldi_rest": 6}


def _pair(ctx):
    """The task-4 pair: the task-1 module and the task-2 module (section 7.5.3)."""
    return two_module_controller(ctx, [0.5, 0.5], True)


def _task3(ctx):
    """Task 3's two modules (trained or loaded from its checkpoint, section 7.5.2)."""
    ctrl = two_module_controller(ctx, [0.9, 0.1], False)
    train(ctrl, thesis_task("task3", ctx.seed, ctx.quick), checkpoint=checkpoints(ctx),
          progress=ctx.progress)
    return ctrl


def _finite(ctrl):
    return all(np.isfinite(m.fd.W).all() and np.isfinite(m.id.W).all()
               for m in ctrl.modules) and np.isfinite(ctrl.sig2).all()


def _at_rest(ctrl, b_c, arnoldi_k):
    """Equilibrium and complete spectrum at rest (continuous form), or why not."""
    try:
        a = restspectrum.at_rest_spectrum(ctrl, field={"b_c": b_c}, arnoldi_k=arnoldi_k)
    except st.EquilibriumError as exc:
        return {"found": False, "error": str(exc)}, None, (None, None)
    b = a.problem.layout.blocks
    out = {"found": True, "b_c": b_c, **a.to_dict(),
           "v_difference": float(np.linalg.norm(a.X[b["v1"]] - a.X[b["v2"]])),
           "w_difference": float(np.linalg.norm(a.X[b["w1"]] - a.X[b["w2"]]))}
    return out, a.spectrum, (a.problem, a.X)


def _lambda_block(spec):
    modes = spec.lambda_modes(min_share=0.5)
    kinds = [m["kind"] for m in modes]
    summary = ("unstable" if "unstable" in kinds else
               "neutral" if "neutral" in kinds else "stable")
    return {"stability": summary, "modes": modes}


def _spectrum_fig(spec, multipliers, title):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ax = axes[0]
    kinds = st.classify_eigenvalues(spec.reduced, spec.tol)
    for kind, colour in (("stable", "C0"), ("neutral", "C7"), ("unstable", "C3")):
        v = np.array([z for z, k in zip(spec.reduced, kinds) if k == kind])
        if v.size:
            ax.plot(v.real, v.imag, "o", color=colour, label=f"{kind} ({v.size})")
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xscale("symlog", linthresh=0.01)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title(f"at rest: the {spec.m} eigenvalues of S = D J^\n(+ {spec.n - spec.m} "
                 f"structural zeros of {spec.n})", fontsize=9)
    ax.legend(fontsize=8)
    ax = axes[1]
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(t), np.sin(t), "k-", lw=0.6)
    for (label, mu), colour in zip(multipliers.items(), ("C0", "C1", "C2", "C3", "C4")):
        mu = np.asarray(mu, complex)
        if mu.size:
            ax.plot(mu.real, mu.imag, "o", color=colour, ms=5, label=label)
    ax.set_aspect("equal")
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title("along motion: cycle multipliers (unit circle)", fontsize=9)
    ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return fig


def _heatmap_fig(spec, title):
    names = [b for b in BLOCK_ORDER if b in spec.block_names]
    cols = [spec.block_names.index(b) for b in names]
    data = spec.shares[:, cols]
    fig, ax = plt.subplots(figsize=(6.5, 0.32 * len(spec.reduced) + 1.5))
    im = ax.imshow(data, aspect="auto", cmap="viridis", vmin=0, vmax=1)
    ax.set_xticks(range(len(names)), names)
    ax.set_yticks(range(len(spec.reduced)),
                  [f"{z.real:.3g}{z.imag:+.3g}j" if abs(z.imag) > 1e-9 else f"{z.real:.3g}"
                   for z in spec.reduced], fontsize=7)
    fig.colorbar(im, ax=ax, label="share of eigenvector")
    ax.set_title(title, fontsize=9)
    return fig


def _lambda_fig(histories, T, periodic=None):
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for (label, lam), style in zip(histories.items(), ("-", "--", ":", "-.")):
        lam = np.asarray(lam)
        ax.plot(np.arange(len(lam)) * T, lam[:, 0], style, label=label)
    ax.axhline(0.5, color="k", lw=0.5)
    for label, value in (periodic or {}).items():
        if np.isfinite(value):
            ax.axhline(value, color="C3", ls=(0, (1, 3)), lw=1.2, label=label)
    ax.set_xlabel("simulated time [s] (one cycle = 8 reaches)")
    ax.set_ylabel(r"$\lambda_1$ at the start of each cycle")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8)
    ax.set_title("Responsibility of module 1 (task 1) in context one over repeated cycles",
                 fontsize=9)
    return fig


def _pairs(v):
    return [[float(z.real), float(z.imag)] for z in np.asarray(v, complex)]


def _verdict(rest, gating, gating_frozen, learning):
    """One paragraph from the numbers (see the section docstring for the claim)."""
    parts, holds = [], None
    if rest is not None and rest.get("found"):
        lam = rest["equilibrium"]["lambda"]
        lb = rest["lambda_block"]["stability"]
        parts.append(
            f"At rest every equilibrium with sigma^2 free has lambda = 1/N exactly "
            f"(found {lam[0]:.3f}/{lam[1]:.3f}: sigma_i^2 = |e_i|^2/2 makes every soft-max "
            f"exponent -2), with distinct modules (|v1 - v2| = {rest['v_difference']:.3g}, "
            f"module errors {rest['equilibrium']['module_errors'][0]:.3g} and "
            f"{rest['equilibrium']['module_errors'][1]:.3g} m/s^2 of opposite sign: the "
            f"mirror family), so 'lambda constant only when v1 = v2' is false. Lyapunov's "
            f"indirect method: the equilibrium has {rest['spectrum']['counts']['unstable']} "
            f"unstable eigenvalue(s) (leading "
            f"{complex(*rest['spectrum']['reduced'][0]):.3g}); its lambda direction alone "
            f"is {lb}.")
        for a in rest.get("arm_alone", []):
            top = max(a["eigenvalues"], key=lambda z: z[0])
            parts.append(f"The arm alone at rest under the frozen command with lambda = "
                         f"{a['lambda']} is {'stable' if a['stable'] else 'unstable'} "
                         f"(leading {top[0]:.3g}{top[1]:+.3g}j).")
    if gating is not None and "error" not in gating:
        lam = gating["lambda"]
        part = max(lam) >= PARTITION_LEVEL
        stable = max(gating["moduli"]) < 1
        holds = not (part and stable)
        parts.append(
            f"Along motion in context one with the weights frozen, the periodic reaching "
            f"cycle of the gating has lambda = {lam[0]:.3f}/{lam[1]:.3f} "
            f"({'partitioned' if part else 'not partitioned'}), multipliers "
            f"{', '.join(f'{m:.3g}' for m in gating['moduli'])} "
            f"({'stable' if stable else 'unstable'}): the variance filter (5.6) scales "
            f"each module's error by its own recent error, which drives lambda towards "
            f"1/N whatever the modules are.")
    else:
        holds = None
        parts.append("The periodic reaching cycle of the gating was not found ("
                     f"{(gating or {}).get('error', 'not computed')}).")
    if gating_frozen is not None and "error" not in gating_frozen:
        lam = gating_frozen["lambda"]
        part = max(lam) >= PARTITION_LEVEL
        stable = max(gating_frozen["moduli"]) < 1
        parts.append(
            f"With sigma^2 held at the tasks' values (the thesis's idealisation) the cycle "
            f"has lambda = {lam[0]:.3f}/{lam[1]:.3f}, "
            f"{'partitioned' if part else 'not partitioned'} and "
            f"{'stable' if stable else 'unstable'} (largest |mu| "
            f"{max(gating_frozen['moduli']):.3g}), on time scales short against "
            f"tau_sigma.")
    if learning is not None:
        mu = max(abs(complex(*m)) for m in learning["half"]["multipliers"]) \
            if learning["half"]["multipliers"] else float("nan")
        rng = learning["lambda1_range_second_half"]
        n_cyc = len(learning["from_partitioned"]["lambda"]) - 1
        parts.append(
            f"With learning on (boundary layers off) the leading cycle multiplier at the "
            f".5/.5 state has |mu| = {mu:.4g} (log|mu|/T = "
            f"{np.log(mu) / learning['half']['period']:.3g} /s, weight directions), so the "
            f"slow state is locally expanding there, not at a periodic point; over "
            f"{n_cyc} cycles from lambda = {PARTITIONED} lambda_1 ranges over "
            f"[{rng['from_partitioned'][0]:.2f}, {rng['from_partitioned'][1]:.2f}] in the "
            f"second half (from .5/.5: [{rng['from_half'][0]:.2f}, "
            f"{rng['from_half'][1]:.2f}]; the controller as trained, boundary layers on: "
            f"[{rng['from_partitioned_boundary_layers_on'][0]:.2f}, "
            f"{rng['from_partitioned_boundary_layers_on'][1]:.2f}]).")
    head = {True: "Thesis's conclusion (no stable partitioned state) HOLDS for the full "
                  "controller with the variances free, but not its reason: ",
            False: "Thesis's conclusion does NOT hold for the full controller: ",
            None: "Thesis's conclusion UNDETERMINED (the periodic cycle was not found): "}[holds]
    return head + " ".join(parts), holds


@section("full_controller", title="The full controller by machine: equilibria, spectra, "
         "averaged dynamics and Floquet multipliers (chapter 8 extended)", order=60,
         after=("task1", "task2", "task3"))
def full_controller(ctx):
    """Chapter 8's Lyapunov analysis on the full two-module controller (module docstring).

    Parameters
    ----------
    ctx : symmotor.reproduce.report.Context
        Run context (rows, notes, figures); ``ctx.quick`` shrinks nets and budgets.
    """
    t0 = time.time()
    bud = _budget(ctx)
    pair = _pair(ctx)
    t_train = time.time() - t0
    fd_nodes, id_nodes = pair.modules[0].fd.grid.n_nodes, pair.modules[0].id.grid.n_nodes

    # ---- at rest --------------------------------------------------------------------
    rest, spec, (pb, X) = _at_rest(pair, 0.0, bud["arnoldi_rest"]) if _finite(pair) else \
        ({"found": False, "error": "non-finite trained weights"}, None, (None, None))
    layout = StateLayout.of(pair)
    nc = restspectrum.neutral_count(layout)
    blocks = {name: {"size": s.stop - s.start} for name, s in layout.blocks.items()
              if s.stop > s.start}
    for name in blocks:
        if name in nc:
            blocks[name]["neutral_analytic"] = nc[name]
    blocks["w1"]["neutral_analytic_note"] = (f"w1 and w2 jointly: {nc['w']} = 2 N n_id - 2 "
                                             "(only sum_j lambda_j W_j g_id is seen)")
    if spec is not None:
        rest["lambda_block"] = _lambda_block(spec)
        eigen = {"n_stable": spec.counts["stable"],
                 "n_neutral": spec.counts["neutral"], "n_unstable": spec.counts["unstable"],
                 "leading": spec.leading(8), "lambda_block": rest["lambda_block"],
                 "reduced": spec.to_dict()["reduced"],
                 "neutral_manifold": {"dimension": spec.counts["neutral"],
                                      "blocks": spec.neutral_blocks},
                 "checks": spec.checks, "method": "low-rank A = J^ D (complete spectrum)"}
        layers = restspectrum.boundary_layer_spectrum(
            atrest.at_rest_problem(atrest.continuous_form(pair, boundary_layers=True)), X)
        rest["boundary_layers_on"] = layers
    else:
        eigen = {"n_stable": None, "n_neutral": None, "n_unstable": None, "leading": [],
                 "lambda_block": None, "error": rest.get("error")}
    extra = {}
    if spec is not None:
        if not ctx.quick:
            extra["task4_pair_b_c20"], _, _ = _at_rest(pair, 20.0, 0)
        rest["arm_alone"] = [restspectrum.arm_block_spectrum(pair, lam)
                             for lam in ([1.0, 0.0], [0.0, 1.0], [0.5, 0.5])]
    try:
        c3 = _task3(ctx)
        extra["task3_modules"] = _at_rest(c3, 0.0, 0)[0] if _finite(c3) else \
            {"found": False, "error": "non-finite task-3 weights"}
    except (FloatingPointError, RuntimeError) as exc:
        extra["task3_modules"] = {"found": False, "error": str(exc)}
    t_rest = time.time() - t0 - t_train

    # ---- along motion ----------------------------------------------------------------
    along, gating, gating_frozen, learning = {"size": {"fd_nodes": fd_nodes,
                                                       "id_nodes": id_nodes}}, None, None, None
    if _finite(pair):
        cont = atrest.continuous_form(pair)
        frozen_map = cyclemap.CycleMap(cont, field={"b_c": 0.0}, learn=False, gate=True,
                                       log=ctx.log)
        y0 = frozen_map.pack()
        try:
            pc = cyclemap.periodic_cycle(frozen_map,
                                         frozen_map.with_state(y0, lam=[0.5, 0.5]),
                                         warm=bud["warm"], max_iter=bud["newton"],
                                         tol=bud["newton_tol"])
            gating = pc.to_dict(frozen_map)
        except st.EquilibriumError as exc:
            gating = {"error": str(exc), "lambda": [np.nan, np.nan], "moduli": [np.nan]}
        fz = atrest.continuous_form(pair, freeze_sigma2=True)
        fz_map = cyclemap.CycleMap(fz, field={"b_c": 0.0}, learn=False, gate=True,
                                   log=ctx.log)
        try:
            pcf = cyclemap.periodic_cycle(fz_map, fz_map.with_state(y0, lam=[0.5, 0.5]),
                                          blocks=("lambda",), warm=bud["warm"],
                                          max_iter=bud["newton"], tol=bud["newton_tol"])
            gating_frozen = pcf.to_dict(fz_map)
        except st.EquilibriumError as exc:
            gating_frozen = {"error": str(exc), "lambda": [np.nan, np.nan],
                             "moduli": [np.nan]}
        cmap = cyclemap.CycleMap(cont, field={"b_c": 0.0}, learn=True, gate=True,
                                 log=ctx.log)
        half = cmap.with_state(y0, lam=[0.5, 0.5])
        part = cmap.with_state(y0, lam=PARTITIONED)
        sp_half = cyclemap.cycle_spectrum(cmap, half, k=bud["k"], ncv=bud["ncv"],
                                          maxiter=bud["maxiter"], tol=bud["tol"])
        sp_part = cyclemap.cycle_spectrum(cmap, part, k=bud["k"], ncv=bud["ncv"],
                                          maxiter=bud["maxiter"], tol=bud["tol"])
        _, h_half = cyclemap.iterate_cycles(cmap, half, bud["cycles"])
        _, h_part = cyclemap.iterate_cycles(cmap, part, bud["cycles"])
        # The controller as trained (boundary layers on): no derivatives needed here.
        layered = cyclemap.CycleMap(atrest.continuous_form(pair, boundary_layers=True),
                                    field={"b_c": 0.0})
        _, h_lay = cyclemap.iterate_cycles(layered, part, bud["cycles"])
        hist = lambda h: {k: np.asarray(v).tolist() for k, v in h.items()}  # noqa: E731
        learning = {"half": sp_half.to_dict(), "partitioned": sp_part.to_dict(),
                    "from_half": hist(h_half), "from_partitioned": hist(h_part),
                    "from_partitioned_boundary_layers_on": hist(h_lay),
                    "lambda1_range_second_half": {
                        name: [float(np.min(h["lambda"][len(h["lambda"]) // 2:, 0])),
                               float(np.max(h["lambda"][len(h["lambda"]) // 2:, 0]))]
                        for name, h in (("from_half", h_half),
                                        ("from_partitioned", h_part),
                                        ("from_partitioned_boundary_layers_on", h_lay))}}
        along.update({
            "averaged_eigenvalues": _pairs(sp_half.averaged),
            "averaged_eigenvalues_partitioned": _pairs(sp_part.averaged),
            "cycle_multipliers_half": _pairs(sp_half.multipliers),
            "cycle_multipliers_partitioned": _pairs(sp_part.multipliers),
            "floquet_multipliers": gating.get("multipliers", []),
            "floquet_note": ("periodic reaching cycle of the gating (weights frozen, 8 "
                             "reaches, context one): multipliers of (lambda, sigma^2); the "
                             "arm is reset every reach (4 multipliers 0), the frozen "
                             "weights give multipliers exactly 1"),
            "periodic_cycle": gating, "periodic_cycle_sigma2_frozen": gating_frozen,
            "learning": learning, "period_s": cmap.period,
            "products": cmap.products + frozen_map.products + fz_map.products,
            "boundary_layers": "off (continuous form, as at rest)"})
        ctx.savefig(_lambda_fig({"learning on, from .5/.5": h_half["lambda"],
                                 f"learning on, from {PARTITIONED}": h_part["lambda"],
                                 f"learning on, boundary layers on, from {PARTITIONED}":
                                     h_lay["lambda"],
                                 "weights frozen (to the periodic cycle)":
                                     pc.history["lambda"] if gating and "error" not in gating
                                     else np.zeros((1, 2))}, cmap.period,
                                {"periodic gating cycle, weights frozen":
                                     float(gating["lambda"][0]),
                                 "the same with sigma^2 frozen":
                                     float(gating_frozen["lambda"][0])}),
                    "full_controller_lambda_cycles",
                    "Responsibility of module 1 in context one over repeated cycles of the "
                    "8 reaches: learning on from two starts, and with the weights frozen.")
    else:
        along.update({"averaged_eigenvalues": [], "floquet_multipliers": [],
                      "error": "non-finite trained weights"})
    t_motion = time.time() - t0 - t_train - t_rest

    verdict, holds = _verdict(rest if spec is not None else None, gating, gating_frozen,
                              learning)

    # ---- report ----------------------------------------------------------------------
    n = layout.size
    ctx.row("full controller state dimension (2 modules)", "19,308 (thesis size)", n)
    if spec is not None:
        ctx.row("at rest: stable / neutral / unstable eigenvalues", "not computed",
                f"{spec.counts['stable']} / {spec.counts['neutral']} / "
                f"{spec.counts['unstable']}")
        ctx.row("at rest: structurally neutral directions (analytic n - m)", "-",
                f"{nc['total']} (+{spec.neutral_blocks['reduced']} in S)")
        ctx.row("at rest: lambda at the equilibrium (sigma^2 free)", ".5 / .5 (8.20)",
                " / ".join(f"{v:.4f}" for v in rest["equilibrium"]["lambda"]))
        ctx.row("at rest: lambda direction", "stable (C.37)", rest["lambda_block"]["stability"])
        ctx.row("at rest: leading eigenvalue", "-", f"{spec.reduced[0]:.4g}")
        ck = spec.checks
        if "arnoldi" in ck:
            ctx.row(f"at rest: Arnoldi cross-check, {len(ck['arnoldi'])} leading eigenvalues "
                    "against the complete spectrum (largest relative distance)", "-",
                    ("-" if ck["arnoldi_vs_reduced"] is None
                     else f"{ck['arnoldi_vs_reduced']:.2g}")
                    + ("" if ck["arnoldi_converged"] else " [Arnoldi not converged]"))
        for a in rest["arm_alone"]:
            top = max(a["eigenvalues"], key=lambda z: z[0])
            ctx.row(f"arm alone at rest, learning frozen, lambda = {a['lambda']}: leading "
                    "eigenvalue", "-", f"{top[0]:.4g}{top[1]:+.4g}j")
    if gating is not None:
        ctx.row("periodic cycle, weights frozen: lambda (context one)", "-> .5 / .5",
                " / ".join(f"{v:.4f}" for v in gating["lambda"]))
        ctx.row("periodic cycle, weights frozen: Floquet multipliers |mu|", "-",
                ", ".join(f"{m:.4g}" for m in gating["moduli"]))
    if gating_frozen is not None:
        ctx.row("periodic cycle, sigma^2 frozen: lambda (context one)", "-",
                " / ".join(f"{v:.4f}" for v in gating_frozen["lambda"]))
    if learning is not None:
        for key, where in (("half", ".5/.5"), ("partitioned", f"lambda = {PARTITIONED}")):
            ctx.row(f"learning on: leading cycle multipliers |mu| at {where}", "-",
                    ", ".join(f"{abs(complex(*m)):.4g}"
                              for m in learning[key]["multipliers"])
                    + learning[key]["arnoldi_note"])
        for name, (lo, hi) in learning["lambda1_range_second_half"].items():
            ctx.row(f"learning on, {name.replace('_', ' ')}: lambda_1 range, second half "
                    f"of {len(learning[name]['lambda']) - 1} cycles", "-", f"{lo:.3f} - {hi:.3f}")
    ctx.row("thesis claim 'no stable partitioned state'", "holds",
            {True: "holds", False: "does not hold", None: "undetermined"}[holds])
    if spec is not None:
        mus = {"gating, weights frozen": [complex(*m) for m in gating["multipliers"]]
               if gating and "error" not in gating else []}
        if learning is not None:
            mus["learning on, .5/.5"] = [complex(*m) for m in learning["half"]["multipliers"]]
            mus[f"learning on, {PARTITIONED}"] = [complex(*m) for m in
                                                  learning["partitioned"]["multipliers"]]
        ctx.savefig(_spectrum_fig(spec, mus, f"Full controller, {n} states "
                                  f"({fd_nodes}-node forward, {id_nodes}-node inverse nets)"),
                    "full_controller_spectrum",
                    "Left: complete at-rest spectrum (continuous form) beyond the structural "
                    "zeros. Right: leading multipliers of the cycle of 8 reaches.")
        ctx.savefig(_heatmap_fig(spec, "At-rest eigenvectors: share per state block"),
                    "full_controller_blocks",
                    "Block attribution of the at-rest eigenvectors: share of each unit "
                    "eigenvector in each block, in raw state coordinates (the structural "
                    "zeros live in the weight blocks, see the counts).")
    ctx.note(
        f"Size analysed: {n} states ({fd_nodes}-node forward and {id_nodes}-node inverse "
        f"nets, two modules){' (quick mode: reduced nets)' if ctx.quick else ''}, every "
        "part at this size. Continuous form: boundary layers off (tol = ramp = 0, the "
        "constant-step rules (8.4), (8.7)); with them on, every learning row vanishes "
        "inside its layer, so at rest all weight directions are exactly neutral (checked: "
        "`boundary_layers_on`). At rest the complete spectrum comes from the low-rank "
        "factorisation A = J^ D through the observation c = [arm, lambda, sigma^2, u, "
        "xdd_hat_1, xdd_hat_2] (m = 14 numbers): m Jacobian-vector products and an m x m "
        "eigenproblem; the n - m structural zeros are the weight directions orthogonal to "
        "the activation vectors. Along motion the cycle map is the controller's compiled "
        "move over the 8 reaches (each from rest at the centre); its Jacobian products are "
        "central differences (checked against forward-mode AD in the tests).")
    ctx.note(verdict)
    wall = time.time() - t0
    return {"state_dim": int(n), "size": {"fd_nodes": fd_nodes, "id_nodes": id_nodes,
                                          "quick": bool(ctx.quick)},
            "blocks": blocks, "eigen": eigen, "at_rest": {"task4_pair": rest, **extra},
            "along_motion": along, "verdict": verdict, "thesis_claim_holds": holds,
            "timing_s": {"training_or_loading": t_train, "at_rest": t_rest,
                         "along_motion": t_motion},
            "wall_s": wall}
