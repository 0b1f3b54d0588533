"""The cost of the distal teacher's gradient (7.6): one evaluation of both dynamic nets
against the gradient by reverse AD and against the thesis's explicit Jacobian (3.4)."""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from symmotor.kernel.build import compiled
from symmotor.recipes import empty_module

__all__ = ["distal_functions", "distal_costs"]


def distal_functions(fd_nodes=4, id_nodes=3):
    """CasADi Functions of the distal teacher's cost (7.6) through both dynamic nets.

    ``u = W g_id(x, xdot, x_d)`` (inverse net), ``xhat = V g_fd(x, xdot, u)`` (forward
    net), ``E = 1/2 ||xdd_d - xhat||^2``. Inputs ``(p, W, V)`` with ``p = [x, xdot, x_d,
    xdd_d]`` (8). Returns ``(eval, grad, naive)``: ``E``; ``(E, dE/dW)`` by reverse AD;
    ``(E, dE/dW)`` by the thesis's route, the explicit node-by-node Jacobian
    ``dxhat/dw = V (dg_fd/du) (du/dw)`` (an ``N_fd x 2 N_id`` array of contributions).

    Parameters
    ----------
    fd_nodes, id_nodes : int
        Centres per input of the forward and inverse nets.
    """
    m = empty_module(fd_nodes, id_nodes)
    n_fd, n_id = m.fd.grid.n_nodes, m.id.grid.n_nodes
    p = ca.MX.sym("p", 8)
    W, V = ca.MX.sym("W", 2, n_id), ca.MX.sym("V", 2, n_fd)
    x, xdot, xd, xdd_d = p[0:2], p[2:4], p[4:6], p[6:8]
    u = ca.mtimes(W, m.id.grid.activations(ca.vertcat(x, xdot, xd)))
    g_fd = m.fd.grid.activations(ca.vertcat(x, xdot, u))
    xhat = ca.mtimes(V, g_fd)
    E = 0.5 * ca.sumsqr(xdd_d - xhat)
    f_eval = ca.Function("distal_eval", [p, W, V], [E], ["p", "W", "V"], ["E"])
    f_grad = ca.Function("distal_grad", [p, W, V], [E, ca.gradient(E, W)],
                         ["p", "W", "V"], ["E", "dE_dW"])
    ug = ca.MX.sym("u", 2)
    g_u = m.fd.grid.activations(ca.vertcat(x, xdot, ug))
    Gu = ca.Function("dg_du", [p, ug], [ca.densify(ca.jacobian(g_u, ug))])(p, u)  # N_fd x 2
    Uw = ca.densify(ca.jacobian(u, W))              # 2 x 2 N_id
    contrib = ca.mtimes(Gu, Uw)                     # N_fd x 2 N_id: every node pair
    dxdw = ca.mtimes(V, contrib)                    # 2 x 2 N_id
    grad = -ca.mtimes(dxdw.T, xdd_d - xhat)
    f_naive = ca.Function("distal_naive", [p, W, V], [E, ca.reshape(grad, 2, n_id)],
                          ["p", "W", "V"], ["E", "dE_dW"])
    return f_eval, f_grad, f_naive


def _samples(n, rng):
    lo = np.array([-0.2, 0.15, -0.3, -0.3, -0.2, 0.15, -1.0, -1.0])
    hi = np.array([0.2, 0.55, 0.3, 0.3, 0.2, 0.55, 1.0, 1.0])
    return lo[:, None] + (hi - lo)[:, None] * rng.random((8, n))


def _per_call(f, args, batch, repeats):
    f(*args)  # warm up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(*args)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) / batch


def distal_costs(fd_nodes=4, id_nodes=3, batch=64, naive_batch=2, repeats=5, seed=0):
    """Seconds per sample of one evaluation of both nets, of the reverse-AD gradient and
    of the thesis's explicit Jacobian route; compiled, each mapped over a batch of
    samples in one call (so that call overhead does not count).

    Parameters
    ----------
    fd_nodes, id_nodes : int
        Centres per input of the forward and inverse nets.
    batch : int
        Samples per timed call for the evaluation and the AD gradient.
    naive_batch : int
        Samples per timed call for the explicit route.
    repeats : int
        Timed calls (median reported).
    seed : int
        Seed of the random samples and weights.
    """
    rng = np.random.default_rng(seed)
    f_eval, f_grad, f_naive = distal_functions(fd_nodes, id_nodes)
    n_id, n_fd = f_eval.size2_in(1), f_eval.size2_in(2)
    W = ca.DM(0.05 * rng.standard_normal((2, n_id)))  # DM: no conversion in the timing
    V = ca.DM(0.5 * rng.standard_normal((2, n_fd)))
    out = {}
    for key, f, b in (("eval_s", f_eval, batch), ("grad_s", f_grad, batch),
                      ("naive_jacobian_s", f_naive, naive_batch)):
        fm = compiled(f.map(f"{f.name()}_map{b}", "serial", b, [1, 2], []))
        out[key] = _per_call(fm, (ca.DM(_samples(b, rng)), W, V), b, repeats)
    out["grad_over_eval"] = out["grad_s"] / out["eval_s"]
    return out

