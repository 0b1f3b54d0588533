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

A controller whose inverse nets see the desired velocity
(``ControllerParams(id_velocity="desired")``) has no velocity path: its loop is
``J = df/ds|_u + df/du du/dx dx/ds``, and the ``"velocity"`` cut leaves it unchanged.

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

__all__ = ["ReachStability", "reach_stability", "ReachMonitor", "FEEDBACK_PATHS"]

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


class _ReachModel:
    """The loop Jacobians of one controller's equations in one field, by AD:
    ``(s, x_d, xdot_d, target, lam, W...) -> (J, J_position_cut, J_velocity_cut)``.

    The inverse nets' velocity input is the measured hand velocity, or with
    ``params.id_velocity == "desired"`` the desired one ``xdot_d``: then it feeds nothing
    back and the velocity-cut loop is the full loop."""

    def __init__(self, ctrl, p_field):
        S, XD, TG = ca.SX.sym("s", 4), ca.SX.sym("x_d", 2), ca.SX.sym("target", 4)
        XDV = ca.SX.sym("xdot_d", 2)
        X_in, V_in = ca.SX.sym("x_in", 2), ca.SX.sym("xdot_in", 2)
        lam = ca.SX.sym("lam", ctrl.n)
        Ws = [ca.SX.sym(f"W{i}", *m.id.W.shape) for i, m in enumerate(ctrl.modules)]
        Wk = ca.DM(ctrl.ik.W) if ctrl.ik is not None else None
        q, dq = S[:2], S[2:]
        x = arm_mod.fk(q, ctrl.arm_params)
        xdot = ca.mtimes(arm_mod.jacobian(q, ctrl.arm_params), dq)
        u = ctrl.net_command(X_in, V_in, XD, Ws, lam, Wk)[0]
        f = ctrl.plant.rhs(S, u, p_field, TG[:2], TG[2:])[0]
        plant_part = ca.jacobian(f, S)
        via_x = ca.mtimes(ca.jacobian(f, X_in), ca.jacobian(x, S))
        via_v = ca.mtimes(ca.jacobian(f, V_in), ca.jacobian(xdot, S))
        outs = [plant_part + via_x + via_v, plant_part + via_v, plant_part + via_x]
        if ctrl.params.id_velocity == "desired":   # the nets see xdot_d, not the state
            outs = [plant_part + via_x, plant_part, plant_part + via_x]
            fed = ca.vertcat(x, XDV)
        else:
            fed = ca.vertcat(x, xdot)
        outs = [ca.substitute(o, ca.vertcat(X_in, V_in), fed) for o in outs]
        self.function = ca.Function("reach_loop", [S, XD, XDV, TG, lam, *Ws], outs)
        self.arm, self.duration = Arm(ctrl.arm_params), float(ctrl.move.duration)

    def desired(self, a, b, time):
        """The desired state ``(q_d, dq_d)``, hand position and hand velocity at
        ``time``."""
        pos, vel, _ = min_jerk(np.atleast_1d(time), a, b, self.duration)
        q = self.arm.ik(pos[0])
        return np.r_[q, np.linalg.solve(self.arm.jacobian(q), vel[0])], pos[0], vel[0]

    def jacobians(self, ctrl, a, b, time):
        """``[J, J_position_cut, J_velocity_cut]`` at the desired state at ``time``."""
        s, x_d, v_d = self.desired(a, b, time)
        W = [m.id.W for m in ctrl.modules]
        return [np.asarray(m) for m in self.function(s, x_d, v_d, np.r_[a, b], ctrl.lam,
                                                     *W)]

    def frozen(self, ctrl, a, b, times):
        """Eigenvalues (largest real part first) and the largest real parts with each
        path cut, over ``times``."""
        ev_all, cut = [], {k: -np.inf for k in FEEDBACK_PATHS}
        W, W0 = [m.id.W for m in ctrl.modules], [np.zeros_like(m.id.W) for m in ctrl.modules]
        for ti in times:
            s, x_d, v_d = self.desired(a, b, ti)
            tg = np.r_[a, b]
            full, no_x, no_v = (np.asarray(m) for m in
                                self.function(s, x_d, v_d, tg, ctrl.lam, *W))
            ev = np.linalg.eigvals(full)
            ev_all.append(ev[np.argsort(-ev.real)])
            zero = np.asarray(self.function(s, x_d, v_d, tg, ctrl.lam, *W0)[0])
            for k, J in zip(FEEDBACK_PATHS, (no_x, no_v, zero)):
                cut[k] = max(cut[k], float(np.linalg.eigvals(J).real.max()))
        return np.array(ev_all), cut


def _checked(ctrl, start, goal, times):
    a, b = check_finite("start", start).ravel(), check_finite("goal", goal).ravel()
    if a.shape != (2,) or b.shape != (2,):
        raise ValueError(f"start and goal must have 2 entries, got {a.shape} and {b.shape}")
    duration = float(ctrl.move.duration)
    t = np.linspace(0.0, duration, 21) if times is None else \
        check_finite("times", times).ravel()
    if t.size < 2 or np.any(np.diff(t) <= 0) or t[0] < 0 or t[-1] > duration:
        raise ValueError(f"times must increase within [0, {duration:g}] s (the move), got "
                         f"{t.size} values from {t.min():g} to {t.max():g}")
    return a, b, t


def _destabilising(max_re, held):
    if max_re < 0:
        return ()
    paths = tuple(k for k in ("position", "velocity") if held[k] < 0)
    return paths or (("inverse_model",) if held["inverse_model"] < 0 else ())


def reach_stability(ctrl, start, goal, field=None, times=None, with_growth=True):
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
    with_growth : bool
        Integrate the time-varying linearisation (``growth``, ``growth_rate``; NaN if
        False, which costs a fraction).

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
    a, b, t = _checked(ctrl, start, goal, times)
    model = _ReachModel(ctrl, ctrl.plant.values(**(field or {})))
    return _report(model, ctrl, a, b, t, with_growth)


def _report(model, ctrl, a, b, t, with_growth):
    eigenvalues, held = model.frozen(ctrl, a, b, t)
    lead = eigenvalues[:, 0]
    i = int(np.argmax(lead.real))
    max_re = float(lead[i].real)
    growth = float("nan")
    if with_growth:
        def rhs(time, phi):
            return (model.jacobians(ctrl, a, b, time)[0] @ phi.reshape(4, 4)).ravel()
        sol = solve_ivp(rhs, (t[0], t[-1]), np.eye(4).ravel(), rtol=1e-8, atol=1e-10)
        growth = float(np.linalg.norm(sol.y[:, -1].reshape(4, 4), 2))
    return ReachStability(times=t, eigenvalues=eigenvalues, max_re=max_re,
                          t_max=float(t[i]), hz=float(abs(lead[i].imag) / (2 * np.pi)),
                          growth=growth, growth_rate=float(np.log(growth) / (t[-1] - t[0])),
                          held=held, destabilising=_destabilising(max_re, held))


class ReachMonitor:
    """Flag, while :func:`~symmotor.control.training.train` runs, a reach whose learned
    loop is unstable (frozen-time analysis of :func:`reach_stability`, no growth).

    Pass it as ``train(ctrl, protocol, monitor=ReachMonitor())``: after every reach
    (every ``every``-th set) training calls it with the controller, the reach and the
    block's field; an unstable reach comes back as a flag, which training records in the
    block's history (``history["flags"]``, with block, set and target) and prints on
    stderr. The AD model is built once per controller and field.

    Parameters
    ----------
    threshold : float
        Flag when the largest frozen-time real part exceeds this [1/s].
    times : array-like, optional
        Frozen times, as in :func:`reach_stability` (11 over the move by default).
    every : int
        Analyse the reaches of every ``every``-th set (1: all).

    Examples
    --------
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.recipes import empty_module
    >>> ctrl = Controller([empty_module(2, 2)], lam=[1.0], strategy="fixed")
    >>> ReachMonitor()(ctrl, (0.0, 0.35), (0.1, 0.45), {}, set_index=0) is None  # stable
    True
    """

    def __init__(self, threshold=0.0, times=None, every=1):
        self.threshold = float(check_finite("threshold", threshold))
        if not (isinstance(every, int) and every >= 1):
            raise ValueError(f"every must be an integer >= 1, got {every!r}")
        self.every, self.times = every, times
        self._models = {}

    def __call__(self, ctrl, start, goal, field, set_index):
        """A flag dict (``max_re``, ``t_max``, ``hz``, ``destabilising``, ``message``)
        for an unstable reach, else None."""
        if set_index % self.every:
            return None
        times = self.times if self.times is not None else \
            np.linspace(0.0, float(ctrl.move.duration), 11)
        a, b, t = _checked(ctrl, start, goal, times)
        p_field = np.asarray(ctrl.plant.values(**(field or {})), float).ravel()
        key = (id(ctrl), p_field.tobytes())
        if key not in self._models:   # the controller is kept, so its id is not reused
            self._models[key] = (ctrl, _ReachModel(ctrl, p_field))
        rep = _report(self._models[key][1], ctrl, a, b, t, with_growth=False)
        if rep.max_re <= self.threshold:
            return None
        through = f"; through the {' and '.join(rep.destabilising)} path" \
            if rep.destabilising else ""
        return {"max_re": rep.max_re, "t_max": rep.t_max, "hz": rep.hz,
                "destabilising": list(rep.destabilising),
                "message": f"the learned loop is unstable (max Re {rep.max_re:+.3g} 1/s at "
                           f"t = {rep.t_max:.3g} s, {rep.hz:.3g} Hz{through})"}
