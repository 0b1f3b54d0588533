"""Contextual inference over a repertoire of modules: a learned, sticky prior, recruitment
of spare modules from a capped pool, and no evidence where the data carry none.

In the contextual-inference account of motor learning (COIN: Heald, Lengyel and Wolpert,
Nature 600, 2021) a memory is kept per context, the context persists from one moment to
the next (a sticky transition prior), the stationary context probabilities follow
experience, a new context is opened (a Chinese-restaurant-process prior of concentration
``a``) only when no known one explains the data, and what is expressed is the mixture of
the memories in proportion to the predicted context probabilities - which, where the
data carry no information about the context (channel trials), revert toward the
stationary ones. MOSAIC (Haruno, Wolpert and Kawato, 2001) has the paired forward and
inverse modules and the responsibility-gated learning. :class:`Contextual` puts the first
on the second: each module is a context, its responsibility ``lam_i`` the posterior
probability of that context, filtered by the continuous HMM of
:class:`~symmotor.control.gating.Bayes`.

Equations
---------
The state ``z = [u, w, r]`` holds each module's competent use ``u_i`` (seconds,
:func:`~symmotor.control.gating.competent_use`, as in
:class:`~symmotor.control.gating.Consolidating`), its recent experience ``w_i`` (seconds of
responsibility, forgotten over ``memory`` seconds) and its whole experience ``r_i``
(seconds of responsibility). With ``o`` the
observation flag (``observed``: 0 on error-clamp trials, where the wall holds the hand
on the path and the errors do not measure the perturbation, 1 otherwise)::

    dlam_i = o kappa lam_i (ebar - e_i) + q (pi_i - lam_i)         (the HMM filter)
    pi_i   = (w_i + a f_i) / sum_j (w_j + a f_j)                    (the prior)
    f_i    = v_i prod_{j<i} (1 - v_j),   v_i = exp(-r_i / engage_use)
    e_i    = sq_err_i / (2 s_i) + log s_i                           (the likelihood)
    s_i    = v_i sig2_i + (1 - v_i) (k sigbar^2 + u_i sig2_i) / (k + u_i)
    du_i   = o lam_i c_i,   dw_i = o lam_i - w_i / memory,   dr_i = o lam_i,
    c_i    = exp(-sq_err_i / (2 surprise sig2_i)),   dsig2_i = o (5.6)

``v_i`` is 1 for a spare module (never responsible yet) and 0 for an engaged one; ``f``
marks the first spare of the pool, the only one the prior offers for a new context (mass
``a``, the ``concentration``), so spares are engaged one at a time and the pool is capped
by the number of modules. A spare is judged by the variance it was given (``sig2_i``,
10 for an empty module: a broad prior predictive), so it takes the responsibility only
when the engaged modules explain the data worse than that; an engaged module by the
pooled estimate of :class:`~symmotor.control.gating.Pooled` (``k`` = ``usage_scale``,
``sigbar^2 = sum_j lam_j sig2_j``). A module is competent (``c_i`` near 1) where its
errors are within its own noise level (``surprise`` times its variance; unlike
:func:`~symmotor.control.gating.competence`'s fixed scale, this holds for a module whose
noise is large). Learning is gated by ``lam_i ** gate_power / (1 + (1 - c_i) u_i /
protect)`` (a module learns slowly what it does not explain, in proportion to its
competent use) and switched off where ``o = 0`` (no state feedback, no update of the memories, as in COIN). ``q`` is the
switch rate (``GatingParams.switch_rate``: the stickiness is ``1 - q dt`` per step).

Where the errors are uninformative (``o = 0``, or equal errors), lambda relaxes to ``pi``
at rate ``q``: the most recently experienced modules are expressed again (COIN's
spontaneous recovery), and a few informative trials of a known context move lambda back
(evoked recovery).

Examples
--------
>>> import casadi as ca
>>> s = Contextual()
>>> z = s.initial_state(3, use=[450.0])        # the task-1 module and two spares
>>> [round(float(v), 3) for v in s.prior(ca.DM([0.9, 0.1, 0.0]), ca.DM(z), 0.0).nz]
[0.908, 0.092, 0.0]
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from symmotor.control.gating import (Pooled, neg_log_likelihood, pooled_variance,
                                     register_strategy, usage_start)
from symmotor.model.params import check_positive

__all__ = ["Contextual"]


@register_strategy
class Contextual(Pooled):
    """Contextual inference with recruitment from a pool (the module docstring's
    equations).

    Parameters
    ----------
    params : GatingParams, optional
        Constants (``defaults`` otherwise).
    concentration : float
        ``a`` [s]: the prior weight of a new context (the first spare module).
    engage_use : float
        Responsibility [s] over which a spare module becomes engaged (``v = exp(-r /
        engage_use)``).
    memory : float
        Time constant [s] over which experience is forgotten in the prior.
    protect : float
        Consolidation scale [s]: a module learns data it misses at the rate
        ``lam ** gate_power / (1 + (1 - c) u / protect)``.
    surprise : float
        Errors up to ``surprise`` times a module's variance count as explained
        (competence ``c = exp(-sq_err / (2 surprise sig2))``).
    **constants
        Fields of :class:`~symmotor.control.gating.GatingParams`.
    """

    name = "contextual"
    reads_observed = True

    def __init__(self, params=None, concentration=10.0, engage_use=5.0, memory=100.0,
                 protect=150.0, surprise=4.0, **constants):
        super().__init__(params, **constants)
        for key, value in (("concentration", concentration), ("engage_use", engage_use),
                           ("memory", memory), ("protect", protect),
                           ("surprise", surprise)):
            check_positive(key, value)
        self.concentration = float(concentration)
        self.engage_use = float(engage_use)
        self.memory = float(memory)
        self.protect = float(protect)
        self.surprise = float(surprise)

    # -- the state --------------------------------------------------------------------
    def n_state(self, n):
        """Competent use, recent and whole experience per module: ``3 n``."""
        return 3 * n

    def initial_state(self, n, use=None):
        """``[u, w, r]``: the competent use ``use`` of the first modules
        (:func:`~symmotor.control.gating.usage_start`), the recent experience of
        continuous use over that time, ``memory (1 - exp(-u / memory))``, and the whole
        experience ``u``.

        Examples
        --------
        >>> Contextual(memory=100.0).initial_state(2, use=[450.0]).round(2).tolist()
        [450.0, 0.0, 98.89, 0.0, 450.0, 0.0]
        """
        u = usage_start(n, use)
        return np.concatenate([u, self.memory * (1 - np.exp(-u / self.memory)), u])

    @staticmethod
    def _parts(z):
        n = z.numel() // 3
        return z[:n], z[n:2 * n], z[2 * n:]

    def spare(self, z):
        """``v_i = exp(-r_i / engage_use)``: 1 for a spare module, 0 for an engaged one."""
        return ca.exp(-self._parts(z)[2] / self.engage_use)

    def newcomer(self, z):
        """``f_i = v_i prod_{j<i} (1 - v_j)``: the first spare module of the pool."""
        v = self.spare(z)
        f, engaged_before = [], 1
        for i in range(v.numel()):
            f.append(v[i] * engaged_before)
            engaged_before = engaged_before * (1 - v[i])
        return ca.vertcat(*f)

    # -- the equations ----------------------------------------------------------------
    def prior(self, lam, z, cue):
        """``pi = (w + a f) / sum(w + a f)``: recent experience, and the concentration on
        the first spare."""
        p = self._parts(z)[1] + self.concentration * self.newcomer(z)
        return p / ca.sum1(p)

    def evidence(self, lam, sig2, sq_err, z):
        """``sq_err_i / (2 s_i) + log s_i``: a spare on its own variance, an engaged
        module on the pooled estimate."""
        u = self._parts(z)[0]
        k, v = self.params.usage_scale, self.spare(z)
        shrunk = (k * pooled_variance(lam, sig2) + u * sig2) / (k + u)
        return neg_log_likelihood(sq_err, v * sig2 + (1 - v) * shrunk)

    def competence(self, sq_err, sig2):
        """``c_i = exp(-sq_err_i / (2 surprise sig2_i))``: the errors against the module's
        own noise level."""
        return ca.exp(-sq_err / (2 * self.surprise * sig2))

    def _z_rate(self, lam, z, sq_err, sig2, observed):
        w = self._parts(z)[1]
        return ca.vertcat(observed * lam * self.competence(sq_err, sig2),
                          observed * lam - w / self.memory, observed * lam)

    def rates(self, lam, sig2, sq_err, z, cue, observed=1):
        """Rates of the HMM filter (evidence only where ``observed``), of (5.6) and of
        the state."""
        p = self.params
        e = self.evidence(lam, sig2, sq_err, z)
        dlam = (observed * p.kappa * lam * (ca.dot(lam, e) - e)
                + p.switch_rate * (self.prior(lam, z, cue) - lam))
        return (dlam, observed * self.variance_rate(lam, sig2, sq_err, z),
                self._z_rate(lam, z, sq_err, sig2, observed))

    def step(self, lam, sig2, sq_err, z, cue, dt, observed=1):
        """The discrete HMM forward filter over ``dt`` (as
        :meth:`~symmotor.control.gating.Bayes.step`, the likelihood weighted by
        ``observed``); its first-order expansion is :meth:`rates`."""
        p = self.params
        e = self.evidence(lam, sig2, sq_err, z)
        mixed = (1 - p.switch_rate * dt) * lam + p.switch_rate * dt * self.prior(lam, z, cue)
        post = mixed * ca.exp(-observed * p.kappa * dt * (e - ca.mmin(e)))
        dsig2 = observed * self.variance_rate(lam, sig2, sq_err, z)
        return (post / ca.sum1(post), sig2 + dt * dsig2,
                z + dt * self._z_rate(lam, z, sq_err, sig2, observed))

    def learning_gain(self, lam, z, sq_err, sig2, observed=1):
        """``lam ** gate_power / (1 + (1 - c) u / protect)``, off where not
        ``observed``."""
        u = self._parts(z)[0]
        miss = 1 - self.competence(sq_err, sig2)
        return observed * lam ** self.params.gate_power / (1 + miss * u / self.protect)

    def fd_learning_gain(self, lam, z, sq_err, sig2, gain, observed=1):
        """The forward models share :meth:`learning_gain`."""
        return gain
