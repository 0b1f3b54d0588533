"""The coupled state equations of chapter 8 (8.1)-(8.9) for N modules, one CasADi Function.

The state is packed with a named :class:`StateLayout`
``[arm (theta, theta-dot) | w_1..w_N | v_1..v_N | lambda_1..lambda_N | sigma2_1..sigma2_N
| z]`` (``z``: the gating strategy's own state, empty for the thesis's soft-max)
(inverse-model weights ``w_i``, forward-model weights ``v_i``, each ``vec(W)`` in
column-major order). The right-hand side is assembled from
:meth:`symmotor.control.controller.Controller.learning_rates` and ``arm_rhs``, the same expressions
the 5 ms controller steps with, so simulation and analysis share one copy of every
equation. Boundary layers are those of the controller's hyper-parameter vector: pass
``tol = 0`` to analyse the continuous form without them.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from symmotor.control.controller import Controller

__all__ = ["StateLayout", "coupled_function"]


@dataclass(frozen=True)
class StateLayout:
    """Named slices of the packed coupled state.

    Parameters
    ----------
    n_modules : int
        Number of modules N.
    id_size, fd_size : int
        Number of weights of one inverse / forward model (2 x nodes).
    z_size : int
        Size of the gating strategy's own state.
    """

    n_modules: int
    id_size: int
    fd_size: int
    z_size: int = 0

    @classmethod
    def of(cls, ctrl: Controller):
        """The layout of a controller's coupled state."""
        return cls(ctrl.n, ctrl.modules[0].id.W.size, ctrl.modules[0].fd.W.size,
                   ctrl.strategy.n_state(ctrl.n))

    @property
    def blocks(self):
        """Ordered dict of block name -> slice: ``arm``, ``w1``.., ``v1``.., ``lambda``,
        ``sigma2``, ``z``."""
        out, k = {"arm": slice(0, 4)}, 4
        for kind, size in (("w", self.id_size), ("v", self.fd_size)):
            for i in range(self.n_modules):
                out[f"{kind}{i + 1}"] = slice(k, k + size)
                k += size
        out["lambda"] = slice(k, k + self.n_modules)
        out["sigma2"] = slice(k + self.n_modules, k + 2 * self.n_modules)
        out["z"] = slice(k + 2 * self.n_modules, k + 2 * self.n_modules + self.z_size)
        return out

    @property
    def size(self):
        """Dimension of the packed state."""
        return 4 + self.n_modules * (self.id_size + self.fd_size + 2) + self.z_size

    def pack(self, ctrl: Controller, arm_state):
        """Packed state of ``ctrl``'s current weights, lambda, sigma^2 and ``arm_state``."""
        parts = [np.asarray(arm_state, float).ravel()]
        parts += [m.id.W.ravel(order="F") for m in ctrl.modules]
        parts += [m.fd.W.ravel(order="F") for m in ctrl.modules]
        return np.concatenate(parts + [ctrl.lam, ctrl.sig2, ctrl.z])

    def unpack(self, X, ctrl: Controller):
        """Split ``X`` into ``(arm, [W_i], [V_i], lam, sig2, z)`` with the controller's shapes
        (works for numpy arrays and CasADi symbols)."""
        b = self.blocks
        n = self.n_modules
        W = [ca.reshape(X[b[f"w{i + 1}"]], *ctrl.modules[i].id.W.shape) for i in range(n)]
        V = [ca.reshape(X[b[f"v{i + 1}"]], *ctrl.modules[i].fd.W.shape) for i in range(n)]
        return X[b["arm"]], W, V, X[b["lambda"]], X[b["sigma2"]], X[b["z"]]


def coupled_function(ctrl: Controller, frozen=()):
    """The coupled system ``Xdot = F(X, x_d, xdd_d, Wk, hyper, target)`` of (8.1)-(8.9) as a
    Function.

    Parameters
    ----------
    ctrl : Controller
        Supplies the arm, the networks' grids, the inverse kinematic model and the gating
        strategy (its current weights are not used: they are the state).
    frozen : iterable of str
        Block names of :attr:`StateLayout.blocks` whose derivative is set to zero (e.g.
        ``("w1", "w2", "v1", "v2")`` to analyse the gating with weights fixed, or
        ``("arm",)`` to analyse learning with the arm held).

    Returns
    -------
    F : casadi.Function
        ``(X, xd, xdd_d, Wk, hyper, target) -> Xdot`` (``xdd_d``, the desired hand
        acceleration, matters for the distal teacher only); ``hyper`` in the order of
        :attr:`~symmotor.control.controller.Controller.hyper_names`; ``target`` the reach's
        ``(start, goal)``, seen only by fields that depend on the path. With
        ``ctrl.params.id_velocity == "desired"`` a seventh input ``xd_dot``, the desired
        hand velocity the inverse nets see, follows ``target`` (zero for a constant
        ``xd``).
    layout : StateLayout
    """
    layout = StateLayout.of(ctrl)
    blocks = layout.blocks
    unknown = set(frozen) - set(blocks)
    if unknown:
        raise ValueError(f"unknown block(s) {sorted(unknown)}; blocks: {list(blocks)}")
    X = ca.MX.sym("X", layout.size)
    xd, xdd_d = ca.MX.sym("xd", 2), ca.MX.sym("xdd_d", 2)
    hyper = ca.MX.sym("hyper", len(ctrl.hyper_names))
    target = ca.MX.sym("target", 4)
    Wk = ca.MX.sym("Wk", *(ctrl.ik.W.shape if ctrl.ik is not None else (0, 0)))
    desired = ctrl.params.id_velocity == "desired"
    xd_dot = ca.MX.sym("xd_dot", 2) if desired else None
    s, Ws, Vs, lam, sig2, z = layout.unpack(X, ctrl)
    dW, dV, dlam, dsig2, dz, _ = ctrl.learning_rates(s, xd, xdd_d, Ws, Vs, lam, sig2, z, Wk,
                                                     hyper, target, xd_dot)
    sdot, _ = ctrl.arm_rhs(s, xd, Ws, lam, Wk, ctrl.split_hyper(hyper)[1], target, xd_dot)
    parts = {"arm": sdot, "lambda": dlam, "sigma2": dsig2, "z": dz}
    for i in range(ctrl.n):
        parts[f"w{i + 1}"] = ca.vec(ca.mtimes(dW[i][0], dW[i][1].T))
        parts[f"v{i + 1}"] = ca.vec(ca.mtimes(dV[i][0], dV[i][1].T))
    Xdot = ca.vertcat(*[0 * parts[name] if name in frozen else parts[name]
                        for name in blocks])
    extra = [xd_dot] if desired else []
    F = ca.Function("coupled", [X, xd, xdd_d, Wk, hyper, target, *extra], [Xdot],
                    ["X", "xd", "xdd_d", "Wk", "hyper", "target", *(["xd_dot"] * desired)],
                    ["Xdot"])
    return F, layout
