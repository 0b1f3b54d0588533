"""Gating strategies: how responsibilities lambda and variances sigma^2 evolve (5.4)-(5.6).

A strategy is an instance of a :class:`Strategy` subclass; its docstring is the contract
for implementers. The same CasADi expressions drive the 5 ms discrete controller and the
continuous coupled system of chapter 8, so a strategy written once is simulated and
analysed alike.

Recipe
------
1. Take a provided strategy: ``Softmax()`` (the thesis's, :data:`DEFAULT_STRATEGY`),
   ``Fixed()``, ``Bayes()``, ``Consolidating(usage_scale=200)``, ``Pooled()`` (the one
   the ``task3_stable`` section reports), ``Cued()``, contextual inference over a pool of
   modules (:class:`~symmotor.control.contextual.Contextual`), or one of the variants of
   :class:`Consolidating` in :mod:`symmotor.control.gating_variants` (``Shared``,
   ``Robust``, ``Calibrated``, ``Novelty``); constants are keyword arguments (fields of
   :class:`GatingParams`; unknown keywords raise ``TypeError``).
2. Or subclass one and override :meth:`Strategy.rates` (and :meth:`Strategy.step` if the
   Euler step of the rates is not what you want); a subclass may add constants of its own
   in ``__init__``.
3. Pass the instance to :class:`~symmotor.control.controller.Controller`; a registered
   name (:func:`get_strategy`) works too.

Examples
--------
>>> import casadi as ca
>>> s = Softmax(tau_lambda=1.0)
>>> s.params.tau_lambda
1.0
>>> dlam, dsig2, dz = s.rates(ca.DM([0.5, 0.5]), ca.DM([1.0, 1.0]), ca.DM([0.0, 2.0]),
...                           ca.DM.zeros(0), 0.0)
>>> [round(float(v), 4) for v in dlam.nz]
[0.3808, -0.3808]
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, fields, replace

import casadi as ca
import numpy as np

from symmotor.model.params import check_positive

__all__ = ["GatingParams", "Strategy", "Softmax", "Fixed", "Bayes", "Consolidating", "Pooled",
           "Cued", "DEFAULT_STRATEGY", "STRATEGIES", "register_strategy", "get_strategy",
           "soft_max", "neg_log_likelihood", "pooled_variance", "competence", "competent_use",
           "usage_start"]

#: The registry of strategies by name, filled by :func:`register_strategy` (the variants
#: of :mod:`symmotor.control.gating_variants` are added when :mod:`symmotor.control` is
#: imported).
STRATEGIES: dict = {}


def register_strategy(cls):
    """Class decorator adding a :class:`Strategy` subclass to :data:`STRATEGIES` under
    ``cls.name``."""
    if not (isinstance(cls, type) and issubclass(cls, Strategy)):
        raise TypeError(f"register_strategy expects a Strategy subclass, got {cls!r}")
    STRATEGIES[cls.name] = cls
    return cls


def get_strategy(strategy, params=None):
    """A strategy instance from a name, a :class:`Strategy` subclass or an instance.

    Parameters
    ----------
    strategy : str, type or Strategy
        A registered name (:data:`STRATEGIES`), a subclass (instantiated with ``params``)
        or an instance (returned as it is; ``params`` must then be None).
    params : GatingParams, optional
        Constants for a name or a class (default: the class's own, its ``defaults``).
    """
    if isinstance(strategy, Strategy):
        if params is not None:
            raise ValueError("params cannot be given with a Strategy instance: it carries "
                             "its own (use strategy.with_params(...))")
        return strategy
    if isinstance(strategy, type) and issubclass(strategy, Strategy):
        return strategy(params)
    if isinstance(strategy, str) and strategy in STRATEGIES:
        return STRATEGIES[strategy](params)
    raise ValueError(f"unknown gating strategy {strategy!r}; known: {sorted(STRATEGIES)} "
                     "or a Strategy instance")


@dataclass(frozen=True)
class GatingParams:
    """Constants of the gating strategies.

    Parameters
    ----------
    tau_lambda : float
        Responsibility filter time constant [s] (2, section 7.5.2).
    tau_sigma : float
        Variance filter time constant [s] (100, section 7.5.2).
    variance_alpha : float
        Proportionality constant of (5.6): one half (reading 4 of the README, (8.9)).
    kappa : float
        Evidence rate of the Bayesian strategies [1/s]: how fast normalised prediction
        errors accumulate into the log-posterior.
    switch_rate : float
        HMM context-switch rate q [1/s] (prior probability of a switch per second).
    usage_scale : float
        Consolidation: seconds of competent use after which a module that misses the
        present data learns at half rate [s].
    competence_sq_err : float
        Consolidation counts use as competent in proportion to
        ``exp(-sq_err / (2 competence_sq_err))`` [m^2/s^4]: a module consolidates what it
        already predicts well, not what it is still learning.
    cue_rate : float
        Learning rate of the cued responsibility predictor [1/s].
    gate_power : float
        Bayesian strategies gate learning by ``lam_i ** gate_power``: 1 is MOSAIC's
        posterior gating; larger values approach hard (winner-take-all) EM, so a module
        that is not responsible (lam ~ 0.03 under the switching prior) does not drift.
    """

    tau_lambda: float = 2.0
    tau_sigma: float = 100.0
    variance_alpha: float = 0.5
    kappa: float = 2.0
    switch_rate: float = 0.02
    usage_scale: float = 100.0
    competence_sq_err: float = 0.5
    cue_rate: float = 0.5
    gate_power: float = 3.0

    def __post_init__(self):
        for name in ("tau_lambda", "tau_sigma", "variance_alpha", "kappa", "switch_rate",
                     "usage_scale", "competence_sq_err", "cue_rate", "gate_power"):
            check_positive(name, getattr(self, name))


def soft_max(a):
    """exp(a_i) / sum_j exp(a_j), shifted by the maximum for numerical safety."""
    w = ca.exp(a - ca.mmax(a))
    return w / ca.sum1(w)


def _variance_rate(lam, sig2, sq_err, p):
    # (5.6) with alpha = 1/2, gated by lambda_i.
    return lam / p.tau_sigma * (-sig2 + p.variance_alpha * sq_err)


class Strategy:
    """Base class of gating strategies; this docstring is the contract for implementers.

    A strategy decides how the responsibilities ``lam`` (n-vector on the simplex), the
    filtered variances ``sig2`` (n-vector > 0) and the strategy's own state ``z`` evolve,
    and how much each module learns. Every method receives and returns CasADi
    expressions (SX, MX or DM) and must be written in CasADi operations only, so that the
    controller can compile, differentiate and analyse it.

    Parameters
    ----------
    params : GatingParams, optional
        Constants (the thesis's defaults).
    **constants
        Fields of :class:`GatingParams` overriding ``params``; an unknown keyword raises
        ``TypeError`` naming it.

    Attributes
    ----------
    name : str
        Registry name (class attribute).
    fd_error : {None, "blended", "own"}
        Which error the forward models learn from: the blended one of (5.10), each
        module's own, or None to defer to
        :class:`~symmotor.control.controller.ControllerParams` (class attribute).
    defaults : dict
        Constants in which the strategy differs from :class:`GatingParams`'s defaults,
        used when no ``params`` are given (class attribute; empty for most).
    recruits : bool
        Whether the strategy engages spare modules from a pool for new contexts (class
        attribute, False for most); the sections then start it with spare modules beside
        the trained ones.
    reads_observed : bool
        Whether the strategy is told, per reach, if the hand's state feedback measures
        the perturbation (class attribute, False for most). When True, the controller
        passes ``observed`` (1, or 0 on error-clamp trials: a
        :class:`~symmotor.control.protocol.Block` with ``observed=False``) as a keyword
        to :meth:`rates`, :meth:`step`, :meth:`learning_gain` and
        :meth:`fd_learning_gain`, which must then accept it.
    params : GatingParams
        The instance's constants.

    Notes
    -----
    A subclass must implement :meth:`rates`. It may override

    ``n_state(n)``, ``initial_state(n, use=None)``
        size and initial value of ``z``, given the competent use the first modules
        recorded before (default: no state);
    ``step(lam, sig2, sq_err, z, cue, dt)``
        the 5 ms update (default: the Euler step of :meth:`rates`; override when lambda
        must stay on the simplex for any error; its first-order expansion in ``dt`` must
        be :meth:`rates`, which the continuous coupled system uses);
    ``learning_gain(lam, z, sq_err, sig2)``
        the per-module factor gating learning (default ``lam``, (5.10), (8.4));
    ``fd_learning_gain(lam, z, sq_err, sig2, gain)``
        the factor of the forward models alone (default ``gain``, the one above).

    A subclass with constants of its own stores them as attributes in ``__init__`` (after
    calling ``super().__init__``); :meth:`constants` and ``repr`` then include them, so
    that checkpoints made with other constants are not resumed.
    """

    name = "strategy"
    fd_error = None
    defaults: dict = {}
    recruits = False
    reads_observed = False

    def __init__(self, params=None, **constants):
        params = GatingParams(**self.defaults) if params is None else params
        if not isinstance(params, GatingParams):
            raise TypeError(f"params must be a GatingParams, got {type(params).__name__}")
        known = {f.name for f in fields(GatingParams)}
        unknown = sorted(set(constants) - known)
        if unknown:
            raise TypeError(f"{type(self).__name__}() got unexpected keyword(s) {unknown}; "
                            f"constants: {sorted(known)}")
        self.params = replace(params, **constants) if constants else params

    def with_params(self, **constants):
        """A copy with some constants changed (the same subclass and own attributes)."""
        new = copy.copy(self)
        new.params = replace(self.params, **constants)
        return new

    def constants(self):
        """Every constant of the instance by name: the :class:`GatingParams` fields and
        any attribute a subclass added."""
        own = {k: v for k, v in vars(self).items() if k != "params"}
        return {**asdict(self.params), **own}

    def __repr__(self):
        args = ", ".join(f"{k}={v!r}" for k, v in self.constants().items())
        return f"{type(self).__name__}({args})"

    def __eq__(self, other):
        return type(self) is type(other) and self.constants() == other.constants()

    def __hash__(self):
        return hash(repr(self))

    def n_state(self, n):
        """Size of the strategy's own state for ``n`` modules."""
        return 0

    def initial_state(self, n, use=None):
        """Initial value of the strategy's own state for ``n`` modules.

        Parameters
        ----------
        n : int
            Number of modules.
        use : sequence of float, optional
            Competent use each of the first ``len(use)`` modules recorded before (the
            state ``z`` of a :class:`Fixed` controller they were trained in, in seconds);
            the others are new. Strategies that do not act on it ignore it.

        Returns
        -------
        ndarray
            ``n_state(n)`` values; zeros by default.

        Examples
        --------
        >>> Softmax().initial_state(2, use=[450.0])
        array([], dtype=float64)
        """
        return np.zeros(self.n_state(n))

    def rates(self, lam, sig2, sq_err, z, cue):
        """``(dlam, dsig2, dz)``: time derivatives given each module's squared forward
        prediction error ``sq_err_i = ||xdd - xdd_hat_i||^2`` and the context cue."""
        raise NotImplementedError(f"{type(self).__name__} must implement rates()")

    def learning_gain(self, lam, z, sq_err, sig2):
        """Per-module learning gate: the responsibility itself, (5.10)/(8.4)."""
        return lam

    def fd_learning_gain(self, lam, z, sq_err, sig2, gain):
        """Per-module gate of the forward models' learning; ``gain`` is
        :meth:`learning_gain` (the default returns it, so both nets share one gate)."""
        return gain

    def step(self, lam, sig2, sq_err, z, cue, dt):
        """One update over ``dt``: the Euler step of :meth:`rates`."""
        dlam, dsig2, dz = self.rates(lam, sig2, sq_err, z, cue)
        return lam + dt * dlam, sig2 + dt * dsig2, z + dt * dz


@register_strategy
class Softmax(Strategy):
    """The thesis's filtered soft-max gating, (5.4)-(5.6).

    ``dlam_i = (-lam_i + softmax_i(-sq_err / sig2)) / tau_lambda`` with the minus sign of
    (5.5) (reading 3 of the README); ``dsig2_i = lam_i / tau_sigma (-sig2_i + alpha sq_err_i)``.
    """

    name = "softmax"

    def rates(self, lam, sig2, sq_err, z, cue):
        """Rates of (5.5) and (5.6)."""
        p = self.params
        dlam = (-lam + soft_max(-sq_err / sig2)) / p.tau_lambda
        return dlam, _variance_rate(lam, sig2, sq_err, p), z


#: The default gating strategy, a registered name: the thesis's soft-max (:class:`Softmax`),
#: the strategy of :class:`~symmotor.control.controller.Controller` and
#: :func:`symmotor.recipes.task_controller` when none is given.
DEFAULT_STRATEGY = Softmax.name


def competence(sq_err, p):
    """Present competence ``exp(-sq_err_i / (2 competence_sq_err))`` in [0, 1]."""
    return ca.exp(-sq_err / (2 * p.competence_sq_err))


def competent_use(lam, sq_err, p):
    """Rate of competent use ``lam_i`` times :func:`competence` [s/s]."""
    return lam * competence(sq_err, p)


def usage_start(n, use=None):
    """Competent-use integrals of ``n`` modules at the start: ``use`` for the first
    ``len(use)`` modules (recorded before, in seconds), zero for the others.

    Raises
    ------
    ValueError
        For more than ``n`` values in ``use``, or a negative or non-finite one.

    Examples
    --------
    >>> usage_start(3, [2.5])
    array([2.5, 0. , 0. ])
    """
    z = np.zeros(n)
    if use is None:
        return z
    use = np.asarray(use, dtype=float).ravel()
    if use.size > n:
        raise ValueError(f"use has {use.size} values for {n} modules; at most {n}")
    if not np.all(np.isfinite(use)) or np.any(use < 0):
        raise ValueError(f"use must be finite and >= 0, got {use.tolist()}")
    z[:use.size] = use
    return z


@register_strategy
class Fixed(Strategy):
    """Responsibilities held constant (tasks 1 and 2: one module, lambda = 1); the
    variances still follow (5.6), as the thesis computed them for tasks 3 and 4. The state
    ``z`` records each module's competent use (:func:`competent_use`) without acting on
    it, so that a consolidating controller can start from it."""

    name = "fixed"

    def n_state(self, n):
        """One competent-use integral per module."""
        return n

    def initial_state(self, n, use=None):
        """The record goes on from the competent use ``use`` of the first modules
        (:func:`usage_start`)."""
        return usage_start(n, use)

    def rates(self, lam, sig2, sq_err, z, cue):
        """Zero responsibility rate; variance rate of (5.6); competent use."""
        p = self.params
        return 0 * lam, _variance_rate(lam, sig2, sq_err, p), competent_use(lam, sq_err, p)


def neg_log_likelihood(sq_err, sig2):
    """Negative log-likelihood (up to a constant) of a 2-D Gaussian error with per-axis
    variance ``sig2``: ``sq_err / (2 sig2) + log sig2``."""
    return sq_err / (2 * sig2) + ca.log(sig2)


@register_strategy
class Bayes(Strategy):
    """Competitive modules with a movement-integrated likelihood and an HMM prior.

    Responsibilities follow the continuous-time HMM filter of :meth:`filter_rate` with a
    uniform switching prior (Haruno, Wolpert and Kawato 2001, MOSAIC, with the HMM prior
    made continuous; Wonham 1964). Each forward model learns from its own error
    (competitive learning), so a module that is not responsible is not pulled toward the
    current context, and learning is gated by ``lam_i ** gate_power`` (a soft
    winner-take-all). Variances follow (5.6). A subclass changes the likelihood by
    overriding :meth:`evidence`.
    """

    name = "bayes"
    fd_error = "own"

    def learning_gain(self, lam, z, sq_err, sig2):
        """Sharpened posterior gate ``lam ** gate_power``."""
        p = self.params
        return lam ** p.gate_power

    def evidence(self, lam, sig2, sq_err, z):
        """Per-module negative log-likelihood ``e_i`` of the present errors: a 2-D Gaussian
        of per-axis variance ``sig2_i``, ``sq_err_i / (2 sig2_i) + log sig2_i``
        (:func:`neg_log_likelihood`; ``z``, the strategy's state, is there for
        subclasses). Unlike the soft-max of (5.4), the normalisation term
        ``log sig2_i`` does not let an uncertain (untrained) module win every context."""
        return neg_log_likelihood(sq_err, sig2)

    def prior(self, lam, z, cue):
        """Switching prior of the HMM filter: uniform."""
        n = lam.numel()
        return ca.DM.ones(n) / n

    def filter_rate(self, lam, e, prior, weight=1):
        """Continuous-time HMM (Wonham) filter: evidence plus switching toward ``prior``.

        ``dlam_i = kappa w lam_i (ebar - e_i) + q (prior_i - lam_i)`` with ``e_i`` the
        negative log-likelihood of module i's present prediction error
        (:meth:`evidence`), ``ebar = sum_j lam_j e_j`` and ``w`` the ``weight`` of the
        evidence (1; 0 where the data carry none): the log-likelihood ratio is integrated
        over time (over the movement, not the instant), and a context switch at rate q
        pulls the posterior toward the prior. Keeps lam on the simplex.
        """
        p = self.params
        return weight * p.kappa * lam * (ca.dot(lam, e) - e) + p.switch_rate * (prior - lam)

    def filter_step(self, lam, e, prior, dt, weight=1):
        """The discrete HMM forward filter over ``dt``: mix toward ``prior`` with
        probability ``q dt``, multiply by the likelihood ``exp(-kappa w dt e_i)`` (``w``:
        the ``weight`` of the evidence), normalise. Its first-order expansion is
        :meth:`filter_rate`; it keeps lambda positive and on the simplex for any error."""
        p = self.params
        mixed = (1 - p.switch_rate * dt) * lam + p.switch_rate * dt * prior
        post = mixed * ca.exp(-weight * p.kappa * dt * (e - ca.mmin(e)))
        return post / ca.sum1(post)

    def rates(self, lam, sig2, sq_err, z, cue):
        """Rates of the HMM filter and of (5.6)."""
        dlam = self.filter_rate(lam, self.evidence(lam, sig2, sq_err, z),
                                self.prior(lam, z, cue))
        return (dlam, self.variance_rate(lam, sig2, sq_err, z),
                self._z_rate(lam, z, cue, sq_err, sig2))

    def variance_rate(self, lam, sig2, sq_err, z):
        """Rate of the filtered variances: (5.6), gated by the responsibility (``z``, the
        strategy's state, is there for subclasses)."""
        return _variance_rate(lam, sig2, sq_err, self.params)

    def _z_rate(self, lam, z, cue, sq_err, sig2):
        return 0 * z

    def step(self, lam, sig2, sq_err, z, cue, dt):
        """The discrete HMM forward filter over ``dt`` (:meth:`filter_step`) and the
        Euler step of the variances and the state. Its first-order expansion is
        :meth:`rates`."""
        lam2 = self.filter_step(lam, self.evidence(lam, sig2, sq_err, z),
                                self.prior(lam, z, cue), dt)
        dsig2 = self.variance_rate(lam, sig2, sq_err, z)
        return lam2, sig2 + dt * dsig2, z + dt * self._z_rate(lam, z, cue, sq_err, sig2)


@register_strategy
class Consolidating(Bayes):
    """:class:`Bayes` plus consolidation (thesis 9.2): module i learns at the rate
    ``lam_i ** gate_power / (1 + m_i z_i / usage_scale)`` where
    ``dz_i = lam_i c_i`` accumulates its competent use, ``c_i = exp(-sq_err_i /
    (2 competence_sq_err))`` is its present competence and ``m_i = 1 - c_i`` its present
    miss. A trained module is thus hard to change by data it does not explain (a new
    context arriving before the responsibilities have switched) but keeps refining what
    it does explain, and a new module learns at full rate until it predicts well."""

    name = "consolidating"

    def n_state(self, n):
        """One usage integral per module."""
        return n

    def initial_state(self, n, use=None):
        """The usage integrals at the start (:func:`usage_start`): the competent use
        recorded by the first modules (trained before, e.g. in task 1), zero for the new
        ones.

        Examples
        --------
        >>> Consolidating().initial_state(2, use=[450.0])
        array([450.,   0.])
        >>> Consolidating().initial_state(2)
        array([0., 0.])
        """
        return usage_start(n, use)

    def competence(self, sq_err, sig2):
        """Present competence ``c_i`` in [0, 1] (:func:`competence`)."""
        return competence(sq_err, self.params)

    def _z_rate(self, lam, z, cue, sq_err, sig2):
        return lam * self.competence(sq_err, sig2)

    def learning_gain(self, lam, z, sq_err, sig2):
        """The sharpened gate divided by the consolidation factor, which acts in
        proportion to how badly the module explains the present data."""
        p = self.params
        return lam ** p.gate_power / (1 + (1 - self.competence(sq_err, sig2)) * z
                                      / p.usage_scale)


def pooled_variance(lam, sig2):
    """The responsibility-weighted variance ``sum_j lam_j sig2_j``: the noise level of the
    present (blended) prediction."""
    return ca.dot(lam, sig2)


@register_strategy
class Pooled(Consolidating):
    """:class:`Consolidating` whose likelihood takes each module's variance only as far
    as the module's experience supports it.

    In the per-module likelihood of :meth:`Bayes.evidence`, ``e_i = sq_err_i / (2 sig2_i)
    + log sig2_i``, the variance of a module that has not been used is its initial value
    (10 for task 3's empty module): a prior guess, not an estimate. It costs the new
    module ``kappa (log 10 - log sig2_1)`` of log-evidence per second against the trained
    module even where it predicts better, and a trained module whose variance is large
    keeps a new context whose errors are within that variance (and is re-trained on it).
    Here each module's variance is shrunk toward the pooled one, :func:`pooled_variance`,
    with the weight of a prior of ``usage_scale`` seconds against the module's competent
    use ``z_i`` (the conjugate, pooled-variance estimate of a hierarchical model)::

        s_i = (usage_scale sigbar^2 + z_i sig2_i) / (usage_scale + z_i)
        e_i = sq_err_i / (2 s_i) + log s_i

    A new module (``z_i = 0``) is judged on the common scale, so the evidence goes to the
    module that predicts better (MOSAIC's single scaling parameter: Haruno, Wolpert and
    Kawato 2001); an experienced one (``z_i >> usage_scale``) on its own noise level, as
    in :class:`Consolidating`. The variances, learning gates and consolidation are those
    of :class:`Consolidating`; the constants (``defaults``) are those selected on seeds 0-19
    of task 3 (README, Retention across seeds). A trained module whose variance is
    far below the pool and whose use is not recorded (``z_i`` small) is judged on the
    pool instead of its own noise, so the evidence against it accumulates slowly: in the
    two-context toy (:mod:`symmotor.control.toy`, no use recorded) it keeps the new
    context.

    Examples
    --------
    >>> import casadi as ca
    >>> s = Pooled()
    >>> e = s.evidence(ca.DM([0.9, 0.1]), ca.DM([2.0, 10.0]), ca.DM([4.0, 1.0]),
    ...                ca.DM([450.0, 0.0]))
    >>> [round(float(v), 4) for v in e.nz]   # s = (2.2, 2.8): the new module on the pool
    [1.6975, 1.2082]
    """

    name = "pooled"
    defaults = {"gate_power": 5.0, "usage_scale": 150.0}

    def evidence(self, lam, sig2, sq_err, z):
        """``sq_err_i / (2 s_i) + log s_i`` with the shrunk variances ``s_i``."""
        k = self.params.usage_scale
        s = (k * pooled_variance(lam, sig2) + z * sig2) / (k + z)
        return neg_log_likelihood(sq_err, s)


@register_strategy
class Cued(Bayes):
    """:class:`Bayes` with a MOSAIC responsibility predictor fed by a context cue.

    The predictor ``eta = softmax(Theta [1, cue])`` (``Theta``: n x 2, the strategy's
    state) is learned to predict the posterior, ``dTheta = cue_rate (lam - eta) [1, cue]^T``,
    and replaces the uniform prior of the HMM filter, so a learned cue recalls the right
    module at the start of a move. With no cue (``cue = 0`` throughout) the predictor can
    only learn the overall usage and the strategy reduces to a biased :class:`Bayes`.
    """

    name = "cued"

    def n_state(self, n):
        """The predictor's weights, n x 2, column-major."""
        return 2 * n

    def _eta(self, lam, z, cue):
        n = lam.numel()
        feat = ca.vertcat(1, cue)
        return soft_max(ca.mtimes(ca.reshape(z, n, 2), feat)), feat

    def prior(self, lam, z, cue):
        """The responsibility predictor's output eta."""
        return self._eta(lam, z, cue)[0]

    def _z_rate(self, lam, z, cue, sq_err, sig2):
        p = self.params
        eta, feat = self._eta(lam, z, cue)
        return ca.vec(p.cue_rate * ca.mtimes(lam - eta, feat.T))
