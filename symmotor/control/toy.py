"""A two-context toy with a known answer, for comparing gating strategies.

The 1-D plant of chapter 8's simplified system reduced to its essentials: the "arm"
state moves as ``x(t) = 1.5 sin t``; the true acceleration is ``w_c . g(x)`` with
``g = (exp(-(x-1)^2), exp(-(x+1)^2))`` (C.12-C.13) and ``w_A = (1, -1)``,
``w_B = (-1, 1)``. Module 1 starts trained on context A, module 2 empty; both learn online
by the gated rule of (5.10) (:func:`symmotor.networks.rbf.online_update`) while the plant is in
context B, with the strategy's own 5 ms update of lambda, sigma^2 and z. The right answer
is known: after training, context A should be claimed by module 1 and context B by
module 2, with module 1's weights still ``w_A``.

With ``spares=k`` the pool holds ``k`` empty modules after module 1 (a recruiting
strategy should engage exactly one of them for context B), and ``context=0`` trains in
context A instead (a session in the known context: it should engage none).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from symmotor.control import gating
from symmotor.networks.rbf import online_update

__all__ = ["two_context_toy", "W_A", "W_B"]

W_A, W_B = np.array([1.0, -1.0]), np.array([-1.0, 1.0])


def two_context_toy(strategy, train_s=200.0, eval_s=20.0, dt=0.005, alpha=0.5,
                    params=None, swapped=False, spares=1, context=1, use=0.0):
    """Train in context B from (module 1 = A, the spares empty); evaluate each context.

    Parameters
    ----------
    strategy : Strategy or str
        Gating strategy (instance, class or registered name).
    train_s, eval_s : float
        Seconds of training in context B, and of frozen evaluation in each context.
    dt : float
        Update interval [s].
    alpha : float
        Learning rate of the module weights [1/s].
    params : GatingParams, optional
        Gating constants (for a name or a class).
    swapped : bool
        Start with the roles exchanged (module 1 empty, module 2 = A): a controller that
        keeps its modules' behaviours then ends with module 2 answering for context A
        (one spare only).
    spares : int
        Empty modules after module 1 (>= 1); lambda(0) = [0.9, 0.1, 0, ...].
    context : {1, 0}
        The context trained in: B (1), or A (0), module 1's own.
    use : float
        Seconds of competent use module 1 recorded in context A before
        (:meth:`~symmotor.control.gating.Strategy.initial_state`; 0: none recorded).

    Returns
    -------
    dict
        ``lambda_A``, ``lambda_B`` (mean responsibilities with learning frozen),
        ``weights`` (the modules' weights after training), ``module1_drift``
        (distance of module 1's weights from ``W_A``), ``lambda_history`` (the mean
        responsibilities over each 2 pi seconds of training, one cycle of the state).
    """
    if isinstance(spares, bool) or int(spares) != spares or spares < 1:
        raise ValueError(f"spares must be an integer >= 1, got {spares!r}")
    if context not in (0, 1):
        raise ValueError(f"context must be 1 (B) or 0 (A), got {context!r}")
    if swapped and spares != 1:
        raise ValueError(f"swapped needs one spare, got spares={spares!r}")
    n = 1 + int(spares)
    s = gating.get_strategy(strategy, params)
    lam_s, sig_s, err_s = ca.SX.sym("lam", n), ca.SX.sym("sig2", n), ca.SX.sym("err", n)
    z_s, cue = ca.SX.sym("z", s.n_state(n)), ca.SX.sym("cue")
    step = ca.Function("toy_gate", [lam_s, sig_s, err_s, z_s, cue],
                       [*s.step(lam_s, sig_s, err_s, z_s, cue, dt),
                        s.learning_gain(lam_s, z_s, err_s, sig_s)])
    truth = {0: W_A, 1: W_B}
    own = (s.fd_error or "blended") == "own"
    st = {"W": [W_A.copy()] + [np.zeros(2) for _ in range(n - 1)],
          "lam": np.r_[0.9, 0.1, np.zeros(n - 2)], "sig2": np.r_[0.01, np.full(n - 1, 10.0)],
          "z": s.initial_state(n, use=[use])}
    if swapped:
        st = {**st, "W": st["W"][::-1], "lam": st["lam"][::-1], "sig2": st["sig2"][::-1]}

    def run(ctx, seconds, learn, per=None):
        lams = []
        for k in range(int(round(seconds / dt))):
            x = 1.5 * np.sin(k * dt)
            g = np.array([np.exp(-(x - 1) ** 2), np.exp(-(x + 1) ** 2)])
            y = truth[ctx] @ g
            est = np.array([w @ g for w in st["W"]])
            sq = (y - est) ** 2
            lam, sig2, z, gain = [np.asarray(v).ravel() for v in
                                  step(st["lam"], st["sig2"], sq, st["z"], float(ctx))]
            if learn:
                for i in range(n):
                    e = y - (est[i] if own else st["lam"] @ est)
                    st["W"][i] = np.asarray(online_update(ca.DM(st["W"][i]).T, ca.DM(g),
                                                          ca.DM(e), alpha * dt * gain[i]))[0]
            st["lam"], st["sig2"], st["z"] = lam, sig2, z
            lams.append(lam)
        if per:
            k = len(lams) // per
            return np.reshape(lams[:k * per], (k, per, n)).mean(axis=1)
        return np.mean(lams, axis=0)

    history = run(context, train_s, True, per=int(round(2 * np.pi / dt)))
    weights = [w.copy() for w in st["W"]]
    lam_a, lam_b = run(0, eval_s, False), run(1, eval_s, False)
    return {"lambda_A": lam_a.tolist(), "lambda_B": lam_b.tolist(),
            "weights": [w.tolist() for w in weights],
            "module1_drift": float(np.linalg.norm(weights[0] - W_A)),
            "lambda_history": history.tolist()}
