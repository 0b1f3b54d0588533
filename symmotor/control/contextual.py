"""Contextual gating: a learned, sticky prior over which module is expressed.

:class:`Contextual` is :class:`~symmotor.control.gating.Pooled` gating (a movement-integrated
likelihood from each module's forward-model errors, each module's variance pooled by its
experience, consolidation) whose HMM switching prior is learned from experience instead of
uniform. In the contextual-inference account of motor learning (COIN: Heald, Lengyel and
Wolpert, Nature 600, 2021) the context persists from one moment to the next (a sticky
transition prior), the stationary context probabilities follow how much each context has
been experienced, and what is expressed reverts toward those probabilities where the data
carry no information about the context. Here a module stands for a context and its
competent use ``z_i`` (seconds, :func:`~symmotor.control.gating.competent_use`) for the
experience of it::

    dlam_i = kappa lam_i (ebar - e_i) + q (pi_i - lam_i),
    pi_i = (z_i + a) / sum_j (z_j + a)

with ``q`` the switch rate (``GatingParams.switch_rate``: the stickiness is ``1 - q dt``
per step) and ``a`` the ``concentration`` (seconds of use a module is credited with
before it has any, so that an unused module keeps a prior of ``a / sum_j (z_j + a)``).
With uninformative errors (``e_i`` equal) lambda relaxes to ``pi``: the most experienced
module is expressed again, the mechanism COIN gives for spontaneous recovery. Channel
trials are not uninformative for these forward models (the documentation's
motor-adaptation paradigms page measures it over seeds 0-19: no spontaneous recovery), and
``concentration`` is not tuned.

Examples
--------
>>> import casadi as ca
>>> s = Contextual(concentration=10.0)
>>> [round(float(v), 3) for v in s.prior(ca.DM([0.5, 0.5]), ca.DM([90.0, 0.0]), 0.0).nz]
[0.909, 0.091]
"""
from __future__ import annotations

import casadi as ca

from symmotor.control.gating import Pooled, register_strategy
from symmotor.model.params import check_positive

__all__ = ["Contextual"]


@register_strategy
class Contextual(Pooled):
    """:class:`~symmotor.control.gating.Pooled` with the learned prior of the module
    docstring.

    Parameters
    ----------
    params : GatingParams, optional
        Constants (``Pooled``'s defaults otherwise).
    concentration : float
        ``a`` [s]: the use an unused module is credited with in the prior.
    **constants
        Fields of :class:`~symmotor.control.gating.GatingParams`.
    """

    name = "contextual"

    def __init__(self, params=None, concentration=10.0, **constants):
        super().__init__(params, **constants)
        check_positive("concentration", concentration)
        self.concentration = float(concentration)

    def prior(self, lam, z, cue):
        """Stationary probabilities that follow experience, ``(z + a) / sum(z + a)``."""
        w = z + self.concentration
        return w / ca.sum1(w)
