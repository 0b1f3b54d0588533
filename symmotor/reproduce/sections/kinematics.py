"""Section ``kinematics``: the forward and inverse kinematic nets of section 7.3 (Fig. 7-1,
7-2), trained online as the thesis did, with the presentation-order, distal-outcome and
initialisation readings of :mod:`symmotor.networks.kinematics` run side by side."""
from __future__ import annotations

import math
import time
from dataclasses import asdict, replace

import numpy as np

from symmotor.model.arm import Arm
from symmotor.networks.kinematics import (KinematicParams, fk_errors, ik_errors, init_ik, new_fk_net,
                          new_ik_net, quick_params, rms_mm, save_models, train_both,
                          train_fk, train_ik, validation_mesh, workspace_mesh)
from symmotor.util.parallel import thread_map
from symmotor.util.plotting import plt
from symmotor.reproduce.report import section

THESIS = {"fk_rms_mm": {"x": 1.5, "y": 0.4}, "ik_rms_mm": {"x": 1.8, "y": 1.7},
          "ik_rms_rad": {"theta1": 5.6e-3, "theta2": 2.7e-4}, "passes": 300}


def _nice_scale(target):
    """Largest of 1, 2, 5 x 10^k not above ``target`` (at least 1)."""
    if not math.isfinite(target) or target <= 1:
        return 1
    k = math.floor(math.log10(target))
    return max(m * 10 ** k for m in (1, 2, 5) if m * 10 ** k <= target)


def error_vector_figure(points, estimates, title, workspace, spacing):
    """Error vectors from desired ``points`` to ``estimates``, scaled up visibly.

    Parameters
    ----------
    points : ndarray
        Desired hand positions (N, 2) [m], where the arrows originate.
    estimates : ndarray
        Estimated hand positions (N, 2) [m], where the (unscaled) arrows terminate.
    title : str
        Figure title; the scale factor is appended.
    workspace : tuple
        ``(lower, upper)`` corners of the workspace [m], drawn as a box.
    spacing : float
        Distance between neighbouring arrows [m]; the scale (1, 2 or 5 x 10^k) makes
        the 75th-percentile arrow at most 0.6 of it, so the few large edge errors draw
        longer.

    Returns
    -------
    fig : matplotlib.figure.Figure
    scale : int
        Factor by which the arrows are lengthened.
    """
    d = estimates - points
    p75 = float(np.percentile(np.linalg.norm(d, axis=1), 75)) if len(d) else 0.0
    scale = _nice_scale(0.6 * spacing / p75) if p75 > 0 else 1
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    (x0, y0), (x1, y1) = workspace
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], "k:", lw=0.8)
    ax.quiver(points[:, 0], points[:, 1], d[:, 0], d[:, 1], angles="xy",
              scale_units="xy", scale=1.0 / scale, width=0.003, color="tab:blue")
    ax.plot(points[:, 0], points[:, 1], "k.", ms=1.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{title}\n(error vectors x{scale})", fontsize=10)
    return fig, scale


def _curves_figure(curves, title):
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for label, h in curves.items():
        h = np.asarray(h)
        if len(h):
            ax.semilogy(np.arange(1, len(h) + 1), np.linalg.norm(h, axis=1) / np.sqrt(2),
                        label=label)
    ax.set_xlabel("pass")
    ax.set_ylabel("training RMS error [mm] (mean over x, y)")
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=10)
    return fig


def _pair(d):
    return f"{d['x']:.3g} / {d['y']:.3g}"


def _rad_rms(ik, V, arm):
    err = ik.predict(V) - arm.ik(V)
    r = np.sqrt(np.mean(err ** 2, axis=0))
    return {"theta1": float(r[0]), "theta2": float(r[1])}


def _within(ours, thesis, factor=1.5):
    return {k: bool(thesis[k] / factor <= ours[k] <= factor * thesis[k]) for k in thesis}


@section("kinematics", title="Kinematic models (section 7.3, Fig. 7-1, 7-2)", order=20)
def kinematics(ctx):
    """Train and validate the kinematic nets; rows, notes and Fig. 7-1, 7-2.

    Parameters
    ----------
    ctx : symmotor.reproduce.report.Context
        Run context; ``ctx.quick`` shrinks to :func:`symmotor.networks.kinematics.quick_params`.

    Returns
    -------
    dict
        ``fk_rms_mm``, ``ik_rms_mm`` ({"x", "y"}), ``passes``, ``both_untrained``,
        variants, timings, ``wall_s`` and ``sim_s`` (0: no simulation here).
    """
    t_start = time.time()
    kp = KinematicParams(seed=ctx.seed)
    if ctx.quick:
        kp = quick_params(kp)
    arm = Arm()
    V = validation_mesh(kp)
    X = workspace_mesh(kp)
    timing = {}
    out = {"passes": kp.passes, "ik_passes": kp.ik_passes, "params": asdict(kp),
           "n_train": len(X), "n_validation": len(V), "sim_s": 0.0, "thesis": THESIS}

    def rng(tag):
        return np.random.default_rng([kp.seed, tag])

    # Independent trainings run side by side (symmotor.util.parallel.thread_map: each
    # pass is one compiled call, so they share the cores; every number is what it is
    # alone). First the forward net in each presentation order (7.3.1) ...
    orders = [kp.order] + [o for o in ("shuffle", "mesh_x", "mesh_y") if o != kp.order]

    def forward(i_order):
        i, order = i_order
        net, t0 = new_fk_net(kp), time.time()
        hist = train_fk(net, kp, order=order, rng=rng(10 + i), progress=ctx.progress)
        timing[f"fk_{order}"] = time.time() - t0
        return net, hist
    trained = thread_map(forward, enumerate(orders))
    fks = {o: t[0] for o, t in zip(orders, trained)}
    fk_hist = {o: t[1] for o, t in zip(orders, trained)}
    fk = fks[kp.order]
    out["fk_rms_mm_by_order"] = {o: rms_mm(fk_errors(n, V)) for o, n in fks.items()}
    out["fk_rms_mm"] = out["fk_rms_mm_by_order"][kp.order]
    out["fk_order"] = kp.order
    out["fk_train_rms_mm_last_pass"] = {o: h[-1].tolist() if len(h) else None
                                        for o, h in fk_hist.items()}
    out["fk_domain"] = fk.stats.to_dict()

    # ... then, side by side: the inverse net by the distal teacher through the trained
    # forward net (7.3.2), the two other readings of it, and both nets untrained.
    def inverse(_):
        net = init_ik(new_ik_net(kp), kp)
        initial, t0 = rms_mm(ik_errors(net, V)), time.time()
        hist = train_ik(net, fk, kp, rng=rng(20), progress=ctx.progress)
        timing["ik"] = time.time() - t0
        return net, initial, hist

    def variant(name_opts):
        name, opts = name_opts
        kv = replace(kp, **opts)
        net = init_ik(new_ik_net(kv), kv)
        fk_copy = new_fk_net(kv)
        fk_copy.W = fk.W.copy()
        t0 = time.time()
        try:
            h = train_ik(net, fk_copy, kv, rng=rng(20), progress=ctx.progress)
            res = {"ik_rms_mm": rms_mm(ik_errors(net, V)),
                   "ik_rms_rad": _rad_rms(net, V, arm),
                   "train_rms_mm_last_pass": h["rms_mm"][-1].tolist()
                   if len(h["rms_mm"]) else None,
                   "outside_fk_fraction_max": float(h["outside_fk"].max(initial=0)),
                   "min_elbow_rad": float(np.nanmin(h["min_elbow"]))
                   if len(h["min_elbow"]) else None}
        except ValueError as exc:
            res = {"error": str(exc)}
        timing[f"ik_{name}"] = time.time() - t0
        return res

    def untrained(name_fs):
        name, fs = name_fs
        kv = replace(kp, joint_fk_samples=fs)
        f2, i2 = new_fk_net(kv), init_ik(new_ik_net(kv), kv)
        t0 = time.time()
        try:
            h = train_both(f2, i2, kv, rng=rng(30), progress=ctx.progress)
            res = {"fk_rms_mm": rms_mm(fk_errors(f2, V)),
                   "ik_rms_mm": rms_mm(ik_errors(i2, V)),
                   "outside_fk_fraction_max": float(h["outside_fk"].max(initial=0)),
                   "min_elbow_rad": float(np.nanmin(h["min_elbow"]))
                   if len(h["min_elbow"]) else None}
        except ValueError as exc:
            res, h = {"error": str(exc)}, None
        timing[f"both_{name}"] = time.time() - t0
        return res, h

    variant_opts = (("outcome_model", {"outcome": "model"}), ("init_zero", {"ik_init": "zero"}))
    joint = (("mesh", "mesh"), ("actions", "actions"))
    jobs = [(inverse, None)] + [(variant, v) for v in variant_opts] + \
        [(untrained, j) for j in joint]
    done = thread_map(lambda job: job[0](job[1]), jobs)
    ik, out["ik_rms_mm_initial"], ik_hist = done[0]
    out["ik_rms_mm"] = rms_mm(ik_errors(ik, V))
    out["ik_rms_rad"] = _rad_rms(ik, V, arm)
    out["ik_outside_fk_fraction"] = float(ik_hist["outside_fk"].max(initial=0.0))
    out["ik_setup"] = {"outcome": kp.outcome, "ik_init": kp.ik_init, "order": kp.order,
                       "alpha_ik": kp.alpha_ik}
    variants = {name: res for (name, _), res in zip(variant_opts, done[1:3])}
    both = {name: res for (name, _), (res, _) in zip(joint, done[3:])}
    both_hist = done[3][1]
    timing = {k: timing[k] for k in [f"fk_{o}" for o in orders] + ["ik"]
              + [f"ik_{n}" for n, _ in variant_opts] + [f"both_{n}" for n, _ in joint]}
    out["both_untrained"] = {**both[kp.joint_fk_samples],
                             "fk_samples": kp.joint_fk_samples}
    out["both_untrained_by_fk_samples"] = both
    out["variants"] = variants

    # -- capacity references (not the thesis's method): batch least squares ----------
    Q = arm.ik(X)
    out["lstsq_reference"] = {
        "fk_rms_mm": rms_mm(fk_errors(new_fk_net(kp).fit_lstsq(Q, X), V)),
        "ik_joint_fit_rms_mm": rms_mm(ik_errors(new_ik_net(kp).fit_lstsq(X, Q), V))}

    out["within_1_5x"] = {"fk": _within(out["fk_rms_mm"], THESIS["fk_rms_mm"]),
                          "ik": _within(out["ik_rms_mm"], THESIS["ik_rms_mm"])}
    paths = save_models(ctx.out / "models", fk, ik, kp, fk_rms_mm=out["fk_rms_mm"],
                        ik_rms_mm=out["ik_rms_mm"])
    out["models"] = [p.relative_to(ctx.out).as_posix() for p in paths]

    # -- rows -------------------------------------------------------------------------
    passes = f"{kp.passes} passes"
    ctx.row(f"FK net 49 nodes, RMS x / y [mm], {passes}, {kp.order} order (default)",
            _pair(THESIS["fk_rms_mm"]), _pair(out["fk_rms_mm"]))
    for o in orders[1:]:
        ctx.row(f"FK net, RMS x / y [mm], {o} order", _pair(THESIS["fk_rms_mm"]),
                _pair(out["fk_rms_mm_by_order"][o]))
    ctx.row(f"IK net 49 nodes (distal teacher), RMS endpoint x / y [mm], "
            f"{kp.ik_passes} passes", _pair(THESIS["ik_rms_mm"]), _pair(out["ik_rms_mm"]))
    ctx.row("IK net, RMS joint angle theta1 / theta2 [rad]", "5.6e-3 / 2.7e-4",
            f"{out['ik_rms_rad']['theta1']:.2g} / {out['ik_rms_rad']['theta2']:.2g}")
    for name, label in (("outcome_model", "IK, distal error through the FK net's estimate"),
                        ("init_zero", "IK from zero weights")):
        v = variants[name]
        ctx.row(f"{label}, RMS endpoint x / y [mm]", _pair(THESIS["ik_rms_mm"]),
                _pair(v["ik_rms_mm"]) if "ik_rms_mm" in v else v["error"][:60])
    for name, b in both.items():
        txt = (f"FK {_pair(b['fk_rms_mm'])}; IK {_pair(b['ik_rms_mm'])}"
               if "fk_rms_mm" in b else b["error"][:60])
        ctx.row(f"both nets untrained (FK samples: {name}), RMS x / y [mm]",
                "about as trained-first", txt)

    # -- figures ----------------------------------------------------------------------
    spacing = 0.02 if not ctx.quick else 0.04
    P = workspace_mesh(kp, spacing=spacing)
    box = (kp.workspace_lower, kp.workspace_upper)
    fig, s1 = error_vector_figure(P, fk.predict(arm.ik(P)),
                                  f"Fig. 7-1: forward kinematic net ({kp.order} order), "
                                  f"RMS {_pair(out['fk_rms_mm'])} mm", box, spacing)
    ctx.savefig(fig, "fig7-1_fk_error_vectors",
                f"Fig. 7-1: forward-net error vectors, from the desired point to the "
                f"estimate phi_fk(IK(x)), lengthened x{s1}.")
    fig, s2 = error_vector_figure(P, arm.fk(ik.predict(P)),
                                  f"Fig. 7-2: inverse kinematic net (distal teacher), "
                                  f"RMS {_pair(out['ik_rms_mm'])} mm", box, spacing)
    ctx.savefig(fig, "fig7-2_ik_error_vectors",
                f"Fig. 7-2: inverse-net error vectors, from the desired point x_d to "
                f"L(psi_ik(x_d)) with the exact (4.1), lengthened x{s2}.")
    curves = {f"FK, {o}": h for o, h in fk_hist.items()}
    curves["IK (distal), after FK"] = ik_hist["rms_mm"]
    if both.get("mesh", {}).get("fk_rms_mm"):
        curves["IK, both untrained"] = both_hist["ik_rms_mm"]
    ctx.savefig(_curves_figure(curves, "Kinematic nets: training error per pass"),
                "fig7-1b_kinematic_learning_curves",
                "Training RMS error per pass (errors before each update).")
    out["figure_scales"] = {"fig7-1": s1, "fig7-2": s2}
    out["timing_s"] = timing

    # -- notes ------------------------------------------------------------------------
    fo = out["fk_rms_mm_by_order"]
    ctx.note(
        f"Training: {len(X)} points of the {1e3 * kp.mesh:g} mm workspace mesh per pass, "
        f"online (3.6) with alpha_fk = {kp.alpha_fk:g}, all forward weights zero at the "
        f"start; the inverse net by the distal teacher (3.9) with alpha_ik = "
        f"{kp.alpha_ik:g} (the thesis gives no value; alpha_fk's is used). The distal "
        "gradient (d psi/dW)^T (d phi_fk/d theta)^T e is formed by reverse-mode AD of the "
        "composed CasADi expression and each pass is one compiled loop over the samples. "
        f"Validation: the {len(V)} centres of the mesh's cells, never trained on; "
        "RMS per axis of x - phi_fk(IK(x)) and of x_d - L(psi_ik(x_d)) with the exact "
        "forward kinematics (4.1).")
    ctx.note(
        "Presentation order (the thesis does not say which raster it used): after "
        f"{kp.passes} passes the forward net's RMS x / y is {_pair(fo['shuffle'])} mm "
        f"shuffled, {_pair(fo['mesh_x'])} mm in rows (x fastest) and "
        f"{_pair(fo['mesh_y'])} mm in columns (y fastest), against the thesis's 1.5 / 0.4; "
        f"a batch least-squares fit of the same net gives "
        f"{_pair(out['lstsq_reference']['fk_rms_mm'])} mm. The net is not the limit: "
        "a raster sweep leaves the weights biased toward the last rows or columns "
        ". The default, and the forward net the inverse net learns "
        f"through, is '{kp.order}'; all three are reported.")
    vz, vm = variants["init_zero"], variants["outcome_model"]
    zero_txt = (f"RMS {_pair(vz['ik_rms_mm'])} mm; up to "
                f"{100 * vz['outside_fk_fraction_max']:.0f}% of a pass's joint angles "
                f"outside D_fk, smallest elbow {vz['min_elbow_rad']:.2f} rad"
                if "ik_rms_mm" in vz else vz["error"])
    ctx.note(
        "Initialisation (a deviation from 'all weights zero'): the inverse net starts at "
        "the constant IK(home), home = (0, 0.35) m, as least-squares weights for that "
        f"constant on D_ik (initial endpoint RMS {_pair(out['ik_rms_mm_initial'])} mm). "
        "From zero weights, the thesis's literal start, the teacher first asks the "
        "forward net for a Jacobian at theta = (0, 0), the straight-arm edge of D_fk, "
        f"and runs away: {zero_txt}.")
    model_txt = (f"{_pair(vm['ik_rms_mm'])} mm" if "ik_rms_mm" in vm else vm["error"])
    ctx.note(
        "Distal error: by default x in (3.9)/(7.4) is the arm's actual endpoint "
        "L(theta_hat) ('mapped forward from the inverse model's estimate', 7.3.2), the "
        "forward net supplying only the Jacobian, as (3.9) is written. With the forward "
        "net's own estimate instead, the gradient of 1/2 ||x_d - phi_fk(psi_ik(x_d, W))||^2, "
        f"the inverse net reaches {model_txt}. A least-squares fit of the inverse net to "
        f"the exact IK in joint space gives {_pair(out['lstsq_reference']['ik_joint_fit_rms_mm'])}"
        " mm at the endpoint: the 7 x 7 inverse net itself limits the endpoint error to "
        "about a millimetre or more.")
    bm, ba = both.get("mesh", {}), both.get("actions", {})
    ctx.note(
        "Both nets untrained, learning at once (forward step (3.6) and distal step (3.9) "
        "on every sample, the distal step through the forward weights before their "
        "update; inverse net from IK(home)): with the forward net shown the mesh pairs "
        f"(IK(x_d), x_d): FK {_pair(bm['fk_rms_mm']) if 'fk_rms_mm' in bm else '-'} mm, "
        f"IK {_pair(bm['ik_rms_mm']) if 'ik_rms_mm' in bm else '-'} mm (the thesis: "
        "'little difference'); with the forward net shown only the inverse net's own "
        f"actions (theta_hat, L(theta_hat)): FK "
        f"{_pair(ba['fk_rms_mm']) if 'fk_rms_mm' in ba else '-'} mm, IK "
        f"{_pair(ba['ik_rms_mm']) if 'ik_rms_mm' in ba else '-'} mm"
        + (f", smallest elbow {ba['min_elbow_rad']:.2f} rad" if 'min_elbow_rad' in ba
           else "") + ".")
    wall = time.time() - t_start
    out["wall_s"] = wall
    ctx.note(
        f"Models saved as {', '.join(out['models'])} (RBFNet.save; "
        "symmotor.networks.kinematics.load_or_train reloads them when the parameters match). "
        f"Wall time of this section {wall:.0f} s: " + ", ".join(
            f"{k} {v:.1f} s" for k, v in timing.items()) + ".")
    return out
