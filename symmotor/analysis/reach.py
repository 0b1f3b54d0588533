"""Stability of a reach: the learned closed loop linearised along the desired path.

During a reach the arm runs under the command (5.8) ``u = psi_k(x_d) + sum_i lam_i W_i
g_id(x, xdot, x_d)``: the inverse nets feed the hand's position ``x`` and velocity
``xdot`` back into the muscles' equilibrium points. Linearised about the desired state
``s_d(t) = (q_d, dq_d)`` of the minimum-jerk path, with the weights and ``lam`` frozen, the
loop is ``d(ds)/dt = J(t) ds`` with

    J = df/ds|_u + df/du (du/dx dx/ds + du/dxdot dxdot/ds)

(``f``: the plant (4.11) in its field). :func:`reach_stability` reports

1. the frozen-time eigenvalues of ``J(t)`` at the given times (the largest real part, when
   and at which frequency);
2. the growth of the time-varying linearisation over the reach, ``||Phi(t1, t0)||_2`` of
   ``dPhi/dt = J(t) Phi``, ``Phi(t0) = I`` (frozen-time eigenvalues can mislead for a
   fast-varying ``J``; this cannot);
3. which feedback path destabilises: the largest real part again with the nets'
   hand-position input held at its desired value (``"position"``), with the hand-velocity
   input held (``"velocity"``), and with the learned inverse weights removed
   (``"inverse_model"``, ``W_i = 0``).

Each ``J`` is formed by CasADi AD from the controller's own equations
(:meth:`~symmotor.control.controller.Controller.net_command` and the plant): the sum of
the three paths equals the Jacobian of
:meth:`~symmotor.control.controller.Controller.arm_rhs` (tested), and with the inverse
weights at zero the eigenvalues are the poles of
:func:`~symmotor.analysis.armlinear.arm_linearisation` at the same operating point.

Usage::

    import symmotor as sm
    rep = sm.reach_stability(ctrl, start=(0.0, 0.35), goal=(0.1, 0.45), field={"b_c": 40})
    print(rep.summary())          # max Re, growth, the destabilising path
"""
from __future__ import annotations

from dataclasses import dataclass, field as dc_field

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from symmotor.model import arm as arm_mod
from symmotor.model.arm import Arm
from symmotor.model.params import check_finite
from symmotor.model.trajectory import min_jerk

__all__ = ["ReachStability", "reach_stability", "FEEDBACK_PATHS"]

#: The feedback paths of the inverse nets that :func:`reach_stability` cuts one at a time.
FEEDBACK_PATHS = ("position", "velocity", "inverse_model")


@dataclass(frozen=True, eq=False)
class ReachStability:
    """The stability of one reach (see the module docstring).

    Attributes
    ----------
    times : ndarray, shape (n,)
        Frozen times on the desired path [s].
    eigenvalues : ndarray, shape (n, 4), complex
        Eigenvalues of ``J(t)`` at each time, largest real part first.
    max_re : float
        Largest real part over the times [1/s]; ``t_max`` [s] and ``hz`` (``|Im| / 2 pi``)
        of that eigenvalue.
    growth : float
        ``||Phi(times[-1], times[0])||_2``, the largest amplification of a perturbation
        over the reach by the time-varying linearisation.
    growth_rate : float
        ``log(growth) / (times[-1] - times[0])`` [1/s].
    held : dict
        ``{path: max_re}`` with each path of :data:`FEEDBACK_PATHS` cut.
    destabilising : tuple of str
        The paths whose cutting alone makes an unstable loop stable (all frozen-time real
        parts < 0); empty when the loop is stable or no single cut stabilises it.
    """

    times: np.ndarray
    eigenvalues: np.ndarray
    max_re: float
    t_max: float
    hz: float
    growth: float
    growth_rate: float
    held: dict = dc_field(default_factory=dict)
    destabilising: tuple = ()

    @property
    def stable(self):
        """Every frozen-time eigenvalue in the open left half-plane."""
        return self.max_re < 0

    def summary(self):
        """One paragraph of text."""
        cut = ", ".join(f"{k} cut {v:+.3g}" for k, v in self.held.items())
        why = (f"; destabilised through: {', '.join(self.destabilising)}"
               if self.destabilising else "")
        return (f"reach {'stable' if self.stable else 'UNSTABLE'}: max Re {self.max_re:+.3g}"
                f" 1/s at t = {self.t_max:.3g} s ({self.hz:.3g} Hz); growth over the reach "
                f"{self.growth:.3g} ({self.growth_rate:+.3g} 1/s); max Re with {cut}{why}")

    def to_dict(self):
        """JSON-ready dict (eigenvalues as ``[re, im]`` pairs)."""
        ev = np.asarray(self.eigenvalues)
        return {"times": self.times.tolist(),
                "eigenvalues": np.stack([ev.real, ev.imag], axis=-1).tolist(),
                "max_re": self.max_re, "t_max": self.t_max, "hz": self.hz,
                "growth": self.growth, "growth_rate": self.growth_rate,
                "held": dict(self.held), "destabilising": list(self.destabilising),
                "stable": bool(self.stable)}


def _loop_jacobians(ctrl, p_field):
    """``(s, x_d, target, W...) -> (J, J_position_cut, J_velocity_cut)`` by AD."""
    S, XD, TG = ca.SX.sym("s", 4), ca.SX.sym("x_d", 2), ca.SX.sym("target", 4)
    X_in, V_in = ca.SX.sym("x_in", 2), ca.SX.sym("xdot_in", 2)
    Ws = [ca.SX.sym(f"W{i}", *m.id.W.shape) for i, m in enumerate(ctrl.modules)]
    lam, Wk = ca.DM(ctrl.lam), ca.DM(ctrl.ik.W) if ctrl.ik is not None else None
    q, dq = S[:2], S[2:]
    x = arm_mod.fk(q, ctrl.arm_params)
    xdot = ca.mtimes(arm_mod.jacobian(q, ctrl.arm_params), dq)
    u = ctrl.net_command(X_in, V_in, XD, Ws, lam, Wk)[0]
    f = ctrl.plant.rhs(S, u, p_field, TG[:2], TG[2:])[0]
    plant_part = ca.jacobian(f, S)
    via_x = ca.mtimes(ca.jacobian(f, X_in), ca.jacobian(x, S))
    via_v = ca.mtimes(ca.jacobian(f, V_in), ca.jacobian(xdot, S))
    outs = [plant_part + via_x + via_v, plant_part + via_v, plant_part + via_x]
    outs = [ca.substitute(o, ca.vertcat(X_in, V_in), ca.vertcat(x, xdot)) for o in outs]
    return ca.Function("reach_loop", [S, XD, TG, *Ws], outs)


def reach_stability(ctrl, start, goal, field=None, times=None):
    """Linearise ``ctrl``'s closed loop along the desired path from ``start`` to ``goal``.

    Parameters
    ----------
    ctrl : Controller
        Its present inverse weights, ``lam`` and kinematic model are used (left unchanged).
    start, goal : array-like, shape (2,)
        Hand positions of the reach [m].
    field : dict, optional
        Field parameter values (the plant's defaults otherwise).
    times : array-like, optional
        Frozen times on the path [s], increasing, within the move; 21 points over the
        move's duration by default.

    Returns
    -------
    ReachStability

    Raises
    ------
    ValueError
        For a start or goal that is not two finite numbers, or times that are not
        increasing within ``[0, ctrl.move.duration]``.

    Examples
    --------
    Empty modules and the exact IK: the loop is the arm alone, stable along the reach.

    >>> from symmotor.control.controller import Controller
    >>> from symmotor.recipes import empty_module
    >>> from symmotor.analysis.reach import reach_stability
    >>> ctrl = Controller([empty_module(2, 2)], lam=[1.0], strategy="fixed")
    >>> rep = reach_stability(ctrl, (0.0, 0.35), (0.1, 0.45), field={"b_c": 40.0})
    >>> rep.stable, rep.destabilising, rep.eigenvalues.shape
    (True, (), (21, 4))
    """
    a, b = check_finite("start", start).ravel(), check_finite("goal", goal).ravel()
    if a.shape != (2,) or b.shape != (2,):
        raise ValueError(f"start and goal must have 2 entries, got {a.shape} and {b.shape}")
    duration = float(ctrl.move.duration)
    t = np.linspace(0.0, duration, 21) if times is None else \
        check_finite("times", times).ravel()
    if t.size < 2 or np.any(np.diff(t) <= 0) or t[0] < 0 or t[-1] > duration:
        raise ValueError(f"times must increase within [0, {duration:g}] s (the move), got "
                         f"{t.size} values from {t.min():g} to {t.max():g}")
    p_field = ctrl.plant.values(**(field or {}))
    jac = _loop_jacobians(ctrl, p_field)
    arm, tg = Arm(ctrl.arm_params), np.r_[a, b]
    W = [m.id.W for m in ctrl.modules]
    W0 = [np.zeros_like(w) for w in W]

    def desired(times_):
        pos, vel, _ = min_jerk(times_, a, b, duration)
        states = []
        for p, v in zip(pos, vel):
            q = arm.ik(p)
            states.append(np.r_[q, np.linalg.solve(arm.jacobian(q), v)])
        return pos, states

    def jacobians(time, weights):
        pos, (s,) = desired(np.atleast_1d(time))
        return [np.asarray(m) for m in jac(s, pos[0], tg, *weights)]

    lead, ev_all, cut = [], [], {k: -np.inf for k in FEEDBACK_PATHS}
    for ti in t:
        full, no_x, no_v = jacobians(ti, W)
        ev = np.linalg.eigvals(full)
        ev = ev[np.argsort(-ev.real)]
        ev_all.append(ev)
        lead.append(ev[0])
        cut["position"] = max(cut["position"], np.linalg.eigvals(no_x).real.max())
        cut["velocity"] = max(cut["velocity"], np.linalg.eigvals(no_v).real.max())
        cut["inverse_model"] = max(cut["inverse_model"],
                                   np.linalg.eigvals(jacobians(ti, W0)[0]).real.max())
    i = int(np.argmax(np.real(lead)))
    max_re = float(lead[i].real)

    def rhs(time, phi):
        return (jacobians(time, W)[0] @ phi.reshape(4, 4)).ravel()
    sol = solve_ivp(rhs, (t[0], t[-1]), np.eye(4).ravel(), rtol=1e-8, atol=1e-10)
    growth = float(np.linalg.norm(sol.y[:, -1].reshape(4, 4), 2))
    held = {k: float(v) for k, v in cut.items()}
    destab = () if max_re < 0 else tuple(k for k in ("position", "velocity") if held[k] < 0)
    if max_re >= 0 and not destab and held["inverse_model"] < 0:
        destab = ("inverse_model",)
    return ReachStability(times=t, eigenvalues=np.array(ev_all), max_re=max_re,
                          t_max=float(t[i]), hz=float(abs(lead[i].imag) / (2 * np.pi)),
                          growth=growth, growth_rate=float(np.log(growth) / (t[-1] - t[0])),
                          held=held, destabilising=destab)
