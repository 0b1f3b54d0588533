"""Section ``bifurcation``: how the controller's rest point, its gating regimes and its
learning loop change with their parameters (pseudo-arclength continuation with
:mod:`symmotor.analysis.continuation`; beyond the thesis).

Three maps, at the thesis's size (two modules, 4096-node forward and 729-node inverse
nets; quick mode: 729-node forward nets and fewer points):

1. Home posture, learning frozen. The arm rows of (8.1) under the frozen blended command
   (5.8), ``u = psi_k(x_d) + sum_i lambda_i W_i g_id(x, xdot, x_d)``, with ``x_d`` = home,
   written from the controller's own :meth:`~symmotor.control.controller.Controller.arm_rhs`
   with the responsibilities ``lambda = (1 - s, s)`` a CasADi symbol: the rest point
   continued in ``s`` from the task-1 module alone (s = 0) to the task-2 module alone
   (s = 1), and in the curl gain ``b_c`` from 0 to 60 N s/m with each module alone. Hopf
   points and their frequencies are located; one is confirmed by integrating the
   nonlinear arm on both sides (an oscillation that decays, one that grows).
2. Responsibility versus field strength. With the weights frozen at the trained
   ``task3_stable`` modules, the map of the gating state over one cycle of the 8
   centre-out reaches (the controller's compiled 5 ms steps, (5.4)-(5.6)) is a function of
   the state and of ``b_c``; its fixed points (the periodic gating regimes) are continued
   in ``b_c`` from both ends of [0, 60] N s/m, for consolidation (:data:`MAP_STRATEGIES`)
   and the thesis's soft-max: which module is responsible at each field strength, folds,
   hysteresis, and a direct simulation of a slow ramp of the field up and down.
3. The learning loop. The 5 ms feedback-error loop (7.7) around the linearised arm at
   home (:func:`symmotor.analysis.armlinear.feedback_error_step_limit`) as a map of
   ``(arm state, command)`` with parameters ``(alpha_id, b_c)``: its stability boundary is
   located in ``alpha_id`` and continued in ``b_c`` as a two-parameter curve, checked
   against the bisection of the spectral radius.

The modules come from the task sections' checkpoints (trained or loaded by their helpers).
"""
from __future__ import annotations

import threading
import time

import casadi as ca
import numpy as np

from symmotor.analysis import atrest
from symmotor.analysis.armlinear import feedback_error_step_limit
from symmotor.analysis.cyclemap import GatingTangent
from symmotor.analysis.continuation import (SpecialPoint, continue_equilibria,
                                            continue_fixed_points, continue_special_point,
                                            numeric_function)
from symmotor.control.protocol import Block
from symmotor.control.training import train
from symmotor.model.arm import Arm
from symmotor.model.params import TargetParams
from symmotor.model.simulate import make_integrator
from symmotor.model.trajectory import targets as centre_out_targets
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
#: Neimark-Sacker points with a smaller angle [rad] are a multiplier pair at 1 (map 2).
THETA_MIN = 1e-2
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


# --------------------------------------------------------------------------- map 1
def rest_function(ctrl, lam=None, field=None, home=None):
    """The arm at rest under the frozen blended command (5.8) as ``F(x, p)``.

    ``x`` is the arm state ``(theta, theta_dot)`` and ``F`` the arm rows of (8.1) from the
    controller's :meth:`~symmotor.control.controller.Controller.arm_rhs` with the inverse
    models' weights held, ``x_d`` = home. With ``lam=None`` (two modules) the parameter
    is ``s`` in ``lambda = (1 - s, s)``, in the field ``field``; otherwise ``lambda`` is
    fixed and the parameter is the curl gain in units of :data:`B_UNIT`,
    ``b_c = B_UNIT p``.

    Parameters
    ----------
    ctrl : Controller
        Supplies the equations and the weights.
    lam : array-like, optional
        Fixed responsibilities (the parameter is then ``b_c``).
    field : dict, optional
        Field parameter values (other than the continued one).
    home : array-like, optional
        Home hand position [m] (the target centre).

    Returns
    -------
    casadi.Function
        ``(x, p) -> xdot``.
    """
    home = np.asarray(TargetParams().center if home is None else home, float)
    x, p = ca.MX.sym("x", 4), ca.MX.sym("p")
    names = list(ctrl.plant.field.names)
    pf = [ca.MX(float(v)) for v in np.asarray(ctrl.plant.values(**(field or {}))).ravel()]
    if lam is None:
        if ctrl.n != 2:
            raise ValueError(f"the blend lambda = (1 - s, s) needs two modules, got {ctrl.n}")
        lam_x = ca.vertcat(1 - p, p)
    else:
        lam_x = ca.DM(np.asarray(lam, float))
        pf[names.index("b_c")] = B_UNIT * p
    Ws = [ca.DM(m.id.W) for m in ctrl.modules]
    Wk = ca.DM(ctrl.ik.W) if ctrl.ik is not None else ca.DM.zeros(0, 0)
    sdot, _ = ctrl.arm_rhs(x, ca.DM(home), Ws, lam_x, Wk, ca.vertcat(*pf),
                           ca.DM(np.r_[home, home]))
    return ca.Function("rest", [x, p], [sdot], ["x", "p"], ["xdot"])


def _rest_start(ctrl, home=None):
    home = np.asarray(TargetParams().center if home is None else home, float)
    return np.r_[Arm(ctrl.arm_params).ik(home), 0.0, 0.0]


def _hand_error_mm(ctrl, X, home=None):
    home = np.asarray(TargetParams().center if home is None else home, float)
    arm = Arm(ctrl.arm_params)
    return np.array([1e3 * np.linalg.norm(np.asarray(arm.fk(x[:2])).ravel() - home)
                     for x in X])


def _hopf_list(branch, scale=1.0, key="s"):
    out = []
    for sp in branch.special:
        if sp.kind != "hopf":
            continue
        i = sp.index
        before = bool(branch.stable[i - 1]) if i > 0 else None
        after = bool(branch.stable[i + 1]) if i + 1 < len(branch.p) else None
        out.append({key: float(scale * sp.p), "frequency_hz": sp.data["frequency_hz"],
                    "frequency_rad_s": sp.data["frequency"],
                    "stable_below": before, "stable_above": after})
    return out


def _branch_summary(branch, scale=1.0, key="s"):
    lead = branch.eigenvalues[:, 0]
    return {key: (scale * branch.p).tolist(), "stable": branch.stable.tolist(),
            "leading_eigenvalue": [[float(z.real), float(z.imag)] for z in lead],
            "stop": branch.stop,
            "special": [{"kind": s.kind, key: float(scale * s.p), **s.data}
                        for s in branch.special]}


def _growth_rate(F, x_eq, p, T, omega, kick=1e-4):
    """Rate [1/s] of the envelope of ``|x(t) - x_eq|`` after a kick, by integrating
    ``xdot = F(x, p)`` (CVODES), fitted over the last two thirds of ``[0, T]``."""
    x = ca.MX.sym("x", 4)
    dt = 1e-3
    times = np.arange(0.0, T + dt / 2, dt)
    integ = make_integrator("confirm", {"x": x, "ode": F(x, p)}, times, method="cvodes")
    x0 = np.asarray(x_eq, float) + kick * np.array([1.0, -1.0, 0.0, 0.0])
    traj = np.asarray(integ(x0=x0)["xf"]).T
    dev = np.linalg.norm(traj - x_eq, axis=1)
    period = 2 * np.pi / max(abs(omega), 1e-9)
    w = max(int(round(period / dt)), 1)
    starts = np.arange(0, len(dev) - w, w)
    env = np.array([dev[k:k + w].max() for k in starts])
    tc = times[1:][starts + w // 2]
    keep = tc >= T / 3
    slope = float(np.polyfit(tc[keep], np.log(env[keep]), 1)[0])
    return slope, float(env[keep][0]), float(env[-1])


def _confirm_hopf(F, branch, hopf, T, scale=1.0):
    """Integrate the nonlinear arm just below and just above a Hopf point (the
    neighbouring branch points; ``scale`` converts the parameter for the record)."""
    i = hopf.index
    out = {"at": float(scale * hopf.p)}
    for side, j in (("below", max(i - 1, 0)), ("above", min(i + 1, len(branch.p) - 1))):
        p, x_eq = float(branch.p[j]), branch.x[j]
        lam = branch.eigenvalues[j]
        crit = lam[np.argmin(np.abs(np.abs(lam.imag) - hopf.data["frequency"]))]
        rate, a0, a1 = _growth_rate(F, x_eq, p, T, crit.imag)
        out[side] = {"at": float(scale * p), "predicted_rate": float(crit.real),
                     "measured_rate": rate,
                     "amplitude_start": a0, "amplitude_end": a1,
                     "stable": bool(branch.stable[j]),
                     "oscillation": "decays" if rate < 0 else "grows"}
    out["confirmed"] = bool((out["below"]["measured_rate"] < 0)
                            != (out["above"]["measured_rate"] < 0)
                            and all((out[k]["measured_rate"] < 0) == out[k]["stable"]
                                    for k in ("below", "above")))
    return out


def _home(ctx, pair, bud):
    """Map 1: the rest point in s and in b_c, Hopf points, one confirmed."""
    x0 = _rest_start(pair)
    opts = {"step": bud["home_step"], "max_step": bud["home_max_step"], "max_points": 400}
    F = rest_function(pair)
    branch_s = continue_equilibria(F, x0, 0.0, 1.0, **opts)
    hopf = _hopf_list(branch_s)
    res = {"hopf": hopf, "branch_s": _branch_summary(branch_s),
           "hand_error_mm": _hand_error_mm(pair, branch_s.x).tolist()}
    modules, b_branches = {}, {}
    for i, lam in enumerate(([1.0, 0.0], [0.0, 1.0])):
        Fb = rest_function(pair, lam=lam)
        br = continue_equilibria(Fb, x0, 0.0, B_MAX / B_UNIT, **opts)
        b_branches[i + 1] = br
        modules[f"module{i + 1}"] = {
            "lambda": lam, "hopf": _hopf_list(br, B_UNIT, "b_c"),
            "stable_at_0": bool(br.stable[0]), "stable_at_60": bool(br.stable[-1]),
            "branch": _branch_summary(br, B_UNIT, "b_c")}
    res["b_c"] = modules
    # Confirm the first Hopf point where the rest point changes stability (in s, else in
    # b_c with a module alone): a second pair crossing while another is unstable cannot
    # be told apart by the growth of the oscillation.
    def changing(br):
        return next((sp for sp in br.special if sp.kind == "hopf"
                     and 0 < sp.index < len(br.p) - 1
                     and br.stable[sp.index - 1] != br.stable[sp.index + 1]), None)
    first = changing(branch_s)
    source = ("s", F, branch_s, first, 1.0)
    if first is None:
        for i, br in b_branches.items():
            if changing(br) is not None:
                source = (f"b_c [N s/m], module {i} alone",
                          rest_function(pair, lam=[[1.0, 0.0], [0.0, 1.0]][i - 1]), br,
                          changing(br), B_UNIT)
                break
    if source[3] is not None:
        conf = _confirm_hopf(source[1], source[2], source[3], bud["confirm_t"], source[4])
        conf["parameter"] = source[0]
        res["confirmation"] = conf
        # The arm block of the coupled system at the located point (atrest's own route).
        if source[0] == "s":
            s = float(first.p)
            ab = atrest.arm_block_spectrum(pair, [1 - s, s])
            res["arm_block_at_hopf"] = ab
    return res, branch_s, b_branches


def _style(stable):
    return "-" if stable else "--"


def _legend(ax):
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    if unique:
        ax.legend(unique.values(), unique.keys(), fontsize=7)


def _home_figure(pair, branch_s, b_branches):
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    err = _hand_error_mm(pair, branch_s.x)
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


# --------------------------------------------------------------------------- map 2
def _z_feeds_back(strategy, n, dt):
    """Whether the strategy's own state ``z`` enters the 5 ms update of lambda or sigma^2
    (with learning frozen ``z`` acts nowhere else)."""
    nz = strategy.n_state(n)
    if nz == 0:
        return False
    lam, sig2, sq, z, cue = (ca.SX.sym(k, m) for k, m in
                             (("lam", n), ("sig2", n), ("sq", n), ("z", nz), ("cue", 1)))
    lam2, sig2_2, _ = strategy.step(lam, sig2, sq, z, cue, dt)
    return bool(ca.depends_on(ca.vertcat(lam2, sig2_2), z))


class GatingCycle:
    """The gating state over one cycle of the 8 centre-out reaches with the weights
    frozen, as a map of ``(y, p)`` with ``b_c = B_UNIT p``.

    Each reach starts from rest at the centre and runs the controller's compiled 5 ms
    steps (``Controller.move_function(jit=ctrl.kernel_jit())``) with learning off and
    gating on, so only (5.4)-(5.6) (or the strategy's own update) act. Coordinates: ``y = [log
    (lambda_i / lambda_N) (i < N), log sigma_i^2, z]``, smooth up to the simplex's edges;
    ``z`` is included only if it feeds back on lambda or sigma^2 (the consolidating usage
    integral only gates learning, which is frozen here, and grows without bound: it has no
    fixed point and is carried as a passive record).

    Parameters
    ----------
    ctrl : Controller
        Trained modules (left unchanged) and strategy.
    cue : float
        Context cue of the reaches (cued strategies only).
    """

    def __init__(self, ctrl, cue=0.0):
        tp = TargetParams()
        self.ctrl = ctrl
        self.goals = centre_out_targets(tp)
        self.start = np.asarray(tp.center, float)
        self.s0 = np.r_[Arm(ctrl.arm_params).ik(self.start), 0.0, 0.0]
        self.move = ctrl.move_function(jit=ctrl.kernel_jit())
        self.W = [m.id.W.copy() for m in ctrl.modules]
        self.V = [m.fd.W.copy() for m in ctrl.modules]
        self.Wk = ctrl.ik.W if ctrl.ik is not None else np.zeros((0, 0))
        self.cue = float(cue)
        self.z0 = np.asarray(ctrl.z, float).copy()
        self.active_z = _z_feeds_back(ctrl.strategy, ctrl.n, ctrl.move.dt)
        self.n = 2 * ctrl.n - 1 + (self.z0.size if self.active_z else 0)
        self.cycles = 0
        self._count = threading.Lock()

    def pack(self, lam, sig2, z=None):
        """``y`` of a gating state."""
        lam = np.asarray(lam, float)
        with np.errstate(divide="ignore", invalid="ignore"):  # -> inf: the step is refused
            parts = [np.log(lam[:-1] / lam[-1]), np.log(np.asarray(sig2, float))]
        if self.active_z:
            parts.append(np.asarray(self.z0 if z is None else z, float))
        return np.concatenate(parts)

    def unpack(self, y):
        """``(lam, sig2, z)`` of ``y``."""
        y = np.asarray(y, float)
        N = self.ctrl.n
        a = np.r_[y[:N - 1], 0.0]
        w = np.exp(a - a.max())
        z = y[2 * N - 1:] if self.active_z else self.z0
        return w / w.sum(), np.exp(y[N - 1:2 * N - 1]), z

    def cycle(self, lam, sig2, z, b_c):
        """One cycle of the 8 reaches from ``(lam, sig2, z)`` in the field ``b_c`` (safe to
        call from several threads at once)."""
        with self._count:
            self.cycles += 1
        n = self.ctrl.n
        hy = self.ctrl.hyper({"b_c": float(b_c)}, learn=False, gate=True, cue=self.cue)
        lam, sig2, z = (np.asarray(v, float) for v in (lam, sig2, z))
        for g in self.goals:
            out = self.move(self.s0, *self.W, *self.V, lam, sig2, z,
                            np.r_[self.start, g], self.Wk, hy)
            lam, sig2, z = (np.asarray(o, float).ravel() for o in out[1 + 2 * n:4 + 2 * n])
        if not (np.all(np.isfinite(lam)) and np.all(np.isfinite(sig2))):
            raise FloatingPointError(f"gating state not finite after a cycle at b_c = {b_c}")
        return lam, sig2, z

    def __call__(self, y, p):
        lam, sig2, z = self.cycle(*self.unpack(y), B_UNIT * p)
        return self.pack(lam, sig2, z)

    def function(self):
        """The map as a :class:`casadi.Function` ``(y, p) -> y'`` with forward-difference
        Jacobians (:func:`~symmotor.analysis.continuation.numeric_function`; n + 1 cycles
        per Jacobian, side by side in threads, relative error ~1e-7)."""
        return numeric_function(self, self.n, 1, h=1e-7, central=False, parallel=True,
                                name="gating_cycle")

    def jacobian_ad(self, y, p):
        """``(J_y, J_p)`` of the map at ``(y, p)`` by forward-mode AD through the
        controller's step (:class:`~symmotor.analysis.cyclemap.GatingTangent`, one
        direction per coordinate and one for ``p``): the exact Jacobian that the
        difference one of :meth:`function` approximates."""
        N = self.ctrl.n
        lam, sig2, z = self.unpack(y)
        n, nz = self.n, z.size
        k = n + 1
        if getattr(self, "_tangent", None) is None:
            self._tangent = GatingTangent(self.ctrl, k)
        tan = self._tangent
        Dlam, Dsig, Dz = np.zeros((N, k)), np.zeros((N, k)), np.zeros((nz, k))
        for i in range(N - 1):          # d lambda / d log(lambda_i / lambda_N)
            Dlam[:, i] = lam * ((np.arange(N) == i) - lam[i])
        for i in range(N):              # d sigma^2 / d log sigma_i^2
            Dsig[i, N - 1 + i] = sig2[i]
        if self.active_z:
            Dz[:, 2 * N - 1:n] = np.eye(nz)
        Dh = np.zeros((tan.n_hyper, k))
        Dh[self.ctrl.hyper_names.index("b_c"), n] = B_UNIT
        hy = self.ctrl.hyper({"b_c": float(B_UNIT * p)}, learn=False, gate=True, cue=self.cue)
        for g in self.goals:
            lam, sig2, z, Dlam, Dsig, Dz = tan.reach(self.start, g, lam, sig2, z, Dlam, Dsig,
                                                     Dz, hy, Dh)
        rows = [Dlam[i] / lam[i] - Dlam[N - 1] / lam[N - 1] for i in range(N - 1)]
        rows += [Dsig[i] / sig2[i] for i in range(N)]
        if self.active_z:
            rows += list(Dz)
        J = np.vstack(rows)
        return J[:, :n], J[:, n]

    def settle(self, y, b_c, cycles):
        """``y`` after ``cycles`` iterations of the map at ``b_c``."""
        for _ in range(int(cycles)):
            y = self(y, b_c / B_UNIT)
        return y


def _stable_points(branches, b_grid, n_modules):
    """At each ``b_c`` of the grid, the responsible modules (1-based) of the stable fixed
    points on the branches (linear interpolation within stable runs)."""
    out = []
    for b in b_grid:
        found = set()
        for br in branches:
            pb = B_UNIT * br.p
            lam = np.array([_lam_of(y, n_modules) for y in br.x])
            for k in range(len(pb) - 1):
                if not (br.stable[k] and br.stable[k + 1]):
                    continue
                lo, hi = sorted((pb[k], pb[k + 1]))
                if lo - 1e-9 <= b <= hi + 1e-9:
                    w = 0.0 if hi == lo else (b - pb[k]) / (pb[k + 1] - pb[k])
                    found.add(int(np.argmax((1 - w) * lam[k] + w * lam[k + 1])) + 1)
        out.append(sorted(found))
    return out


def _lam_of(y, n_modules):
    a = np.r_[np.asarray(y)[:n_modules - 1], 0.0]
    w = np.exp(a - a.max())
    return w / w.sum()


def _ramp(ctrl, values, cycles):
    """Direct simulation: blocks of ``cycles`` cycles of the 8 reaches in fixed order at
    each field value in turn, learning off, gating on; lambda at the end of each block."""
    c = ctrl.replace()
    lam = []
    for k, b in enumerate(values):
        block = Block(f"ramp{k}", reaches=8 * int(cycles), field={"b_c": float(b)},
                      order="fixed", learn=False, gate=True)
        train(c, block)
        lam.append(c.lam.tolist())
    return lam


def _responsibility(ctx, name, bud):
    """Map 2 for one strategy: fixed points of the gating cycle map continued in b_c."""
    t0 = time.time()
    ctrl = train_task3(ctx, name)[0]
    gc = GatingCycle(ctrl)
    P = gc.function()
    opts = {"step": bud["gate_step"], "max_step": bud["gate_max_step"],
            "max_points": bud["gate_points"], "tol": 1e-7, "max_newton": 10,
            "locate_tol": 1e-3,  # in arclength: a fold's b_c is quadratic in it
            "imag_tol": 1e-3}    # a pair split off a real pair at a fold is not oscillatory
    values = np.asarray(bud["ramp_values"], float)
    ramp_b = np.r_[values, values[-2::-1]]
    # The slow ramp (direct simulation) is independent of the continuation: side by side.
    (branches, errors), ramp_lam = thread_map(lambda run: run(), (
        lambda: _trace_branches(ctx, name, gc, P, bud, opts),
        lambda: _ramp(ctrl, ramp_b, bud["ramp_cycles"])))
    grid = np.linspace(0.0, B_MAX, bud["grid"])
    regimes = responsibility_regimes(branches, grid, ctrl.n)
    stable_modules, up, down = regimes["stable"], regimes["up"], regimes["down"]
    hysteresis, folds = regimes["hysteresis"], regimes["folds_b_c"]
    # A complex pair on the unit circle at angle ~0 is the real multiplier of a fold
    # meeting the near-neutral variance multiplier there, not a Neimark-Sacker point.
    others = [{"kind": sp.kind, "b_c": float(B_UNIT * sp.p), **sp.data}
              for br in branches for sp in br.special if sp.kind != "fold"
              and not (sp.kind == "neimark_sacker" and abs(sp.data["theta"]) < THETA_MIN)]
    ctx.log(f"[{name}] {len(branches)} branch(es), folds at b_c = {folds}; slow ramp "
            f"({len(ramp_b)} field values x {bud['ramp_cycles']} cycles) done")
    ramp_mod = [int(np.argmax(v)) + 1 for v in ramp_lam]
    n_up = len(values)
    sim_up, sim_down = ramp_mod[:n_up], ramp_mod[n_up - 1:][::-1]
    sim_hyst = bool(any(u != d for u, d in zip(sim_up, sim_down)))
    on_grid = [int(np.argmin(np.abs(grid - b))) for b in values]
    agrees = bool(sim_hyst == hysteresis and all(
        sim_up[k] == up[j] and sim_down[k] == down[j] for k, j in enumerate(on_grid)))
    hold = _hold(gc, branches, regimes, ctrl.n, bud["hold_cycles"])
    res = {
        "folds_b_c": folds, "hysteresis": hysteresis,
        "responsible_module": {"b_c": grid.tolist(), "module": up,
                               "module_ramp_down": down,
                               "stable_modules": stable_modules},
        "other_special_points": others,
        "branches": [{"b_c": (B_UNIT * br.p).tolist(),
                      "lambda": [_lam_of(y, ctrl.n).tolist() for y in br.x],
                      "sigma2": [np.exp(y[ctrl.n - 1:2 * ctrl.n - 1]).tolist() for y in br.x],
                      "stable": br.stable.tolist(),
                      "multipliers_abs": np.abs(br.eigenvalues).tolist(),
                      "stop": br.stop} for br in branches],
        "errors": errors,
        "ramp": {"b_c": ramp_b.tolist(), "lambda_end_of_block": ramp_lam,
                 "module": ramp_mod, "cycles_per_value": bud["ramp_cycles"],
                 "hysteresis": sim_hyst, "agrees_with_continuation": agrees,
                 "switch_up_between": _switch(values, sim_up),
                 "switch_down_between": _switch(values, sim_down)},
        "hold": hold,
        "hold_confirms_folds": bool(hold) and all(h["confirmed"] for h in hold),
        **_lambda_summary(branches, ctrl.n),
        "slowest_multiplier": _slowest(branches),
        "state": {"coordinates": "log-odds of lambda, log sigma^2"
                                 + (", z" if gc.active_z else ""),
                  "z_passive": not gc.active_z, "dimension": gc.n},
        "cycles_run": gc.cycles, "map_evaluations": P.evaluations}
    # After the counts above: the checks' own cycles are not the continuation's.
    res["jacobian_checks"] = checks = _jacobian_checks(gc, P, branches)
    res["reliable"] = bool(checks) and all(c["reliable"] for c in checks)
    res["wall_s"] = time.time() - t0
    return res, branches, (ramp_b, ramp_lam)


#: Largest difference between the multipliers of the difference Jacobian and of the AD
#: one accepted at a checked branch point (the differences' relative error is ~1e-7).
JACOBIAN_TOL = 1e-4


def _jacobian_checks(gc, P, branches):
    """At the first point of every branch, the multipliers of the difference Jacobian
    (what the continuation used) against those of the AD Jacobian
    (:meth:`GatingCycle.jacobian_ad`), and ``dP/dp`` likewise."""
    out = []
    for br in branches:
        t0 = time.time()
        y, p = np.asarray(br.x[0], float), float(br.p[0])
        Jf, Jpf = P.jacobians(y, [p])
        t1 = time.time()
        Ja, Jpa = gc.jacobian_ad(y, p)
        mf, ma = np.linalg.eigvals(Jf), np.linalg.eigvals(Ja)
        diff = float(max(np.min(np.abs(mf - m)) for m in ma))
        dp = float(np.max(np.abs(np.ravel(Jpf) - Jpa)) / max(1.0, np.max(np.abs(Jpa))))
        out.append({"b_c": float(B_UNIT * p),
                    "multipliers_abs_ad": sorted(np.abs(ma).tolist(), reverse=True),
                    "multiplier_difference": diff, "dp_relative_difference": dp,
                    "reliable": bool(diff <= JACOBIAN_TOL and dp <= JACOBIAN_TOL),
                    "wall_s": {"differences": t1 - t0, "ad": time.time() - t1}})
    return out


def _trace_branches(ctx, name, gc, P, bud, opts):
    """Branches of fixed points of the gating cycle map ``P`` over ``0 <= b_c <= B_MAX``.

    Candidate regimes: each module made responsible at each end of the range, settled by
    iterating the map; a branch is traced from every candidate whose regime (field value,
    responsible module) no branch found so far contains. Returns ``(branches, errors)``."""
    ctrl = gc.ctrl
    eps = 0.02
    branches, errors, tried = [], [], set()
    for b in (0.0, B_MAX):
        for first in (True, False):
            lam0 = [1 - eps, eps] if first else [eps, 1 - eps]
            y = gc.settle(gc.pack(lam0, ctrl.sig2, ctrl.z), b, bud["warm"])
            module = int(np.argmax(gc.unpack(y)[0])) + 1
            if (b, module) in tried or any(
                    module in regimes for regimes in _stable_points(branches, [b], ctrl.n)):
                continue
            tried.add((b, module))
            ctx.log(f"[{name}] gating fixed points from b_c = {b:g} (module {module} "
                    f"responsible), {gc.cycles} cycles so far")
            y0, residual = _fixed_point(P, y, b / B_UNIT, bud["newton"])
            if y0 is None:
                errors.append(f"from b_c = {b:g}, module {module}: no fixed point found "
                              f"(residual {residual:.3g} after {bud['newton']} damped "
                              "Newton steps)")
                continue
            try:
                br = continue_fixed_points(P, y0, b / B_UNIT, (B_MAX - b) / B_UNIT, **opts)
            except ValueError as exc:
                errors.append(f"from b_c = {b:g}, module {module}: {exc}")
                continue
            branches.append(br)
    return branches, errors


def _regime_point(branches, b, module, n_modules):
    """The stable fixed point (y, p) nearest ``b`` whose responsible module is ``module``."""
    best = None
    for br in branches:
        for y, p, st in zip(br.x, br.p, br.stable):
            if st and int(np.argmax(_lam_of(y, n_modules))) + 1 == module:
                d = abs(B_UNIT * p - b)
                if best is None or d < best[0]:
                    best = (d, y)
    return None if best is None else best[1]


def _hold(gc, branches, regimes, n_modules, cycles):
    """Direct simulation of the folds' consequences: inside the bistable range each stable
    regime, started at its fixed point, persists; beyond each fold the regime that ends
    there, started at its fixed point inside the range, gives way to the other."""
    folds = regimes["folds_b_c"]
    if len(folds) < 2 or not regimes["hysteresis"]:
        return []
    lo, hi = folds[0], folds[-1]
    inside = 0.5 * (lo + hi)
    mods = sorted({m for ms, b in zip(regimes["stable"], np.linspace(0, B_MAX, len(
        regimes["stable"]))) if lo < b < hi for m in ms})
    runs = []
    plan = [(inside, m, "inside", m) for m in mods]
    low_regime = regimes["up"][0]      # the regime at b_c = 0
    high_regime = regimes["down"][-1]  # the regime at b_c = 60
    plan += [(lo - 1.0, high_regime, "below the lower fold", low_regime),
             (hi + 1.0, low_regime, "above the upper fold", high_regime)]
    for b, module, where, expected in plan:
        y = _regime_point(branches, inside, module, n_modules)
        if y is None:
            continue
        y = gc.settle(y, b, cycles)
        lam = gc.unpack(y)[0]
        end = int(np.argmax(lam)) + 1
        runs.append({"b_c": float(b), "where": where, "start_module": int(module),
                     "end_module": end, "expected_module": int(expected),
                     "confirmed": end == expected, "lambda_end": lam.tolist(),
                     "cycles": int(cycles)})
    return runs


def _switch(values, modules):
    """``[b_before, b_after]`` of each change of the responsible module along ``values``."""
    return [[float(values[k]), float(values[k + 1])] for k in range(len(values) - 1)
            if modules[k] != modules[k + 1]]


def _lambda_summary(branches, n_modules):
    """lambda_1 over the stable points, whether every stable regime is partitioned
    (largest lambda >= 0.75), and the field values where lambda_1 = 1/2 on a stable run."""
    lam1, crossings, part = [], [], True
    for br in branches:
        l1 = np.array([_lam_of(y, n_modules)[0] for y in br.x])
        lam = np.array([_lam_of(y, n_modules) for y in br.x])
        st = np.asarray(br.stable)
        lam1 += l1[st].tolist()
        part = part and bool(np.all(lam[st].max(axis=1) >= 0.75))
        for k in range(len(l1) - 1):
            if st[k] and st[k + 1] and (l1[k] - 0.5) * (l1[k + 1] - 0.5) < 0:
                w = (0.5 - l1[k]) / (l1[k + 1] - l1[k])
                crossings.append(float(B_UNIT * (br.p[k] + w * (br.p[k + 1] - br.p[k]))))
    return {"lambda1_range": [min(lam1), max(lam1)] if lam1 else None,
            "partitioned": bool(lam1) and part, "lambda1_half_b_c": crossings}


def _slowest(branches):
    """Largest multiplier modulus below 1 over the stable points: the slowest relaxation
    per cycle (a ramp is quasi-static only over many times 1 / (1 - |mu|) cycles)."""
    mus = [float(np.max(np.abs(ev))) for br in branches
           for ev, st in zip(br.eigenvalues, br.stable) if st]
    return max(mus) if mus else None


def _fixed_point(P, y, p, iterations, tol=1e-8, max_step=5.0):
    """A fixed point of the numeric map ``P`` at ``p`` near ``y``: Newton with the map's
    difference Jacobian, each step limited to ``max_step`` (log units; the variance of a
    module that is not responsible is nearly neutral, so the first steps along it are
    long) and halved only where the map is not finite. Returns ``(y, residual)``, ``y``
    None on failure."""
    n = len(y)
    f = P.value(y, [p])
    r = f - y
    for _ in range(int(iterations)):
        if not np.all(np.isfinite(r)):
            return None, float("inf")
        if np.max(np.abs(r)) <= tol:
            return y, float(np.max(np.abs(r)))
        J = P.jacobians(y, [p], f)[0] - np.eye(n)
        dy = -np.linalg.lstsq(J, r, rcond=None)[0]
        dy *= min(1.0, max_step / max(np.max(np.abs(dy)), 1e-300))
        for _ in range(6):
            f_new = P.value(y + dy, [p])
            if np.all(np.isfinite(f_new)):
                break
            dy = dy / 2
        y, f = y + dy, f_new
        r = f - y
    ok = np.all(np.isfinite(r)) and np.max(np.abs(r)) <= tol
    return (y if ok else None), float(np.max(np.abs(r)))


def responsibility_regimes(branches, b_grid, n_modules):
    """Which module is responsible along branches of gating fixed points.

    Parameters
    ----------
    branches : list of Branch
        Fixed points in the coordinates of :class:`GatingCycle` (first ``N - 1`` entries
        the log-odds of lambda), parameter ``b_c / B_UNIT``.
    b_grid : array-like
        Field values [N s/m].
    n_modules : int
        N.

    Returns
    -------
    dict
        ``stable``: per field value, the responsible modules (1-based) of the stable
        regimes; ``up`` / ``down``: the responsible module along a quasi-static ramp up /
        down (the previous module while its regime exists, else the first stable one);
        ``hysteresis``: whether up and down differ anywhere; ``folds_b_c``.
    """
    stable = _stable_points(branches, b_grid, n_modules)
    up, down = _quasi_static(stable), _quasi_static(stable[::-1])[::-1]
    return {"stable": stable, "up": up, "down": down,
            "hysteresis": bool(any(u != d for u, d in zip(up, down) if u and d)),
            "folds_b_c": sorted(float(B_UNIT * sp.p) for br in branches
                                for sp in br.special if sp.kind == "fold")}


def _quasi_static(stable_modules):
    """Responsible module along a quasi-static ramp over the grid: the previous one while
    it remains among the stable regimes, else the first stable one."""
    out, cur = [], None
    for mods in stable_modules:
        if cur not in mods:
            cur = mods[0] if mods else None
        out.append(cur)
    return out


def _responsibility_figure(maps):
    fig, axes = plt.subplots(1, len(maps), figsize=(6.5 * len(maps), 4), squeeze=False)
    for ax, (name, (res, branches, (ramp_b, ramp_lam))) in zip(axes[0], maps.items()):
        for k, br in enumerate(branches):
            lam1 = np.array([_lam_of(y, 2)[0] for y in br.x])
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
            for br in branches:
                lam1 = np.array([_lam_of(y, 2)[0] for y in br.x])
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


# --------------------------------------------------------------------------- map 3
def _expm(M, squarings=9, order=12):
    """``exp(M)`` in CasADi operations: Taylor polynomial of ``M / 2**squarings``, squared
    back (accurate to rounding for ``|M| / 2**squarings`` well below 1)."""
    n = M.shape[0]
    A = M / 2.0 ** squarings
    E, term = ca.DM.eye(n), ca.DM.eye(n)
    for k in range(1, order + 1):
        term = ca.mtimes(term, A) / k
        E = E + term
    for _ in range(squarings):
        E = ca.mtimes(E, E)
    return E


def learning_loop_map(g_norm2, plant=None, posture_q=None, dt=0.005):
    """The 5 ms feedback-error loop (7.7) at rest as a map ``P(xi, a, c)``.

    ``xi = [s; u]`` (arm state deviation and the inverse model's output), and with the
    zero-order hold ``(Ad, Bd)`` of the arm linearised at ``posture_q`` in the curl field
    ``b_c = B_UNIT c``, ``P = [[Ad - k Bd C, Bd], [-k C, I]] xi`` with ``k = alpha_id
    ||g||^2`` and ``alpha_id = ALPHA_UNIT a`` (the loop of
    :func:`symmotor.analysis.armlinear.feedback_error_step_limit`, here with both
    parameters symbolic so that its stability boundary can be continued).

    Parameters
    ----------
    g_norm2 : float
        ``||g||^2`` of the inverse model's activation vector at home.
    plant : Plant, optional
        The arm in the curl field (the thesis's by default).
    posture_q : array-like, optional
        Joint angles of the rest posture (home by default).
    dt : float
        Learning interval [s].

    Returns
    -------
    casadi.Function
        ``(xi, a, c) -> P``.
    """
    from symmotor.model import arm as arm_mod
    from symmotor.model.plant import Plant

    plant = plant or Plant()
    q = np.asarray(Arm(plant.arm).ik(TargetParams().center) if posture_q is None
                   else posture_q, float)
    names = list(plant.field.names)
    a, c = ca.SX.sym("a"), ca.SX.sym("c")
    pf = [ca.SX(float(v)) for v in np.asarray(plant.values()).ravel()]
    pf[names.index("b_c")] = B_UNIT * c
    s, qe = ca.SX.sym("s", 4), ca.SX.sym("qe", 2)
    y = arm_mod.fk(s[:2], plant.arm)
    ode = plant.rhs(s, qe, ca.vertcat(*pf), y, y)[0]
    lin = ca.Function("lin", [s, qe, c], [ode, ca.jacobian(ode, s), ca.jacobian(ode, qe)])
    rest = np.r_[q, 0.0, 0.0]
    ode0, _, B0 = lin(rest, q, 0.0)  # q_eq with zero joint acceleration (as armlinear)
    qe0 = q - np.linalg.solve(np.asarray(B0)[2:], np.asarray(ode0).ravel()[2:])
    _, A, B = lin(rest, qe0, c)
    M = ca.blockcat([[A, B], [ca.SX.zeros(2, 6)]])
    E = _expm(M * dt)
    Ad, Bd = E[:4, :4], E[:4, 4:]
    C = ca.horzcat(ca.SX.eye(2), ca.SX.zeros(2, 2))
    k = ALPHA_UNIT * a * float(g_norm2)
    L = ca.blockcat([[Ad - k * ca.mtimes(Bd, C), Bd], [-k * C, ca.SX.eye(2)]])
    xi = ca.SX.sym("xi", 6)
    return ca.Function("loop", [xi, a, c], [ca.mtimes(L, xi)], ["xi", "a", "c"], ["xi_next"])


def _learning_limit(ctx, bud):
    """Map 3: the loop's stability boundary in (b_c, alpha_id), continued."""
    t0 = time.time()
    id_nodes = sizes(ctx.quick).id_nodes
    ref0 = home_loop_limit(0.0, id_nodes)
    g2 = ref0.g_norm2
    q = Arm().ik(TargetParams().center)
    P3 = learning_loop_map(g2, posture_q=q)
    xi, a = ca.SX.sym("xi", 6), ca.SX.sym("a")
    P1 = ca.Function("loop0", [xi, a], [P3(xi, a, 0.0)])
    branch = continue_fixed_points(P1, np.zeros(6), 0.1, 5.0, step=0.05, max_step=0.25)
    crossing = next((sp for sp in branch.special if sp.kind != "fold"), None)
    if crossing is None:
        return {"error": "no loss of stability in alpha_id in (0.001, 0.05)",
                "b_c": [], "alpha_id": []}, None
    # Continue in pieces that land on each checked b_c exactly.
    p1, p2, theta = [], [], []
    point, start = crossing, 0.0
    for stop in LIMIT_CHECKS[1:]:
        curve = continue_special_point(P3, point, start / B_UNIT, stop / B_UNIT, map=True,
                                       step=0.05, max_step=0.25)
        keep = slice(0 if not p1 else 1, None)
        p1 += (ALPHA_UNIT * curve.p1[keep]).tolist()
        p2 += (B_UNIT * curve.p2[keep]).tolist()
        theta += np.angle(curve.eigenvalue[keep]).tolist()
        if curve.stop != "p_stop":
            break
        point = SpecialPoint(crossing.kind, float(curve.p1[-1]), curve.x[-1], 0, {})
        start = stop
    p1, p2 = np.array(p1), np.array(p2)
    # Along the curve, the crossing multiplier must be the largest (a true boundary).
    c = ca.SX.sym("c")
    jac = ca.Function("L", [a, c], [ca.jacobian(P3(xi, a, c), xi)])  # P is linear in xi
    others = []
    for al, b in zip(p1, p2):
        mods = np.sort(np.abs(np.linalg.eigvals(np.asarray(jac(al / ALPHA_UNIT,
                                                               b / B_UNIT), float))))[::-1]
        others.append(float(mods[2] if crossing.kind == "neimark_sacker" else mods[1]))
    checks = []
    for b in LIMIT_CHECKS:
        j = int(np.argmin(np.abs(p2 - b)))
        if abs(p2[j] - b) > 1e-9:
            continue
        ref = feedback_error_step_limit(g2, posture_q=q, field={"b_c": b}).alpha_limit
        checks.append({"b_c": b, "continued": float(p1[j]), "bisection": ref,
                       "relative_difference": abs(p1[j] - ref) / ref})
    # The tasks' step: the field strength beyond which it destabilises the loop, located
    # directly by continuing the loop's fixed point in b_c at alpha_id = 0.01.
    c = ca.SX.sym("c")
    at_tasks = ca.Function("loop_tasks", [xi, c], [P3(xi, ALPHA.thesis_id / ALPHA_UNIT, c)])
    in_b = continue_fixed_points(at_tasks, np.zeros(6), 0.0, B_MAX / B_UNIT, step=0.05,
                                 max_step=0.25)
    lost = [B_UNIT * sp.p for sp in in_b.special if sp.kind != "fold"]
    res = {"b_c": p2.tolist(), "alpha_id": p1.tolist(), "kind": crossing.kind,
           "tasks_alpha_id": ALPHA.thesis_id,
           "tasks_alpha_unstable_above_b_c": float(lost[0]) if lost else None,
           "angle_rad": theta, "frequency_hz": (np.abs(theta) / (2 * np.pi * 0.005)).tolist(),
           "largest_other_modulus": max(others) if others else None,
           "g_norm2": g2, "checks": checks, "wall_s": time.time() - t0}
    return res, branch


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
    home, branch_s, b_branches = _home(ctx, pair, bud)
    ctx.log(f"home: Hopf points in s {[round(h['s'], 4) for h in home['hopf']]} "
            f"({time.time() - t0:.0f} s)")
    ctx.savefig(_home_figure(pair, branch_s, b_branches), "bifurcation_home",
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
    limit, loop_branch = _learning_limit(ctx, bud)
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
    for name, (res, _, _) in maps.items():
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
    for name, (res, _, _) in maps.items():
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
