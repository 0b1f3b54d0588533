"""Context evidence: how well each module's forward model tells the contexts apart.

A gating strategy can only express the right module where the modules' forward models
predict differently: the evidence for module ``i`` is its squared prediction error of the
hand acceleration, ``sq_err_i = |xdd - V_i g(x, xdot, u)|^2``, read through the
strategy's likelihood with the module's variance. :func:`context_evidence` measures it
directly: in each context (a field), with each module driving alone (learning and gating
frozen, one reach to every target), it records every module's mean squared error and
mean negative log-likelihood, and which module the likelihood favours.

Recipe
------
1. Train a controller with several modules (e.g. :func:`symmotor.recipes.pool_task` and
   task 3).
2. ``ev = context_evidence(ctrl, {"null": {"b_c": 0.0}, "curl": {"b_c": 40.0}})``.
3. ``ev.favoured`` gives, per context and driver, the module the likelihood prefers;
   ``ev.margin("null", 0)`` how far module 1 is ahead of the best other module in the
   null field (nats per second of evidence at ``kappa = 1``; negative: behind).
4. ``command_sensitivity(ctrl)`` says why: a forward model tells a field from another only
   through the command's effect, and this compares each forward model's derivative of the
   predicted acceleration with respect to the command with the plant's (exact, by AD).

Examples
--------
>>> import numpy as np
>>> from symmotor import recipes
>>> ctrl = recipes.random_pair(seed=0, strategy="bayes")
>>> ev = context_evidence(ctrl, {"null": {"b_c": 0.0}}, targets=[[0.0, 0.45]])
>>> ev.sq_err.shape, ev.favoured.shape        # (contexts, drivers, modules)
((1, 2, 2), (1, 2))
>>> bool(np.all(ev.sq_err > 0))
True
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from symmotor.control.gating import neg_log_likelihood
from symmotor.control.training import validate
from symmotor.model import arm as arm_mod

__all__ = ["ContextEvidence", "context_evidence", "CommandSensitivity",
           "command_sensitivity", "plant_acceleration", "forward_samples"]


def forward_samples(moves, every=1):
    """``(inputs, xdd)`` of the forward models along reaches: rows ``(x, xdot, u)`` and the
    hand acceleration at every ``every``-th step of each move (records of
    :meth:`Controller.run_move <symmotor.control.controller.Controller.run_move>`, e.g.
    ``validate(...)["moves"]``)."""
    inputs = np.vstack([np.hstack([r["x"], r["xdot"], r["u"]])[::every] for r in moves])
    return inputs, np.vstack([r["xdd"][::every] for r in moves])


@dataclass(frozen=True)
class ContextEvidence:
    """What :func:`context_evidence` measured.

    Attributes
    ----------
    contexts : tuple of str
        Context names, in the order of the first axis.
    drivers : tuple of int
        The module (0-based) driving the arm alone, in the order of the second axis.
    sq_err : ndarray (contexts, drivers, modules)
        Each module's mean squared forward-model error [m^2/s^4].
    nll : ndarray (contexts, drivers, modules)
        Each module's mean negative log-likelihood of those errors (the strategy's
        ``evidence`` at the controller's variances and state; the Gaussian
        :func:`~symmotor.control.gating.neg_log_likelihood` for a strategy without one).
    sig2 : ndarray (modules,)
        The variances used.
    """

    contexts: tuple
    drivers: tuple
    sq_err: np.ndarray
    nll: np.ndarray
    sig2: np.ndarray

    @property
    def favoured(self):
        """``(contexts, drivers)``: the module of least mean negative log-likelihood."""
        return np.argmin(self.nll, axis=-1)

    def margin(self, context, module, driver=None):
        """The mean log-likelihood by which ``module`` beats the best other module in
        ``context`` (negative: another module is favoured), per driver, or for one
        ``driver``."""
        c = self.contexts.index(context)
        others = np.delete(self.nll[c], module, axis=-1).min(axis=-1)
        m = others - self.nll[c, :, module]
        return m if driver is None else float(m[self.drivers.index(driver)])

    def to_dict(self):
        """JSON-ready: per context and driver (1-based ``module_K``) the errors, the
        negative log-likelihoods and the favoured module (1-based)."""
        return {c: {f"module_{d + 1}": {"sq_err": self.sq_err[i, j].tolist(),
                                        "nll": self.nll[i, j].tolist(),
                                        "favoured": int(self.favoured[i, j]) + 1}
                    for j, d in enumerate(self.drivers)}
                for i, c in enumerate(self.contexts)} | {"sig2": self.sig2.tolist()}


def _likelihood(strategy, n):
    """``e(lam, sig2, sq_err, z)`` of ``strategy`` as a CasADi function."""
    lam, sig2, sq = (ca.SX.sym(k, n) for k in ("lam", "sig2", "sq"))
    z = ca.SX.sym("z", strategy.n_state(n))
    ev = getattr(strategy, "evidence", None)
    e = ev(lam, sig2, sq, z) if ev is not None else neg_log_likelihood(sq, sig2)
    return ca.Function("e", [lam, sig2, sq, z], [e])


def context_evidence(ctrl, contexts, drivers=None, targets=None):
    """Each module's forward-model evidence in each context, with each driver alone.

    Parameters
    ----------
    ctrl : Controller
        Left unchanged (weights, state and the nets' domain statistics).
    contexts : mapping
        Context name -> field parameter values (``{"b_c": 40.0}``).
    drivers : sequence of int, optional
        Modules (0-based) that drive the arm alone (default: every module).
    targets : optional
        As in :func:`~symmotor.control.training.validate` (8 centre-out targets by
        default).

    Returns
    -------
    ContextEvidence

    Raises
    ------
    ValueError
        For no contexts, or a driver that is not a module index.
    """
    names = tuple(contexts)
    if not names:
        raise ValueError("context_evidence: give at least one context")
    drivers = tuple(range(ctrl.n)) if drivers is None else tuple(int(d) for d in drivers)
    bad = [d for d in drivers if not 0 <= d < ctrl.n]
    if bad or not drivers:
        raise ValueError(f"context_evidence: drivers must be module indices in "
                         f"[0, {ctrl.n - 1}], got {list(drivers)}")
    e_of = _likelihood(ctrl.strategy, ctrl.n)
    sig2, z = np.asarray(ctrl.sig2, float), np.asarray(ctrl.z, float)
    sq = np.zeros((len(names), len(drivers), ctrl.n))
    nll = np.zeros_like(sq)
    for i, name in enumerate(names):
        for j, d in enumerate(drivers):
            fin, xdd = forward_samples(validate(ctrl, field=dict(contexts[name]),
                                                targets=targets, only=d)["moves"])
            per_step = np.stack([_prediction_sq_err(m.fd, fin, xdd) for m in ctrl.modules],
                                axis=1)
            lam = np.eye(ctrl.n)[d]
            e = e_of.map(len(per_step))(np.tile(lam[:, None], len(per_step)),
                                        np.tile(sig2[:, None], len(per_step)), per_step.T,
                                        np.tile(z[:, None], len(per_step)))
            sq[i, j] = per_step.mean(axis=0)
            nll[i, j] = np.asarray(e).mean(axis=1)
    return ContextEvidence(names, drivers, sq, nll, sig2)


def _prediction_sq_err(net, inputs, xdd):
    """``|xdd - net(inputs)|^2`` per row (the net's domain counts untouched)."""
    return np.sum((xdd - net.predict(inputs, record=False)) ** 2, axis=1)


@dataclass(frozen=True)
class CommandSensitivity:
    """What :func:`command_sensitivity` measured, per module and sampled step.

    Attributes
    ----------
    relative_error : ndarray (modules, samples)
        ``|J_fd - J_plant|_F / |J_plant|_F``: 0 for a forward model that has learned the
        command's effect, 1 for one that ignores the command.
    gain : ndarray (modules, samples)
        ``|J_fd|_F / |J_plant|_F``.
    """

    relative_error: np.ndarray
    gain: np.ndarray

    def median(self):
        """Per module (1-based ``module_K``): the medians over the samples."""
        return {f"module_{i + 1}": {"relative_error": float(np.median(e)),
                                    "gain": float(np.median(g))}
                for i, (e, g) in enumerate(zip(self.relative_error, self.gain))}


def plant_acceleration(arm_params):
    """``xdd(x, xdot, u)``: the arm's hand acceleration at hand position ``x`` and velocity
    ``xdot`` under the equilibrium-point command ``u`` in the null field ((4.11) and
    (4.3), the equations the controller integrates, with the joint state from the inverse
    kinematics), as a CasADi function of the forward models' own inputs.

    Examples
    --------
    >>> from symmotor.model.params import ArmParams
    >>> f = plant_acceleration(ArmParams())
    >>> q = [0.5, 1.5]
    >>> x = arm_mod.fk(ca.DM(q), ArmParams())
    >>> [round(float(v), 6) for v in f(x, [0.0, 0.0], q).nz]   # at rest at its command
    [0.0, 0.0]
    """
    x, xdot, u = (ca.SX.sym(k, 2) for k in ("x", "xdot", "u"))
    q = arm_mod.ik(x, arm_params)
    dq = ca.solve(arm_mod.jacobian(q, arm_params), xdot)
    xdd = arm_mod.hand_accel(q, dq, arm_mod.accel(q, dq, u, ca.DM.zeros(2), arm_params),
                             arm_params)
    return ca.Function("xdd", [x, xdot, u], [xdd])


def command_sensitivity(ctrl, field=None, targets=None, driver=None, every=10):
    """Each forward model's sensitivity to the command against the plant's, along reaches.

    The forward models predict the hand acceleration from ``(x, xdot, u)``, ``u`` the
    equilibrium-point command. A field changes the acceleration that a command produces,
    so a forward model can only tell fields apart if it has learned how the acceleration
    depends on ``u``. Along the validation reaches (learning frozen), at every ``every``-th
    step, this compares ``J_fd = d(net output)/du`` with the plant's ``J_plant =
    d(xdd)/du = J H^-1 K`` (the field's force does not depend on ``u``), both by CasADi
    AD of the equations the controller integrates.

    Parameters
    ----------
    ctrl : Controller
        Left unchanged.
    field : dict, optional
        Field parameter values of the reaches (the null field by default).
    targets : optional
        As in :func:`~symmotor.control.training.validate`.
    driver : int, optional
        Drive with this module alone (default: the controller's responsibilities, frozen).
    every : int
        Sampling stride over the steps (>= 1).

    Returns
    -------
    CommandSensitivity

    Examples
    --------
    An empty forward model ignores the command: relative error 1, gain 0.

    >>> from symmotor import recipes
    >>> ctrl = recipes.random_pair(seed=0)
    >>> ctrl.modules[1].fd.W[:] = 0.0
    >>> cs = command_sensitivity(ctrl, targets=[[0.0, 0.45]], every=40)
    >>> cs.median()["module_2"]
    {'relative_error': 1.0, 'gain': 0.0}
    """
    if isinstance(every, bool) or int(every) != every or every < 1:
        raise ValueError(f"command_sensitivity: every must be an integer >= 1, got {every!r}")
    x, xdot, u = (ca.SX.sym(k, 2) for k in ("x", "xdot", "u"))
    plant_j = ca.Function("J_plant", [x, xdot, u], [ca.jacobian(
        plant_acceleration(ctrl.arm_params)(x, xdot, u), u)])
    nets = [m.fd for m in ctrl.modules]
    net_j = [ca.Function("J_fd", [x, xdot, u], [ca.jacobian(
        net.output(ca.vertcat(x, xdot, u), ca.DM(net.W)), u)]) for net in nets]
    fin = forward_samples(validate(ctrl, field=field, targets=targets,
                                   only=driver)["moves"], int(every))[0]
    n = len(fin)

    def per_sample(f):   # the 2x2 Jacobian at every sample: (n, 2, 2)
        j = np.asarray(f.map(n)(fin[:, :2].T, fin[:, 2:4].T, fin[:, 4:].T))
        return j.reshape(2, n, 2).transpose(1, 0, 2)
    jp = per_sample(plant_j)
    size = np.linalg.norm(jp, axis=(1, 2))
    jf = [per_sample(f) for f in net_j]
    return CommandSensitivity(
        np.asarray([np.linalg.norm(j - jp, axis=(1, 2)) / size for j in jf]),
        np.asarray([np.linalg.norm(j, axis=(1, 2)) / size for j in jf]))
