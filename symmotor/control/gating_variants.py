"""Gating strategies derived from :class:`~symmotor.control.gating.Consolidating` that
change one part of it: the likelihood (:class:`Shared`), the variance filter
(:class:`Robust`), what an inexperienced module learns from (:class:`Novelty`) or the
measure of competence (:class:`Calibrated`).

Each is registered under its name (``"shared"``, ``"robust"``, ``"novelty"``,
``"calibrated"``) when :mod:`symmotor.control` is imported, so
:func:`~symmotor.control.gating.get_strategy` and ``Controller(..., strategy=name)`` resolve
them; the README's Retention across seeds section reports their results on task 3.

Examples
--------
>>> import casadi as ca
>>> from symmotor.control.gating import get_strategy
>>> type(get_strategy("robust")).__name__
'Robust'
>>> e = Shared().evidence(ca.DM([0.5, 0.5]), ca.DM([1.0, 3.0]), ca.DM([2.0, 4.0]),
...                       ca.DM.zeros(2))
>>> [round(float(v), 4) for v in e.nz]   # the errors over 2 sigbar^2 = 4
[0.5, 1.0]
"""
from __future__ import annotations

import casadi as ca

from symmotor.control.gating import (Consolidating, Pooled, _variance_rate, pooled_variance,
                                     register_strategy)
from symmotor.model.params import check_positive

__all__ = ["Shared", "Robust", "Novelty", "Calibrated"]


@register_strategy
class Shared(Pooled):
    """:class:`~symmotor.control.gating.Pooled` with every module treated as new: each
    module's error is measured on one scale,
    :func:`~symmotor.control.gating.pooled_variance`::

        e_i = sq_err_i / (2 sigbar^2)

    It has :class:`~symmotor.control.gating.Pooled`'s constants. Between two trained
    modules it discards what their own variances say.
    """

    name = "shared"

    def evidence(self, lam, sig2, sq_err, z):
        """``sq_err_i / (2 sigbar^2)``: the errors on the common scale."""
        return sq_err / (2 * pooled_variance(lam, sig2))


@register_strategy
class Robust(Consolidating):
    """:class:`~symmotor.control.gating.Consolidating` with a robust noise estimate: a
    module's variance learns only from the data it explains.

    The filtered variance of (5.6) is gated by the responsibility alone, so a module that
    stays responsible when a new context arrives learns the new, large errors as its noise
    (its variance inflates), and a module with a large variance explains more data: it
    keeps the new context and is re-trained on it. Here each error also counts in proportion
    to the probability that it is an inlier of the module's own noise, the present
    :func:`~symmotor.control.gating.competence` ``c_i`` (robust M-estimation: a weight that
    vanishes for outliers, Huber 1981; the same weighting as an outlier-robust Kalman
    filter)::

        dsig2_i = lam_i c_i / tau_sigma (-sig2_i + alpha sq_err_i)

    Responsibilities, learning gates and consolidation are those of
    :class:`~symmotor.control.gating.Consolidating`; only the variances differ."""

    name = "robust"

    def variance_rate(self, lam, sig2, sq_err, z):
        """(5.6) gated by the competent use ``lam_i c_i``."""
        return _variance_rate(lam * self.competence(sq_err, sig2), sig2, sq_err, self.params)


@register_strategy
class Novelty(Consolidating):
    """:class:`~symmotor.control.gating.Consolidating` in which an inexperienced module also
    learns, in its forward model and its noise level, from data that no other module
    explains.

    Under the responsibility gate alone a new, empty module never learns a new context while
    a trained module keeps the responsibility (``lam ~ 0.007``, gated by ``lam **
    gate_power``): the trained module is then re-trained on the new context. Context
    inference with creation of new contexts (COIN, Heald, Lengyel and Wolpert 2021) instead
    infers a new context when the data are not explained by the known ones, and learns the
    new context's model from them. Here the unused module plays the new context: with
    ``c_j`` the present :func:`~symmotor.control.gating.competence` of module j and ``z_i``
    its competent use,

        nu_i = prod_{j != i} (1 - c_j)          no other module explains the sample
        f_i  = 1 / (1 + z_i / usage_scale)      module i is inexperienced
        forward-model gate:  g_i + (1 - g_i) nu_i f_i
        variance gate:       lam_i + (1 - lam_i) nu_i f_i   (in (5.6))

    with ``g_i`` the consolidating gate
    (:meth:`~symmotor.control.gating.Consolidating.learning_gain`). The forward model and
    the variance of module i thus learn the unexplained data as they would if module i were
    responsible, so the evidence can turn to it; its inverse model (whose output enters the
    arm only in proportion to ``lam_i``, so that it must not learn a feedback error it
    cannot act on) keeps ``g_i``. A module that explains the data (``c_j ~ 1``) or is
    experienced (``z_i >> usage_scale``) is not affected; with one module ``nu = 1`` and the
    gate is 1 (the module is then responsible anyway)."""

    name = "novelty"

    def _novel(self, sq_err, sig2, z):
        """``nu_i f_i``: the sample is explained by no other module, module i is new."""
        miss = 1 - self.competence(sq_err, sig2)
        n = miss.numel()
        others = [1] * n
        for i in range(n):
            for j in range(n):
                if j != i:
                    others[i] = others[i] * miss[j]
        return ca.vertcat(*others) / (1 + z / self.params.usage_scale)

    def fd_learning_gain(self, lam, z, sq_err, sig2, gain):
        """``g_i + (1 - g_i) nu_i f_i``."""
        return gain + (1 - gain) * self._novel(sq_err, sig2, z)

    def variance_rate(self, lam, sig2, sq_err, z):
        """(5.6) gated by ``lam_i + (1 - lam_i) nu_i f_i``."""
        gate = lam + (1 - lam) * self._novel(sq_err, sig2, z)
        return _variance_rate(gate, sig2, sq_err, self.params)


@register_strategy
class Calibrated(Consolidating):
    """:class:`~symmotor.control.gating.Consolidating` with competence judged against the
    module's own noise.

    :func:`~symmotor.control.gating.competence` compares the error with one fixed scale
    (``competence_sq_err``): a module whose own-context errors are larger than that scale
    counts as missing its own data, so consolidation (which acts in proportion to the miss)
    also slows the refinement of the module that is learning the new context. Here the error
    is measured in units of the module's filtered variance, the noise level it has learned
    (5.6)::

        c_i = exp(-sq_err_i / (2 noise_multiple sig2_i))

    the Gaussian likelihood ratio of the error under the module's own noise against a
    perfect prediction, widened by ``noise_multiple``: errors within a module's noise are
    its own data (it keeps refining them and they count as competent use), errors far
    beyond it are another context's (consolidation shields the module from them).

    Parameters
    ----------
    params : GatingParams, optional
        Constants (``competence_sq_err`` is not used).
    noise_multiple : float
        Width of "within the module's noise", in variances (> 0).
    **constants
        Fields of :class:`~symmotor.control.gating.GatingParams`.
    """

    name = "calibrated"

    def __init__(self, params=None, noise_multiple=2.0, **constants):
        super().__init__(params, **constants)
        check_positive("noise_multiple", noise_multiple)
        self.noise_multiple = float(noise_multiple)

    def competence(self, sq_err, sig2):
        """``exp(-sq_err / (2 noise_multiple sig2))``."""
        return ca.exp(-sq_err / (2 * self.noise_multiple * sig2))
