"""Gating strategies: how responsibilities lambda and variances sigma^2 evolve (5.4)-(5.6).

Every strategy implements one small interface, written in CasADi symbols so that the
same expressions drive the 5 ms discrete controller (Euler step of the rates) and the
continuous coupled system of chapter 8:

``rates(lam, sig2, sq_err, p) -> (dlam, dsig2)``
    time derivatives of the responsibilities and variances given each module's squared
    forward-prediction error ``sq_err_i = ||xdd - xdd_hat_i||^2``.

New strategies register with :func:`register`; :data:`STRATEGIES` maps names to classes.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .params import check_positive

__all__ = ["GatingParams", "Softmax", "Fixed", "STRATEGIES", "register", "get"]

STRATEGIES: dict = {}


def register(cls):
    """Class decorator adding a strategy to :data:`STRATEGIES` under ``cls.name``."""
    STRATEGIES[cls.name] = cls
    return cls


def get(name):
    """The strategy instance registered as ``name``."""
    if name not in STRATEGIES:
        raise ValueError(f"unknown gating strategy {name!r}; known: {sorted(STRATEGIES)}")
    return STRATEGIES[name]()


@dataclass(frozen=True)
class GatingParams:
    """Time constants of the responsibility and variance filters, (5.5)-(5.6).

    Parameters
    ----------
    tau_lambda : float
        Responsibility filter time constant [s] (2, section 7.5.2).
    tau_sigma : float
        Variance filter time constant [s] (100, section 7.5.2).
    variance_alpha : float
        Proportionality constant of (5.6): one half (SPEC item 4, (8.9)).
    """

    tau_lambda: float = 2.0
    tau_sigma: float = 100.0
    variance_alpha: float = 0.5

    def __post_init__(self):
        for name in ("tau_lambda", "tau_sigma", "variance_alpha"):
            check_positive(name, getattr(self, name))


def soft_max(sq_err, sig2):
    """Responsibility update signal exp(-e_i/s_i) / sum_j exp(-e_j/s_j), (5.4) with the
    minus sign of (5.5) (SPEC item 3); shifted by the minimum for numerical safety."""
    a = -sq_err / sig2
    a = a - ca.mmax(a)
    w = ca.exp(a)
    return w / ca.sum1(w)


@register
class Softmax:
    """The thesis's filtered soft-max gating, (5.4)-(5.6).

    ``dlam_i = (-lam_i + softmax_i) / tau_lambda``;
    ``dsig2_i = lam_i / tau_sigma * (-sig2_i + alpha * sq_err_i)``.
    """

    name = "softmax"

    def rates(self, lam, sig2, sq_err, p: GatingParams):
        """Rates of (5.5) and (5.6)."""
        dlam = (-lam + soft_max(sq_err, sig2)) / p.tau_lambda
        dsig2 = lam / p.tau_sigma * (-sig2 + p.variance_alpha * sq_err)
        return dlam, dsig2


@register
class Fixed:
    """Responsibilities held constant (tasks 1 and 2: one module, lambda = 1); the
    variances still follow (5.6), as the thesis computed them for tasks 3 and 4."""

    name = "fixed"

    def rates(self, lam, sig2, sq_err, p: GatingParams):
        """Zero responsibility rate; variance rate of (5.6)."""
        return 0 * lam, lam / p.tau_sigma * (-sig2 + p.variance_alpha * sq_err)
