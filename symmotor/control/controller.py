"""The multi-module controller of section 5.2, updated every 5 ms (tasks of chapter 7).

One 5 ms step, written once in CasADi symbols:

1. measure the hand ``x, xdot`` and acceleration ``xdd`` (4.3) at the sample;
2. forward estimates ``xdd_hat_i = phi_i(x, xdot, u; V_i)`` (5.1), blended (5.7);
3. responsibilities and variances follow the gating strategy's rates (5.4)-(5.6);
4. forward models learn from ``xdd - xdd_hat`` gated by ``lam_i`` (5.10, 8.7) and inverse
   models from the feedback error ``u~ = psi_k(x_d) - psi_k(x)`` (7.7, 8.4), both with
   boundary layers ``tol / lam_i`` and the shaped step (reading 6 of the README);
5. the arm is integrated over the interval by RK4 with the motor command
   ``u = psi_k(x_d) + sum_i lam_i psi_i(x, xdot, x_d; W_i)`` (5.8) recomputed at every
   stage (the inverse models integrated with the arm).

:meth:`Controller.move_function` runs the step over a whole reach in one call into
compiled code; only the per-step diagnostics leave it.

Recipe
------
1. Build modules (:func:`symmotor.recipes.empty_module` or ``Module(fd_net, id_net)``) and
   a plant (:class:`~symmotor.model.plant.Plant`, the curl field by default).
2. ``ctrl = Controller([module], ik=ik_net, strategy=Softmax(), plant=plant)``.
3. ``ctrl.run_move(start, goal, field={"b_c": 40.0})`` simulates and learns one reach;
   :func:`symmotor.control.training.train` runs a whole protocol.
4. ``ctrl.state`` is the named :class:`~symmotor.control.state.ControllerState`; assign a
   state to restore one. Parameters are read-only: ``ctrl.replace(params=...)`` makes a
   new controller (with its own compiled functions).
"""
from __future__ import annotations

import copy
import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from symmotor.control import gating as gating_mod
from symmotor.control.state import ControllerState
from symmotor.model import arm as arm_mod
from symmotor.model.arm import Arm
from symmotor.model.params import MoveParams, check_finite
from symmotor.model.plant import Plant
from symmotor.model.simulate import rk4
from symmotor.model.trajectory import min_jerk, min_jerk_expr
from symmotor.networks.rbf import RBFNet, online_update, step_size
from symmotor.kernel.build import compiled, kernel_mode

__all__ = ["ControllerParams", "Module", "Controller", "HYPER", "DIAG", "N_DIAG",
           "ID_VELOCITY"]

#: Rows of the per-step diagnostics by name; the responsibilities follow (``N_DIAG`` on).
DIAG = {"x": slice(0, 2), "xd": slice(2, 4), "xdd": slice(4, 6), "xdd_hat": slice(6, 8),
        "u": slice(8, 10), "xdot": slice(10, 12)}
N_DIAG = 12

#: Rows of ``diag`` that are the inputs of each module's inverse net (x, xdot, xd) and
#: forward net (x, xdot, u), in the nets' input order.
_NET_INPUTS = {kind: np.r_[tuple(DIAG[k] for k in keys)]
               for kind, keys in (("id", ("x", "xdot", "xd")), ("fd", ("x", "xdot", "u")))}

#: Learning and gating entries of the run-time hyper-parameter vector of the compiled
#: step; the plant's field parameters follow them (:attr:`Controller.hyper_names`).
HYPER = ("alpha_id", "alpha_fd", "tol_id", "ramp_id", "tol_fd", "ramp_fd", "gate_on", "cue")

#: The choices of :attr:`ControllerParams.id_velocity`, the default first.
ID_VELOCITY = ("measured", "desired")

#: Largest magnitude of any state, weight or diagnostic of a move that is not divergence:
#: beyond it a square (an error norm, the gating's input) overflows.
_RANGE = 1e150


def _point_key(p, name):
    """A hand position as the pair of floats ``(x, y)``; ``ValueError`` naming ``name``
    unless it has two entries."""
    a = np.ravel(np.asarray(p, dtype=float))
    if a.shape != (2,):
        raise ValueError(f"{name} must be a hand position (x, y), got shape "
                         f"{np.shape(p)}")
    return float(a[0]), float(a[1])


@dataclass(frozen=True)
class ControllerParams:
    """Learning and gating constants of the controller (sections 5.2, 7.5).

    Parameters
    ----------
    alpha_id, alpha_fd : float
        Step sizes of the inverse (0.01) and forward (0.2) dynamic models.
    tol_id : float
        Inverse-model boundary layer on the position error [m] (0.004).
    ramp_id : float
        Thickness alpha_delta of the shaped step above ``tol_id`` [m] (0.004; 0 gives the
        plain boundary layer of Fig. 7-16 A).
    tol_fd : float
        Forward-model boundary layer on the acceleration error [m/s^2] (0.2).
    ramp_fd : float
        Shaped-step thickness for the forward models [m/s^2] (0).
    fd_error : {"blended", "own"}
        Forward-model learning signal: the blended error of (5.10)/(8.7) (default,
        reading 8 of the README) or each module's own error.
    id_rule : {"feedback", "distal"}
        Inverse-model learning: feedback-error learning (7.7) (default, the thesis's
        tasks) or the distal supervised teacher (7.6) through the forward models.
    substeps : int
        RK4 steps per 5 ms interval (1).
    id_velocity : {"measured", "desired"}
        The hand velocity the inverse nets see, ``psi_i(x, v, x_d)``: the measured hand
        velocity ``xdot`` (default, the thesis's controller (5.8)) or the desired
        (minimum-jerk) velocity ``xdot_d`` of the reach at the same instant (every RK4
        stage at its own time). With ``"desired"`` the inverse nets feed back the hand
        position only; their velocity input is the planned one, as feedback-error
        learning was first written: the inverse model is driven by the desired
        trajectory and the feedback controller's command is its teacher (Kawato,
        Furukawa and Suzuki 1987, Biol. Cybern. 57:169-185; Kawato and Gomi 1992, Biol.
        Cybern. 68:95-103). The forward nets and the feedback error are unchanged.

    Raises
    ------
    ValueError
        For a negative or non-finite constant, or a choice outside its set (the message
        names the value and the allowed ones).

    Examples
    --------
    >>> ControllerParams(id_velocity="desired").id_velocity
    'desired'
    >>> ControllerParams(id_velocity="planned")
    Traceback (most recent call last):
    ...
    ValueError: id_velocity must be one of 'measured', 'desired', got 'planned'
    """

    alpha_id: float = 0.01
    alpha_fd: float = 0.2
    tol_id: float = 0.004
    ramp_id: float = 0.004
    tol_fd: float = 0.2
    ramp_fd: float = 0.0
    fd_error: str = "blended"
    id_rule: str = "feedback"
    substeps: int = 1
    id_velocity: str = "measured"

    def __post_init__(self):
        for name in ("alpha_id", "alpha_fd", "tol_id", "ramp_id", "tol_fd", "ramp_fd"):
            v = check_finite(name, getattr(self, name))
            if v < 0:
                raise ValueError(f"{name} must be >= 0, got {float(v)!r}")
        if self.fd_error not in ("blended", "own"):
            raise ValueError(f"fd_error must be 'blended' or 'own', got {self.fd_error!r}")
        if self.id_rule not in ("feedback", "distal"):
            raise ValueError(f"id_rule must be 'feedback' or 'distal', got {self.id_rule!r}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        if self.id_velocity not in ID_VELOCITY:
            raise ValueError(f"id_velocity must be one of "
                             f"{', '.join(map(repr, ID_VELOCITY))}, got {self.id_velocity!r}")


@dataclass
class Module:
    """A paired forward (``fd``: x, xdot, u -> xdd) and inverse (``id``: x, xdot, x_d ->
    u) dynamic model (section 5.2)."""

    fd: RBFNet
    id: RBFNet

    def __post_init__(self):
        for name in ("fd", "id"):
            net = getattr(self, name)
            if not isinstance(net, RBFNet) or net.grid.n_in != 6 or net.n_out != 2:
                raise ValueError(f"Module.{name} must be an RBFNet with 6 inputs and 2 "
                                 f"outputs, got {net!r}")


class Controller:
    """N modules, a fixed inverse kinematic model, and the 5 ms update (section 5.2).

    Parameters
    ----------
    modules : list of Module
        Forward/inverse pairs; all share one grid per kind.
    ik : RBFNet or None
        The learned inverse kinematic model psi_k (5.2); ``None`` uses the exact IK of the
        arm (for tests and preliminary runs, stated wherever used).
    params : ControllerParams
        Learning constants.
    strategy : Strategy or str
        Gating strategy instance (it carries its constants) or a registered name (see
        :mod:`symmotor.control.gating`); by default
        :data:`~symmotor.control.gating.DEFAULT_STRATEGY`, the thesis's soft-max.
    plant : Plant
        The arm and its force field (the curl field by default).
    move : MoveParams
        Move timing (1 s minimum-jerk, 1.2 s simulated, 5 ms steps).
    lam, sig2 : array-like
        Initial responsibilities (sum 1, positive) and variances (positive).
    z : array-like, optional
        Initial state of the gating strategy (its ``initial_state`` by default).

    Notes
    -----
    ``params``, ``strategy``, ``plant``, ``move`` and ``ik`` are read-only: the compiled
    functions depend on them. :meth:`replace` makes a controller with other ones.

    Examples
    --------
    >>> from symmotor.networks.rbf import Grid, RBFNet
    >>> from symmotor.model.params import FD_DOMAIN, ID_DOMAIN
    >>> net = lambda dom: RBFNet(Grid(dom[0], dom[1], (2,) * 6), 2)
    >>> ctrl = Controller([Module(net(FD_DOMAIN), net(ID_DOMAIN))], strategy="fixed",
    ...                   lam=[1.0])
    >>> r = ctrl.run_move((0.0, 0.35), (0.0, 0.55), field={"b_c": 40.0}, jit=False)
    >>> r["x"].shape, ctrl.hyper_names[-1]
    ((240, 2), 'b_c')
    """

    def __init__(self, modules, ik=None, params=None, strategy=gating_mod.DEFAULT_STRATEGY,
                 plant=None, move=None, lam=None, sig2=None, z=None):
        if not modules:
            raise ValueError("a controller needs at least one module")
        self.modules = list(modules)
        self._ik = ik
        self._params = params or ControllerParams()
        self._strategy = gating_mod.get_strategy(strategy)
        self._plant = plant or Plant()
        self._move = move or MoveParams()
        if not isinstance(self._params, ControllerParams):
            raise ValueError(f"params must be a ControllerParams, got {self._params!r}")
        if not isinstance(self._plant, Plant):
            raise ValueError(f"plant must be a Plant, got {self._plant!r}")
        n = len(self.modules)
        lam = np.full(n, 1.0 / n) if lam is None else lam
        sig2 = np.ones(n) if sig2 is None else sig2
        z = self._strategy.initial_state(n) if z is None else z
        nz = self._strategy.n_state(n)
        if np.asarray(z).shape != (nz,):
            raise ValueError(f"z must have {nz} entries for strategy "
                             f"{self._strategy.name!r}, got shape {np.asarray(z).shape}")
        self._fns = {}
        self.state = ControllerState(W=tuple(m.id.W for m in self.modules),
                                     V=tuple(m.fd.W for m in self.modules),
                                     lam=lam, sig2=sig2, z=z)

    @property
    def params(self):
        """Learning constants (read-only)."""
        return self._params

    @property
    def strategy(self):
        """Gating strategy (read-only)."""
        return self._strategy

    @property
    def plant(self):
        """Arm and force field (read-only)."""
        return self._plant

    @property
    def move(self):
        """Move timing (read-only)."""
        return self._move

    @property
    def ik(self):
        """Inverse kinematic net, or None for the exact IK (read-only)."""
        return self._ik

    @property
    def arm_params(self):
        """The plant's arm parameters."""
        return self._plant.arm

    def replace(self, **changes):
        """A new controller with some constructor arguments changed (``params``,
        ``strategy``, ``plant``, ``move``, ``ik``, ``lam``, ``sig2``, ``z``); the modules
        are deep-copied, the rest is taken from this one."""
        args = {"ik": self.ik, "params": self.params, "strategy": self.strategy,
                "plant": self.plant, "move": self.move, "lam": self.lam,
                "sig2": self.sig2, "z": self.z}
        unknown = sorted(set(changes) - set(args))
        if unknown:
            raise TypeError(f"Controller.replace() got unexpected keyword(s) {unknown}")
        if "strategy" in changes and "z" not in changes:
            args["z"] = None   # another strategy starts from its own initial state
        args.update(changes)
        return Controller(copy.deepcopy(self.modules), **args)

    @property
    def n(self):
        """Number of modules."""
        return len(self.modules)

    @property
    def hyper_names(self):
        """Entries of the run-time hyper-parameter vector: :data:`HYPER`, ``observed``
        for a strategy that reads it (:attr:`Strategy.reads_observed
        <symmotor.control.gating.Strategy>`), then the plant's field parameters."""
        return self._hyper_keys + self.plant.field.names

    @property
    def _hyper_keys(self):
        return HYPER + (("observed",) if self.strategy.reads_observed else ())

    # -- the named state ------------------------------------------------------------------
    @property
    def state(self):
        """The :class:`ControllerState` (weights, lam, sig2, z); assign one to restore."""
        return ControllerState(W=tuple(m.id.W for m in self.modules),
                               V=tuple(m.fd.W for m in self.modules),
                               lam=self.lam, sig2=self.sig2, z=self.z)

    @state.setter
    def state(self, st):
        if not isinstance(st, ControllerState):
            raise ValueError(f"state must be a ControllerState, got {type(st).__name__}")
        if st.n_modules != self.n:
            raise ValueError(f"state holds {st.n_modules} modules, controller has {self.n}")
        for i, m in enumerate(self.modules):
            for name, net, w in (("W", m.id, st.W[i]), ("V", m.fd, st.V[i])):
                if w.shape != net.W.shape:
                    raise ValueError(f"state {name}{i} has shape {w.shape}, module {i} "
                                     f"needs {net.W.shape}")
        nz = self.strategy.n_state(self.n)
        if st.z.shape != (nz,):
            raise ValueError(f"state z has {st.z.size} entries, strategy "
                             f"{self.strategy.name!r} needs {nz}")
        for i, m in enumerate(self.modules):
            m.id.W, m.fd.W = st.W[i].copy(), st.V[i].copy()
        self.lam, self.sig2, self.z = st.lam.copy(), st.sig2.copy(), st.z.copy()

    # -- the equations ------------------------------------------------------------------
    def _ik_expr(self, xd, Wk):
        if self.ik is None:
            return arm_mod.ik(xd, self.arm_params)
        return self.ik.output(xd, Wk)

    def _activations(self, kind, inp):
        """One activation vector per module, computed once per distinct grid (modules of
        one controller normally share their grids, so the networks cost one kron)."""
        cache = {}
        for m in self.modules:
            grid = getattr(m, kind).grid
            if grid not in cache:
                cache[grid] = grid.activations(inp)
        return [cache[getattr(m, kind).grid] for m in self.modules]

    def command(self, q, dq, xd, Ws, lam, Wk, xd_dot=None):
        """Motor command (5.8): returns ``u, x, xdot, g_id`` (``x``, ``xdot``: the measured
        hand; ``g_id``: the inverse models' activations, one per module).

        ``xd_dot`` is the desired hand velocity at the same instant: the inverse nets'
        velocity input when ``params.id_velocity == "desired"`` (required then; unused
        otherwise, when the nets see the measured ``xdot``)."""
        p = self.arm_params
        x = arm_mod.fk(q, p)
        xdot = ca.mtimes(arm_mod.jacobian(q, p), dq)
        u, g_id = self.net_command(x, self._id_velocity(xdot, xd_dot), xd, Ws, lam, Wk)
        return u, x, xdot, g_id

    def _id_velocity(self, xdot, xd_dot):
        """The inverse nets' velocity input: ``xdot`` (measured) or ``xd_dot`` (desired),
        by ``params.id_velocity``."""
        if self.params.id_velocity == "measured":
            return xdot
        if xd_dot is None:
            raise ValueError("params.id_velocity='desired': the inverse nets' velocity "
                             "input is the desired hand velocity; pass xd_dot")
        return xd_dot

    def net_command(self, x, xdot, xd, Ws, lam, Wk):
        """Motor command (5.8) from the inverse nets' inputs: the hand position ``x``, its
        velocity ``xdot`` and the desired position ``xd``, ``u = psi_k(xd) + sum_i lam_i
        W_i g_id(x, xdot, xd)``; returns ``u, g_id``. :meth:`command` feeds it the arm's
        hand; an analysis may feed it other inputs (one held fixed, say) to cut a
        feedback path."""
        g_id = self._activations("id", ca.vertcat(x, xdot, xd))
        u = self._ik_expr(xd, Wk)
        for i in range(self.n):
            u = u + lam[i] * ca.mtimes(Ws[i], g_id[i])
        return u, g_id

    def arm_rhs(self, s, xd, Ws, lam, Wk, p_field, target, xd_dot=None):
        """Arm state derivative under the motor command: the plant (4.11) with its field
        at parameters ``p_field`` on the reach ``target = (start, goal)``; ``xd_dot``, the
        desired hand velocity, as in :meth:`command`.

        Returns ``(sdot, (u, x, xdot, g_id))``.
        """
        cmd = self.command(s[:2], s[2:], xd, Ws, lam, Wk, xd_dot)
        sdot = self.plant.rhs(s, cmd[0], p_field, target[:2], target[2:])[0]
        return sdot, cmd

    def split_hyper(self, hyper):
        """``(named, p_field)``: the :data:`HYPER` entries of a hyper vector by name, and
        the field's parameter vector."""
        keys = self._hyper_keys
        return dict(zip(keys, ca.vertsplit(hyper[:len(keys)]))), hyper[len(keys):]

    def learning_rates(self, s, xd, xdd_d, Ws, Vs, lam, sig2, z, Wk, hyper, target,
                       xd_dot=None):
        """Continuous-time rates of every learned quantity at one instant.

        Returns ``(dW, dV, dlam, dsig2, dz, diag)`` where ``dW[i] = (c, g)`` and
        ``dV[i] = (c, g)`` are rank-one rates ``c g^T`` (kept factored so that a step can
        apply them with one fused multiply-add): the inverse-model rule (feedback error
        (7.7, 8.4), or the distal teacher (7.6) by reverse AD through the forward models
        when ``params.id_rule == "distal"``), the gated forward rule (5.10, 8.7) and the
        gating strategy's rates (5.4-5.6; ``z`` is its own state), all as per-second rates whose Euler step over
        ``dt`` is the thesis's 5 ms update, and diagnostics ``[x, x_d, xdd, xdd_hat, u, xdot, sq_err]``
        (``sq_err``: each module's squared prediction error).
        ``xdd_d`` is the desired hand acceleration (used by the distal teacher only);
        ``target`` the reach's ``(start, goal)`` (for fields that depend on the path);
        ``xd_dot`` the desired hand velocity (the inverse nets' velocity input when
        ``params.id_velocity == "desired"``, see :meth:`command`). The diagnostics' ``xdot``
        and the forward nets' input are the measured hand velocity in either setting.
        """
        cp, p, dt = self.params, self.arm_params, self.move.dt
        h, p_field = self.split_hyper(hyper)
        q, dq = s[:2], s[2:]
        sdot, (u, x, xdot, g_id) = self.arm_rhs(s, xd, Ws, lam, Wk, p_field, target,
                                                xd_dot)
        xdd = arm_mod.hand_accel(q, dq, sdot[2:], p)
        fd_in = ca.vertcat(x, xdot, u)
        g_fd = self._activations("fd", fd_in)
        est = [ca.mtimes(Vs[i], g_fd[i]) for i in range(self.n)]
        blended = sum(lam[i] * est[i] for i in range(self.n))
        sq_err = ca.vertcat(*[ca.sumsqr(xdd - e) for e in est])
        obs = {"observed": h["observed"]} if "observed" in h else {}
        dlam, dsig2, dz = self.strategy.rates(lam, sig2, sq_err, z, h["cue"], **obs)
        gain = self.strategy.learning_gain(lam, z, sq_err, sig2, **obs)
        gain_fd = self.strategy.fd_learning_gain(lam, z, sq_err, sig2, gain, **obs)
        fd_error = self.strategy.fd_error or cp.fd_error
        pos_err = ca.norm_2(xd - x)
        if cp.id_rule == "feedback":
            u_err = self._ik_expr(xd, Wk) - self._ik_expr(x, Wk)
        else:  # (dxdd_hat/du)^T (xdd_d - xdd): one reverse sweep per forward model
            u_err = 0
            for i, m in enumerate(self.modules):
                adj = m.fd.activation_function.reverse(1)(fd_in, g_fd[i],
                                                          ca.mtimes(Vs[i].T, xdd_d - xdd))
                u_err = u_err + lam[i] * adj[4:6]
        dW, dV = [], []
        for i in range(self.n):
            li = ca.fmax(gain[i], 1e-12)
            r_id = step_size(pos_err, h["alpha_id"], h["tol_id"] / li, h["ramp_id"])
            dW.append((gain[i] * r_id / dt * u_err, g_id[i]))
            e = xdd - (blended if fd_error == "blended" else est[i])
            lf = li if gain_fd is gain else ca.fmax(gain_fd[i], 1e-12)
            r_fd = step_size(ca.norm_2(e), h["alpha_fd"], h["tol_fd"] / lf, h["ramp_fd"])
            dV.append((gain_fd[i] * r_fd / dt * e, g_fd[i]))
        diag = ca.vertcat(x, xd, xdd, blended, u, xdot)
        return dW, dV, h["gate_on"] * dlam, dsig2, h["gate_on"] * dz, ca.vertcat(diag, sq_err)

    # -- compiled functions ---------------------------------------------------------------
    def _symbols(self, kind=ca.MX):
        s = kind.sym("s", 4)
        Ws = [kind.sym(f"W{i}", *m.id.W.shape) for i, m in enumerate(self.modules)]
        Vs = [kind.sym(f"V{i}", *m.fd.W.shape) for i, m in enumerate(self.modules)]
        lam, sig2 = kind.sym("lam", self.n), kind.sym("sig2", self.n)
        z = kind.sym("z", self.strategy.n_state(self.n))
        Wk = kind.sym("Wk", *(self.ik.W.shape if self.ik is not None else (0, 0)))
        return s, Ws, Vs, lam, sig2, z, Wk

    def step_function(self):
        """``casadi.Function`` of one 5 ms step:
        (s, W..., V..., lam, sig2, z, t, target, Wk, hyper) -> (s', W'..., V'..., lam',
        sig2', z', diag)."""
        if "step" in self._fns:
            return self._fns["step"]
        mv, cp = self.move, self.params
        s, Ws, Vs, lam, sig2, z, Wk = self._symbols()
        t, target = ca.MX.sym("t"), ca.MX.sym("target", 4)
        hyper = ca.MX.sym("hyper", len(self.hyper_names))
        x0, xf = target[:2], target[2:]
        xd_of = lambda tt: min_jerk_expr(tt, x0, xf, mv.duration)[0]  # noqa: E731

        def xdv_of(tt):  # in the graph only when the inverse nets see it
            if cp.id_velocity == "measured":
                return None
            return min_jerk_expr(tt, x0, xf, mv.duration)[1]

        xdd_d = min_jerk_expr(t, x0, xf, mv.duration)[2]
        dW, dV, dlam, dsig2, dz, diag = self.learning_rates(s, xd_of(t), xdd_d, Ws, Vs, lam,
                                                            sig2, z, Wk, hyper, target,
                                                            xdv_of(t))
        dt = mv.dt
        Ws2 = [online_update(W, g, c, dt) for W, (c, g) in zip(Ws, dW)]
        Vs2 = [online_update(V, g, c, dt) for V, (c, g) in zip(Vs, dV)]
        # The strategy's own 5 ms update of lambda and z (an Euler step of the rates
        # unless it needs a simplex-preserving form); sigma^2 by Euler as in (5.6).
        sq_err = diag[N_DIAG:]
        h, p_field = self.split_hyper(hyper)
        obs = {"observed": h["observed"]} if "observed" in h else {}
        lam_s, _, z_s = self.strategy.step(lam, sig2, sq_err, z, h["cue"], dt, **obs)
        on = h["gate_on"]
        lam2, z2 = lam + on * (lam_s - lam), z + on * (z_s - z)
        sig2_2 = sig2 + dt * dsig2
        # RK4 for the arm with the updated weights and responsibilities.
        f = lambda ss, tt: self.arm_rhs(ss, xd_of(tt), Ws2, lam2, Wk, p_field,  # noqa: E731
                                        target, xdv_of(tt))[0]
        sk = rk4(f, s, t, dt / cp.substeps, cp.substeps)
        ins = [s, *Ws, *Vs, lam, sig2, z, t, target, Wk, hyper]
        outs = [sk, *Ws2, *Vs2, lam2, sig2_2, z2, ca.vertcat(diag[:N_DIAG], lam)]
        names_in = ["s", *[f"W{i}" for i in range(self.n)], *[f"V{i}" for i in range(self.n)],
                    "lam", "sig2", "z", "t", "target", "Wk", "hyper"]
        names_out = [n + "_next" for n in names_in[:4 + 2 * self.n]] + ["diag"]
        fn = ca.Function("controller_step", ins, outs, names_in, names_out)
        self._fns["step"] = fn
        return fn

    @staticmethod
    def kernel_jit():
        """The :meth:`move_function` back end of the reaches by default: ``"fast"`` or
        ``"kernel"`` (the reference), per :func:`~symmotor.kernel.build.kernel_mode`."""
        return "fast" if kernel_mode() == "fast" else "kernel"

    def move_function(self, jit=True):
        """One whole reach (``move.n_steps`` steps from t = 0) as one Function:
        (s0, W..., V..., lam, sig2, z, target, Wk, hyper) -> (s, W..., V..., lam, sig2, z,
        diag)
        with ``diag`` of shape (N_DIAG + n, n_steps). The step is called in an unrolled MX
        graph, so generated code reuses its buffers instead of storing every intermediate
        weight matrix; compiled (cached) unless ``jit=False``. ``jit="kernel"`` returns
        a callable with the same inputs and outputs that runs the step in one C loop with
        the weights updated in place (:class:`symmotor.kernel.inplace.InplaceKernel`, built
        from :meth:`step_function`; identical results, falls back to ``jit=False`` without
        a compiler). ``jit="fast"`` is the same loop in the kernel's fast mode (sums
        reassociated and vectorised; results differ from the others in the last bits)."""
        key = ("move", jit)
        if jit in ("kernel", "fast") and key not in self._fns:
            from symmotor.kernel.inplace import inplace_kernel
            mode = "reference" if jit == "kernel" else "fast"
            kernel = inplace_kernel(self.step_function(), self.move.dt, self.move.n_steps,
                                    mode=mode)
            self._fns[key] = kernel if kernel is not None else self.move_function(jit=False)
        if key not in self._fns:
            step = self.step_function()
            s, Ws, Vs, lam, sig2, z, Wk = self._symbols()
            target = ca.MX.sym("target", 4)
            hyper = ca.MX.sym("hyper", len(self.hyper_names))
            state = [s, *Ws, *Vs, lam, sig2, z]
            diags = []
            for k in range(self.move.n_steps):
                out = step(*state, k * self.move.dt, target, Wk, hyper)
                state, d = list(out[:-1]), out[-1]
                diags.append(d)
            ins = [s, *Ws, *Vs, lam, sig2, z, target, Wk, hyper]
            names = step.name_in()
            names_in = [n for n in names if n != "t"]
            names_out = [n + "_final" for n in names[:len(state)]] + ["diag"]
            fn = ca.Function("controller_move", ins, [*state, ca.horzcat(*diags)],
                             names_in, names_out)
            self._fns[key] = compiled(fn) if jit else fn
        return self._fns[key]

    # -- numeric driver -------------------------------------------------------------------
    def hyper(self, field=None, learn=True, gate=None, cue=0.0, observed=True):
        """Run-time hyper-parameter vector in the order of :attr:`hyper_names`.

        Parameters
        ----------
        field : dict, optional
            Field parameter values by name (the field's defaults for the others); unknown
            names raise ``ValueError``.
        learn : bool
            Weight learning on.
        gate : bool, optional
            Responsibility dynamics on (default: same as ``learn``).
        cue : float
            Context cue for cued gating strategies (0: no cue).
        observed : bool
            Whether the hand's state feedback measures the perturbation (False on
            error-clamp trials); only a strategy that reads it
            (:attr:`Strategy.reads_observed <symmotor.control.gating.Strategy>`) has the
            entry.
        """
        cp = self.params
        on = 1.0 if learn else 0.0
        gate = learn if gate is None else gate
        if field is not None and not isinstance(field, dict):
            raise ValueError(f"field must be a dict of parameter values by name "
                             f"{self.plant.field.names}, got {field!r}")
        p_field = self.plant.values(**(field or {}))
        obs = [1.0 if observed else 0.0] if self.strategy.reads_observed else []
        return np.array([on * cp.alpha_id, on * cp.alpha_fd, cp.tol_id, cp.ramp_id,
                         cp.tol_fd, cp.ramp_fd, 1.0 if gate else 0.0, cue, *obs,
                         *np.ravel(p_field).tolist()], dtype=float)

    def _divergence(self, goal, args, out):
        """The message of :meth:`run_move` for a move that left the finite numbers: the
        quantity that left its range first, the step, and the parameters that set it.

        The move is replayed step by step (interpreted) from the same inputs; a quantity
        is out of range when it is non-finite or larger than ``_RANGE``, where its square
        overflows (an error norm, the gating's input). The arm leaving its range is
        blamed on a step size when the replay with that learning switched off stays in
        range, on the field otherwise. The compiled run's diagnostics are the fallback
        of the replay."""
        n, dt, steps, cp = self.n, self.move.dt, self.move.n_steps, self.params
        labels = ["arm state", *[f"W{i}" for i in range(n)], *[f"V{i}" for i in range(n)],
                  "lambda", "sigma^2", "z"]
        rows = [("u", DIAG["u"]), ("xdd", DIAG["xdd"]), ("xdd_hat", DIAG["xdd_hat"]),
                ("x", DIAG["x"]), ("xdot", DIAG["xdot"])]
        # computation order within a step: hand, command, arm, forward models, gating,
        # learning, the arm integrated over the step
        order = ["x", "xdot", "u", "xdd", "xdd_hat", "lambda", "sigma^2", "z",
                 *labels[1:1 + 2 * n], "arm state"]

        def largest(v):
            v = np.abs(np.asarray(v, dtype=float))
            return float("nan") if np.isnan(v).any() else float(v.max(initial=0.0))

        def out_of_range(values):
            return any(not largest(v) <= _RANGE for v in values.values())

        def culprits(values):
            # at the step that left the range: everything beyond the square root of the
            # range (sigma^2, a square itself, beyond the range), in computation order -
            # a variance that follows a huge error is not the cause
            limit = {k: _RANGE if k == "sigma^2" else _RANGE ** 0.5 for k in values}
            return sorted((k for k, v in values.items() if not largest(v) <= limit[k]),
                          key=order.index)

        def replay(hyper):
            """``(step, out-of-range names, values, largest the step before)`` of the
            first step with a quantity out of range, or None if the move stays in range."""
            step = self.step_function()
            state, (target, Wk) = list(args[:4 + 2 * n]), args[-3:-1]
            prev = {}
            for k in range(steps):
                res = [np.asarray(o, dtype=float) for o in
                       step(*state, k * dt, target, Wk, hyper)]
                values = {name: res[-1][r] for name, r in rows}
                values.update(zip(labels, res[:-1]))
                if out_of_range(values):
                    return k, culprits(values), values, prev
                prev = {name: largest(v) for name, v in values.items()}
                state = res[:-1]
            return None

        hyper = np.asarray(args[-1], dtype=float)
        try:
            found = replay(hyper)
        except Exception:  # noqa: BLE001 - the replay only refines the message
            found = None
        if found is None:   # the compiled run's record: per step, then the final outputs
            diag = out[-1]
            cols = np.flatnonzero(~(np.abs(diag) <= _RANGE).all(axis=0))
            if cols.size:
                k = int(cols[0])
                values = {name: diag[r, k] for name, r in rows}
                values["lambda"] = diag[N_DIAG:, k]
                prev = {name: largest(diag[r, k - 1]) for name, r in rows} if k else {}
                found = k, culprits(values), values, prev
            else:
                values = dict(zip(labels, out[:-1]))
                found = None, culprits(values), values, {}
        k, wrong, values, prev = found
        first = wrong[0] if wrong else "the state"
        size = largest(values.get(first, np.nan))
        left = "became non-finite" if not np.isfinite(size) else f"reached {size:.3g}"
        where = (f"at step {k} of {steps} (t = {k * dt:.3f} s)" if k is not None
                 else "by the end of the move")
        grew = f", largest |{first}| the step before {prev[first]:.3g}" \
            if first in prev else ""
        also = f" (then {', '.join(wrong[1:])})" if len(wrong) > 1 else ""
        field = dict(zip(self.plant.field.names, hyper[len(self._hyper_keys):]))
        field_s = ", ".join(f"{a}={float(b):g}" for a, b in field.items()) or "none"
        inverse = f"alpha_id={cp.alpha_id} (tol_id={cp.tol_id}, ramp_id={cp.ramp_id})"
        forward = f"alpha_fd={cp.alpha_fd} (tol_fd={cp.tol_fd}, ramp_fd={cp.ramp_fd})"
        if first in ("lambda", "sigma^2", "z"):
            defaults = gating_mod.GatingParams()
            changed = [f"{a}={b!r}" for a, b in self.strategy.constants().items()
                       if getattr(defaults, a, object()) != b]
            cause = (f"the gating constants of {type(self.strategy).__name__}"
                     + (f", changed: {', '.join(changed)}" if changed else "")
                     + f" (all: {self.strategy!r})")
        elif first.startswith("W") or first == "u":
            cause = f"the inverse models' learning, {inverse}"
        elif first.startswith("V") or first == "xdd_hat":
            cause = f"the forward models' learning, {forward}"
        else:  # the arm: which learning, switched off, keeps the move finite?
            cause = None
            for name, text in (("alpha_id", inverse), ("alpha_fd", forward)):
                h = hyper.copy()
                h[HYPER.index(name)] = 0.0
                try:
                    if hyper[HYPER.index(name)] != 0 and replay(h) is None:
                        cause = (f"the {'inverse' if name == 'alpha_id' else 'forward'} "
                                 f"models' learning, {text} (the move stays in range with "
                                 f"{name}=0)")
                        break
                except Exception:  # noqa: BLE001
                    pass
            if cause is None:
                cause = (f"the arm in its field with the learning switched off as well: "
                         f"field values {field_s}, substeps={cp.substeps}")
        return (f"controller diverged in a move to {list(map(float, goal))}: {first} "
                f"{left} {where}{grew}{also}; it is set by {cause}")

    def run_move(self, start, goal, field=None, learn=True, gate=None, cue=0.0,
                 jit=None, observed=True):
        """Simulate one reach from rest at ``start`` to ``goal`` and apply the learning.

        ``field`` holds the field's parameter values by name (its defaults otherwise),
        ``learn`` switches weight learning, ``gate`` the responsibility dynamics (default:
        as ``learn``), ``cue`` is the context cue, ``observed`` whether the state
        feedback measures the perturbation (:meth:`hyper`), ``jit`` the back end of
        :meth:`move_function` (default :meth:`kernel_jit`, the in-place compiled loop in
        the mode of :func:`~symmotor.kernel.build.kernel_mode`: ``"fast"``, the loop with
        reassociated, vectorised sums, within 1e-9 m of the others over the benchmark's
        reaches, or ``"kernel"``, bit-identical to the interpreted step; ``True``: the
        compiled unrolled move; ``False``: interpreted; all but ``"fast"`` give the same
        numbers).
        Updates the modules' weights, ``lam``, ``sig2`` and ``z`` in place (those that
        evolve) and returns a dict of per-step arrays: ``t``, ``x``, ``xd``, ``xdd``,
        ``xdd_hat``, ``u``, ``xdot``, ``lam`` (each (n_steps, k)). Network inputs that
        leave their domain are counted in each net's ``stats`` (never clipped). A move
        whose state, weights, responsibilities, variances or diagnostics leave the finite
        range raises ``FloatingPointError`` naming the quantity, the step and the
        parameters that set it (nothing of the move is kept).
        """
        args = self._move_args([m.id.W for m in self.modules], [m.fd.W for m in self.modules],
                               self.lam, self.sig2, self.z, start, goal, field, learn, gate,
                               cue, observed)
        f = self.move_function(jit=self.kernel_jit() if jit is None else jit)
        out = self._move_outputs(f(*args), goal, args)
        n = self.n  # outputs: s, W_1..W_n, V_1..V_n, lam, sig2, z, diag
        if learn:
            for i, m in enumerate(self.modules):
                m.id.W, m.fd.W = out[1 + i], out[1 + n + i]
        if learn or gate:
            self.lam, self.sig2, self.z = (o.ravel() for o in out[1 + 2 * n:4 + 2 * n])
        diag = out[-1]
        for kind, rows in _NET_INPUTS.items():  # inputs outside a net's domain: counted,
            u, masks = diag[rows].T, {}          # not clipped (once per distinct grid)
            if kind == "id" and self.params.id_velocity == "desired":
                u = u.copy()   # the inverse nets saw the desired velocity
                u[:, 2:4] = min_jerk(np.arange(self.move.n_steps) * self.move.dt, start,
                                     goal, self.move.duration)[1]
            for m in self.modules:
                net = getattr(m, kind)
                if net.grid not in masks:
                    masks[net.grid] = net.grid.outside(u)
                net.stats.record(net.grid, u, mask=masks[net.grid])
        if self.ik is not None:  # the hand and the desired hand, each a point of its input
            self.ik.stats.record(self.ik.grid, np.vstack([diag[DIAG["x"]].T,
                                                          diag[DIAG["xd"]].T]))
        return self._move_record(diag)

    def run_moves(self, states, starts, goals, fields=None, learn=True, gate=None,
                  cue=0.0, jit=None, observed=True):
        """One reach for each of several independent controller states, in one call of the
        compiled kernel (:meth:`InplaceKernel.batch
        <symmotor.kernel.inplace.InplaceKernel.batch>`): the batched form for sweeps over
        seeds, targets or field values.

        Each reach is the one :meth:`run_move` would simulate from that state (the same
        numbers). The controller's own state is left as it is, and inputs outside a
        network's domain are not counted in its ``stats``.

        Parameters
        ----------
        states : sequence of ControllerState
            One state per reach.
        starts, goals : sequence of array-like
            Hand start and goal of each reach (2,).
        fields : sequence of dict, optional
            Field parameter values of each reach (the field's defaults when omitted).
        learn, gate, cue, observed
            As in :meth:`run_move`, for every reach.
        jit : {"fast", "kernel"}, optional
            The kernel's mode (default :meth:`kernel_jit`).

        Returns
        -------
        new_states : list of ControllerState
            The states after each reach.
        runs : list of dict
            The per-step records of each reach, as :meth:`run_move` returns them.

        Raises
        ------
        ValueError
            When the sequences differ in length, or without a C compiler (the kernel is
            needed).
        FloatingPointError
            When a reach leaves the finite range (naming it, as :meth:`run_move` does).
        """
        fields = [None] * len(states) if fields is None else list(fields)
        if not len(states) == len(starts) == len(goals) == len(fields):
            raise ValueError(f"states, starts, goals and fields must have one length, got "
                             f"{len(states)}, {len(starts)}, {len(goals)}, {len(fields)}")
        args = [self._move_args(st.W, st.V, st.lam, st.sig2, st.z, a, b, fld, learn, gate,
                                cue, observed) for st, a, b, fld in zip(states, starts, goals, fields)]
        f = self.move_function(jit=self.kernel_jit() if jit is None else jit)
        if not hasattr(f, "batch"):
            raise ValueError("run_moves needs the compiled kernel (a C compiler; "
                             "SYMMOTOR_NO_JIT unset)")
        outs = f.batch(args)
        n, new_states, runs = self.n, [], []
        for st, a, goal, out in zip(states, args, goals, outs):
            out = self._move_outputs(out, goal, a)
            W = tuple(out[1 + i] for i in range(n)) if learn else st.W
            V = tuple(out[1 + n + i] for i in range(n)) if learn else st.V
            lam, sig2, z = ((o.ravel() for o in out[1 + 2 * n:4 + 2 * n]) if learn or gate
                            else (st.lam, st.sig2, st.z))
            new_states.append(ControllerState(W=W, V=V, lam=lam, sig2=sig2, z=z))
            runs.append(self._move_record(out[-1]))
        return new_states, runs

    def _move_args(self, W, V, lam, sig2, z, start, goal, field, learn, gate, cue,
                   observed=True):
        """Inputs of the move Function for a reach from ``start`` to ``goal`` (checked
        for reach) with weights ``W``, ``V`` and ``lam``, ``sig2``, ``z``."""
        if "arm" not in self._fns:  # building Arm's Functions costs ~5 ms: once
            arm = self._fns["arm"] = Arm(self.arm_params)
            # reach checks and the start's angles, per point (a failed check is not kept)
            self._fns["ik"] = functools.lru_cache(maxsize=1024)(
                lambda x, y: tuple(arm.ik(np.array([x, y]))))
            self._fns["reach"] = functools.lru_cache(maxsize=1024)(
                lambda x, y: arm.check_reach(np.array([x, y])))
        start = _point_key(start, "start")
        s0 = np.array(self._fns["ik"](*start) + (0.0, 0.0))
        goal = _point_key(goal, "goal")
        self._fns["reach"](*goal)
        Wk = self.ik.W if self.ik is not None else np.zeros((0, 0))
        ends = np.array(start + goal)
        return [s0, *W, *V, lam, sig2, z, ends, Wk,
                self.hyper(field, learn, gate, cue, observed)]

    def _move_outputs(self, out, goal, args):
        """The move Function's outputs as float arrays; ``FloatingPointError`` when one
        leaves the finite range (NaN fails the comparison)."""
        out = [np.asarray(o, dtype=float) for o in out]
        every = np.concatenate([o.ravel() for o in out])  # one reduction for all of them
        if every.size and not np.abs(every).max() <= _RANGE:
            raise FloatingPointError(self._divergence(goal, args, out))
        return out

    def _move_record(self, diag):
        """The per-step records of a move from its ``diag`` output."""
        d = diag.T
        r = {name: d[:, rows] for name, rows in DIAG.items()}
        r["t"] = np.arange(self.move.n_steps) * self.move.dt
        r["lam"] = d[:, N_DIAG:]
        return r
