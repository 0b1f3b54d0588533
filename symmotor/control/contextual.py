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
The state ``z = [u, w, r]`` holds each module's competent use ``u_i``, its recent
experience ``w_i`` (seconds of responsibility, forgotten over ``memory`` seconds) and its
whole experience ``r_i`` (seconds of responsibility). With ``o`` the observation flag
(``observed``: 0 on error-clamp trials, where the wall holds the hand on the path and the
errors do not measure the perturbation; 1 otherwise)::

    dlam_i  = o kappa lam_i (ebar - e_i) + q (pi_i - lam_i)       (the HMM filter)
    e_i     = (dof + 2) / 2 log(1 + sq_err_i / (dof sig2_i)) + log sig2_i  (likelihood)
    pi_i    = (1 - p) w_i / sum_j w_j + p f_i,   p = a / (a + sum_j r_j)   (the prior)
    f_i     = v_i prod_{j<i} (1 - v_j),   v_i = exp(-r_i / engage_use)
    dsig2_i = o lam_i (1 / tau_sigma + 1 / (r_i + 1 s)) (-sig2_i + alpha sq_err_i)
    du_i    = o lam_i c_i,   c_i = 1 / (1 + (sq_err_i / (2 surprise sig2_i)) ** 4)
    dw_i    = o lam_i - w_i / memory,   dr_i = o lam_i ** gate_power
    gain_i  = o lam_i ** gate_power / (1 + (1 - c_i) u_i / protect)  (learning)

``ebar = sum_j lam_j e_j``; the likelihood is a bivariate Student t of ``dof`` degrees of
freedom and scale ``sig2_i`` per axis (the predictive of a Gaussian error of unknown
variance: Gaussian, :func:`~symmotor.control.gating.neg_log_likelihood`, as ``dof`` goes
to infinity), so one large error moves the posterior by a bounded amount and a switch of
context takes a fraction of a reach rather than one step; ``q`` is the switch rate (``GatingParams.switch_rate``: the
stickiness is ``1 - q dt`` per step), ``kappa``, ``tau_sigma``, ``alpha`` =
``variance_alpha`` and ``gate_power`` are fields of
:class:`~symmotor.control.gating.GatingParams`.

- **Recruitment.** ``v_i`` is 1 for a spare module (never the responsible one yet: ``r``
  counts responsibility sharpened by ``gate_power``, so a module that only shares a
  context is not engaged by it) and 0 for an engaged one; ``f`` marks the first spare of
  the pool, the only one the prior offers for a new context, with the probability ``p``
  of a Chinese restaurant process of concentration ``a`` over the whole experience (a new
  context becomes less probable the more has been seen), so spares are engaged one at a
  time and the pool is capped by the number of modules; among the known contexts the
  prior follows recent experience. A spare is judged by the variance it was given (10 for
  task 3's empty module: a broad prior predictive), so it takes the responsibility only
  when the engaged modules explain the data worse than that.
- **Variances.** Each module's variance is the running mean of ``alpha sq_err`` over the
  time it was responsible, forgotten over ``tau_sigma`` (the thesis's (5.6) once
  ``r_i >> tau_sigma``): a newly engaged module's variance soon measures its own errors
  instead of keeping its prior guess.
- **Consolidation.** A module is competent (``c_i`` near 1) where its errors are within
  ``surprise`` times its own variance (a steep, Hill-type threshold, so that the spread of
  its own errors does not count as a miss); it learns data it does not explain at a rate
  divided by ``1 + u_i / protect``, so an experienced module is not rewritten by a new
  context before the responsibilities have switched, while it keeps learning its own.
- **Channel trials.** Where ``o = 0`` there is no evidence, no learning and no update of
  the variances and experience (no state feedback, no update of the memories, as in
  COIN): lambda relaxes to ``pi`` at rate ``q``, so the most recently experienced modules
  are expressed again (COIN's spontaneous recovery), and a few informative trials of a
  known context move lambda back (evoked recovery).

Examples
--------
>>> import casadi as ca
>>> s = Contextual()
>>> z = s.initial_state(3, use=[450.0])        # the task-1 module and two spares
>>> [round(float(v), 5) for v in s.prior(ca.DM([0.9, 0.1, 0.0]), ca.DM(z), 0.0).nz]
[0.99978, 0.00022, 0.0]
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from symmotor.control.gating import Bayes, neg_log_likelihood, register_strategy, usage_start
from symmotor.model.params import check_positive

__all__ = ["Contextual"]


@register_strategy
class Contextual(Bayes):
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
        Consolidation scale [s] of the competent use.
    surprise : float
        Errors up to ``surprise`` times a module's variance count as explained.
    dof : float
        Degrees of freedom of the Student-t likelihood (``math.inf``: Gaussian).
    **constants
        Fields of :class:`~symmotor.control.gating.GatingParams`.
    """

    name = "contextual"
    recruits = True
    reads_observed = True
    defaults = {"gate_power": 5.0}

    def __init__(self, params=None, concentration=0.1, engage_use=5.0, memory=300.0,
                 protect=10.0, surprise=4.0, dof=60.0, **constants):
        super().__init__(params, **constants)
        for key, value in (("concentration", concentration), ("engage_use", engage_use),
                           ("memory", memory), ("protect", protect),
                           ("surprise", surprise)):
            check_positive(key, value)
        if not float(dof) > 0:   # math.inf allowed: the Gaussian limit
            raise ValueError(f"dof must be > 0 (math.inf: Gaussian), got {dof!r}")
        self.concentration = float(concentration)
        self.engage_use = float(engage_use)
        self.memory = float(memory)
        self.protect = float(protect)
        self.surprise = float(surprise)
        self.dof = float(dof)

    # -- the state --------------------------------------------------------------------
    def n_state(self, n):
        """Competent use, recent and whole experience per module: ``3 n``."""
        return 3 * n

    def initial_state(self, n, use=None):
        """``[u, w, r]``: the competent use ``use`` of the first modules
        (:func:`~symmotor.control.gating.usage_start`), the recent experience of
        continuous use over that time, ``memory (1 - exp(-use / memory))``, and the whole
        experience ``use``.

        Examples
        --------
        >>> Contextual(memory=100.0).initial_state(2, use=[450.0]).round(2).tolist()
        [450.0, 0.0, 98.89, 0.0, 450.0, 0.0]
        """
        u = usage_start(n, use)
        return np.concatenate([u, self.memory * (1 - np.exp(-u / self.memory)), u])

    @staticmethod
    def parts(z):
        """``(u, w, r)``: competent use, recent and whole experience."""
        n = z.numel() // 3
        return z[:n], z[n:2 * n], z[2 * n:]

    def spare(self, z):
        """``v_i = exp(-r_i / engage_use)``: 1 for a spare module, 0 for an engaged one."""
        return ca.exp(-self.parts(z)[2] / self.engage_use)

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
        """``pi = (1 - p) w / sum(w) + p f``, ``p = a / (a + sum(r))``: recent experience
        among the known contexts, and a new context's probability on the first spare."""
        _, w, r = self.parts(z)
        new = self.concentration / (self.concentration + ca.sum1(r))
        pi = (1 - new) * w / (ca.sum1(w) + 1e-12) + new * self.newcomer(z)
        return pi / ca.sum1(pi)

    def evidence(self, lam, sig2, sq_err, z):
        """``e_i``: the Student-t negative log-likelihood of each module's error (Gaussian
        for ``dof = inf``)."""
        if np.isinf(self.dof):
            return neg_log_likelihood(sq_err, sig2)
        nu = self.dof
        return (nu + 2) / 2 * ca.log1p(sq_err / (nu * sig2)) + ca.log(sig2)

    def competence(self, sq_err, sig2):
        """``c_i = 1 / (1 + (sq_err_i / (2 surprise sig2_i)) ** 4)``: the errors against
        the module's own noise level."""
        return 1 / (1 + (sq_err / (2 * self.surprise * sig2)) ** 4)

    def variance_rate(self, lam, sig2, sq_err, z):
        """The running mean of ``alpha sq_err`` over the responsible time, forgotten over
        ``tau_sigma``."""
        p, r = self.params, self.parts(z)[2]
        return lam * (1 / p.tau_sigma + 1 / (r + 1.0)) * (-sig2 + p.variance_alpha * sq_err)

    def _z_rate(self, lam, z, sq_err, sig2, observed):
        w = self.parts(z)[1]
        return ca.vertcat(observed * lam * self.competence(sq_err, sig2),
                          observed * lam - w / self.memory,
                          observed * lam ** self.params.gate_power)

    def rates(self, lam, sig2, sq_err, z, cue, observed=1):
        """Rates of the HMM filter (evidence only where ``observed``), of the variances and
        of the state."""
        dlam = self.filter_rate(lam, self.evidence(lam, sig2, sq_err, z),
                                self.prior(lam, z, cue), observed)
        return (dlam, observed * self.variance_rate(lam, sig2, sq_err, z),
                self._z_rate(lam, z, sq_err, sig2, observed))

    def step(self, lam, sig2, sq_err, z, cue, dt, observed=1):
        """The discrete HMM forward filter over ``dt``
        (:meth:`~symmotor.control.gating.Bayes.filter_step`, the likelihood weighted by
        ``observed``); its first-order expansion is :meth:`rates`."""
        lam2 = self.filter_step(lam, self.evidence(lam, sig2, sq_err, z),
                                self.prior(lam, z, cue), dt, observed)
        dsig2 = observed * self.variance_rate(lam, sig2, sq_err, z)
        return (lam2, sig2 + dt * dsig2,
                z + dt * self._z_rate(lam, z, sq_err, sig2, observed))

    def learning_gain(self, lam, z, sq_err, sig2, observed=1):
        """``lam ** gate_power / (1 + (1 - c) u / protect)``, off where not
        ``observed``."""
        u = self.parts(z)[0]
        miss = 1 - self.competence(sq_err, sig2)
        return observed * lam ** self.params.gate_power / (1 + miss * u / self.protect)

    def fd_learning_gain(self, lam, z, sq_err, sig2, gain, observed=1):
        """The forward models share :meth:`learning_gain`."""
        return gain
