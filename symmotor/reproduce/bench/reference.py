"""The benchmark's reference implementation of the controller's 5 ms step: plain numpy,
vectorised over nodes, timed beside the compiled kernel and compared with it."""
from __future__ import annotations

import numpy as np

from symmotor.control.controller import Controller
from symmotor.model.simulate import rk4

__all__ = ["NumpyReference"]


class NumpyReference:
    """The benchmark's reference implementation: the controller's 5 ms step in plain
    numpy, vectorised over nodes (no Python loop per node), with the same RK4 stages.

    This is deliberately a second, hand-written copy of the step equations of
    :meth:`symmotor.control.controller.Controller.step_function` (5.1-5.10, 7.7, 8.4, the arm
    (4.3)-(4.11)), used only to time a fair numpy implementation and to cross-check the
    compiled path. It supports what the benchmark runs: the ``softmax`` and ``fixed``
    gating strategies and feedback-error learning.

    Parameters
    ----------
    ctrl : Controller
        Controller whose parameters, grids, arm, move timing and inverse kinematic net
        are used.
    """

    def __init__(self, ctrl: Controller):
        if ctrl.strategy.name not in ("softmax", "fixed"):
            raise ValueError(f"NumpyReference supports the softmax and fixed strategies, "
                             f"not {ctrl.strategy.name!r}")
        if ctrl.params.id_rule != "feedback":
            raise ValueError("NumpyReference implements feedback-error learning only")
        if ctrl.params.id_velocity != "measured":
            raise ValueError(f"NumpyReference implements the inverse nets on the measured "
                             f"hand velocity only, not id_velocity="
                             f"{ctrl.params.id_velocity!r}")
        if ctrl.plant.field.names != ("b_c",):
            raise ValueError("NumpyReference implements the curl field only, not "
                             f"{ctrl.plant.field.name!r}")
        self.ctrl = ctrl
        self.p = ctrl.arm_params
        self.softmax = ctrl.strategy.name == "softmax"
        self.fd_error = ctrl.strategy.fd_error or ctrl.params.fd_error
        self.fd_grid = ctrl.modules[0].fd.grid
        self.id_grid = ctrl.modules[0].id.grid
        for m in ctrl.modules:
            if m.fd.grid != self.fd_grid or m.id.grid != self.id_grid:
                raise ValueError("NumpyReference needs modules sharing their grids")
        self.ik_grid = ctrl.ik.grid if ctrl.ik is not None else None
        self.K, self.B = np.asarray(self.p.K, float), np.asarray(self.p.B, float)
        self._axes = {}

    # networks ---------------------------------------------------------------------------
    def _act(self, grid, u):
        """Separable Gaussian activations (3.3): the 1-D Gaussians of every input in one
        array operation, then their outer products."""
        key = id(grid)
        if key not in self._axes:
            n = max(grid.nodes)
            c = np.full((grid.n_in, n), np.inf)  # exp(-inf) = 0 pads unequal axes
            for k, nk in enumerate(grid.nodes):
                c[k, :nk] = np.arange(nk)
            self._axes[key] = (np.array(grid.lower), 1.0 / grid.delta, c, grid.width,
                               grid.nodes, grid)  # (holding grid keeps its id unique)
        lower, inv_delta, c, width, nodes, _ = self._axes[key]
        z = (u - lower) * inv_delta
        G = np.exp(-(z[:, None] - c) ** 2 / width)
        g = G[0, :nodes[0]]
        for k in range(1, len(nodes)):
            g = np.multiply.outer(g, G[k, :nodes[k]]).ravel()
        return g

    def _ik(self, x, Wk):
        if self.ik_grid is not None:
            return Wk @ self._act(self.ik_grid, x)
        p = self.p
        c2 = (x[0] ** 2 + x[1] ** 2 - p.l1 ** 2 - p.l2 ** 2) / (2 * p.l1 * p.l2)
        q2 = np.arccos(c2)
        q1 = np.arctan2(x[1], x[0]) - np.arctan2(p.l2 * np.sin(q2), p.l1 + p.l2 * np.cos(q2))
        return np.array([q1, q2])

    # arm --------------------------------------------------------------------------------
    def _kin(self, q, dq):
        p = self.p
        s1, c1 = np.sin(q[0]), np.cos(q[0])
        s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        x = np.array([p.l1 * c1 + p.l2 * c12, p.l1 * s1 + p.l2 * s12])
        J = np.array([[-p.l1 * s1 - p.l2 * s12, -p.l2 * s12],
                      [p.l1 * c1 + p.l2 * c12, p.l2 * c12]])
        return x, J, J @ dq

    def _accel(self, q, dq, u, force, J):
        p = self.p
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        h11 = (p.m1 * p.l1cm ** 2 + p.m2 * (p.l1 ** 2 + p.l2cm ** 2 + 2 * p.l1 * p.l2cm * c2)
               + p.I1 + p.I2)
        h12 = p.m2 * (p.l2cm ** 2 + p.l1 * p.l2cm * c2) + p.I2
        h22 = p.m2 * p.l2cm ** 2 + p.I2
        h = p.m2 * p.l1 * p.l2cm * s2
        cdq = np.array([-h * dq[1] * dq[0] - h * (dq[0] + dq[1]) * dq[1], h * dq[0] * dq[0]])
        tau = self.K @ (u - q) - self.B @ dq + J.T @ force - cdq
        det = h11 * h22 - h12 * h12
        return np.array([h22 * tau[0] - h12 * tau[1], -h12 * tau[0] + h11 * tau[1]]) / det

    def _arm_rhs(self, s, xd, Ws, lam, Wk, b_c):
        q, dq = s[:2], s[2:]
        x, J, xdot = self._kin(q, dq)
        g_id = self._act(self.id_grid, np.concatenate((x, xdot, xd)))
        u = self._ik(xd, Wk)
        for i, W in enumerate(Ws):
            u = u + lam[i] * (W @ g_id)
        force = b_c * np.array([-xdot[1], xdot[0]])
        return np.concatenate((dq, self._accel(q, dq, u, force, J))), u, x, xdot, J, g_id

    # learning ---------------------------------------------------------------------------
    @staticmethod
    def _step_size(err, alpha, tol, ramp):
        if ramp > 0:
            s = min(max((err - tol) / ramp, 0.0), 1.0)
            return alpha * s * s * (3 - 2 * s)
        return 0.0 if err < tol else alpha

    def _min_jerk(self, t, x0, xf):
        T = self.ctrl.move.duration
        s = min(max(t / T, 0.0), 1.0)
        return x0 + (xf - x0) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)

    def step(self, k, s, Ws, Vs, lam, sig2, target, Wk, h):
        """One 5 ms step at ``t = k dt``; updates ``Ws``/``Vs`` in place and returns
        ``(s', lam', sig2', diag)``.

        Parameters
        ----------
        k : int
            Step index within the reach.
        s : ndarray
            Arm state (q1, q2, dq1, dq2).
        Ws, Vs : list of ndarray
            Inverse and forward model weights, (2, n_nodes) each.
        lam, sig2 : ndarray
            Responsibilities and variances.
        target : ndarray
            Start and goal of the reach (4,).
        Wk : ndarray
            Inverse kinematic net weights.
        h : dict
            Hyper-parameters by name (:attr:`Controller.hyper_names`).
        """
        c, p, dt = self.ctrl, self.p, self.ctrl.move.dt
        gp = c.strategy.params
        t = k * dt
        x0, xf = target[:2], target[2:]
        xd = self._min_jerk(t, x0, xf)
        q, dq = s[:2], s[2:]
        sdot, u, x, xdot, J, g_id = self._arm_rhs(s, xd, Ws, lam, Wk, h["b_c"])
        s1, c1 = np.sin(q[0]), np.cos(q[0])
        s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        w1, w12 = dq[0], dq[0] + dq[1]
        Jdot = np.array([[-p.l1 * c1 * w1 - p.l2 * c12 * w12, -p.l2 * c12 * w12],
                         [-p.l1 * s1 * w1 - p.l2 * s12 * w12, -p.l2 * s12 * w12]])
        xdd = Jdot @ dq + J @ sdot[2:]
        g_fd = self._act(self.fd_grid, np.concatenate((x, xdot, u)))
        est = [V @ g_fd for V in Vs]
        blended = sum(lam[i] * est[i] for i in range(len(Vs)))
        sq_err = np.array([np.sum((xdd - e) ** 2) for e in est])
        if self.softmax:
            a = -sq_err / sig2
            w = np.exp(a - a.max())
            dlam = (-lam + w / w.sum()) / gp.tau_lambda
        else:
            dlam = 0 * lam
        dsig2 = lam / gp.tau_sigma * (-sig2 + gp.variance_alpha * sq_err)
        pos_err = np.linalg.norm(xd - x)
        u_err = self._ik(xd, Wk) - self._ik(x, Wk)
        for i in range(len(Ws)):
            li = max(lam[i], 1e-12)
            r_id = self._step_size(pos_err, h["alpha_id"], h["tol_id"] / li, h["ramp_id"])
            e = xdd - (blended if self.fd_error == "blended" else est[i])
            r_fd = self._step_size(np.linalg.norm(e), h["alpha_fd"], h["tol_fd"] / li,
                                   h["ramp_fd"])
            Ws[i] += dt * np.outer(lam[i] * r_id / dt * u_err, g_id)
            Vs[i] += dt * np.outer(lam[i] * r_fd / dt * e, g_fd)
        lam2 = lam + h["gate_on"] * ((lam + dt * dlam) - lam)
        sig2_2 = sig2 + dt * dsig2
        hs = dt / c.params.substeps
        f = lambda ss, tt: self._arm_rhs(ss, self._min_jerk(tt, x0, xf), Ws, lam2, Wk,  # noqa
                                         h["b_c"])[0]
        sk = rk4(f, s, t, hs, c.params.substeps)
        return sk, lam2, sig2_2, np.concatenate((x, xd, xdd, blended, u, lam))

    def move(self, s0, Ws, Vs, lam, sig2, target, Wk, hyper):
        """One reach of ``move.n_steps`` steps; same arguments and outputs as the
        controller's move function (``z`` omitted): ``(s, Ws, Vs, lam, sig2, diag)``
        with ``diag`` of shape (10 + n, n_steps). ``Ws``/``Vs`` are copied.

        Parameters
        ----------
        s0 : array-like
            Initial arm state.
        Ws, Vs : list of array-like
            Inverse and forward model weights.
        lam, sig2 : array-like
            Responsibilities and variances.
        target : array-like
            Start and goal (4,).
        Wk : array-like
            Inverse kinematic net weights.
        hyper : array-like
            Hyper-parameter vector (:meth:`Controller.hyper`).
        """
        h = dict(zip(self.ctrl.hyper_names, np.asarray(hyper, float)))
        Ws = [np.array(W, float) for W in Ws]
        Vs = [np.array(V, float) for V in Vs]
        s, lam, sig2 = (np.array(a, float).ravel() for a in (s0, lam, sig2))
        target, Wk = np.asarray(target, float).ravel(), np.asarray(Wk, float)
        diags = []
        for k in range(self.ctrl.move.n_steps):
            s, lam, sig2, d = self.step(k, s, Ws, Vs, lam, sig2, target, Wk, h)
            diags.append(d)
        return s, Ws, Vs, lam, sig2, np.array(diags).T

