"""Floquet multipliers of periodic orbits: the flow map over one period by RK4, and the
eigenvalues of its monodromy matrix, dense or by Arnoldi on monodromy-vector products."""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from symmotor.analysis.stability.jacobians import _check_function, jacobian, jvp
from symmotor.analysis.stability.spectrum import DENSE_MAX, ArnoldiResult, arnoldi
from symmotor.model.simulate import make_integrator

__all__ = ["period_flow", "FloquetReport", "floquet_multipliers"]


def period_flow(rhs, period, substeps=200, time_dependent=False, name="flow"):
    """The flow map over one period, ``x(0), p -> x(T)``, with CasADi's RK4 integrator.

    Its forward sensitivity (``F.forward``) gives monodromy-vector products for
    :func:`floquet_multipliers`; RK4 (``rk``) is used because its sensitivities are exact
    derivatives of the discrete map (a variable-step integrator's are not).

    Parameters
    ----------
    rhs : casadi.Function
        ``rhs(x) -> xdot`` or ``rhs(x, p) -> xdot``; with ``time_dependent`` the first input
        is time: ``rhs(t, x[, p])``.
    period : float
        T > 0.
    substeps : int
        RK4 steps over the period.
    time_dependent : bool
        Whether ``rhs`` takes time first (periodic forcing).
    name : str
        Name of the returned Function.

    Returns
    -------
    casadi.Function
        ``flow(x0, p) -> xf`` (``p`` has zero size if ``rhs`` has none).
    """
    if not period > 0:
        raise ValueError(f"period must be > 0, got {period!r}")
    off = 1 if time_dependent else 0
    if rhs.n_in() not in (1 + off, 2 + off):
        raise ValueError(f"rhs must take {'(t, x[, p])' if off else '(x[, p])'}, got "
                         f"{rhs.n_in()} inputs")
    x = ca.SX.sym("x", rhs.sparsity_in(off))
    p = ca.SX.sym("p", rhs.sparsity_in(off + 1)) if rhs.n_in() == 2 + off else \
        ca.SX.sym("p", 0)
    t = ca.SX.sym("t")
    ins = ([t] if off else []) + [x] + ([p] if rhs.n_in() == 2 + off else [])
    dae = {"x": x, "p": p, "ode": rhs.call(ins)[0]}
    if off:
        dae["t"] = t
    I = make_integrator(f"{name}_rk", dae, [0.0, float(period)], "rk", substeps)
    X0, P = ca.MX.sym("x0", x.sparsity()), ca.MX.sym("p", p.sparsity())
    return ca.Function(name, [X0, P], [I(x0=X0, p=P)["xf"]], ["x0", "p"], ["xf"])


@dataclass(frozen=True, eq=False)
class FloquetReport:
    """Floquet multipliers of a periodic orbit.

    Parameters
    ----------
    multipliers : ndarray of complex
        Eigenvalues of the monodromy matrix, sorted by decreasing magnitude.
    method : str
        "dense" or "arnoldi".
    n : int
        State dimension.
    closure : float
        ``max |flow(x0) - x0|``: how well ``x0`` lies on a periodic orbit.
    trivial : int or None
        Index of the trivial multiplier (closest to 1) of an autonomous orbit; None for
        periodic forcing, which has none.
    period : float or None
        The period, if given; then ``exponents = log(multipliers) / period``.
    arnoldi : ArnoldiResult or None
        The Arnoldi run (convergence, residuals, start-vector seed); None when dense.
    """

    multipliers: np.ndarray
    method: str
    n: int
    closure: float
    trivial: int | None
    period: float | None
    arnoldi: ArnoldiResult | None = None

    @property
    def exponents(self):
        """Floquet exponents ``log(mu) / T`` (needs ``period``)."""
        if self.period is None:
            raise ValueError("exponents need the period")
        return np.log(self.multipliers.astype(complex)) / self.period

    @property
    def trivial_error(self):
        """``|mu_trivial - 1|``, an accuracy check of an autonomous orbit (None if none)."""
        return None if self.trivial is None else float(abs(self.multipliers[self.trivial]
                                                           - 1))

    @property
    def nontrivial(self):
        """Multipliers without the trivial one."""
        if self.trivial is None:
            return self.multipliers
        return np.delete(self.multipliers, self.trivial)

    def to_dict(self):
        """JSON-safe form."""
        return {"multipliers": [[float(m.real), float(m.imag)] for m in self.multipliers],
                "method": self.method, "n": int(self.n), "closure": self.closure,
                "trivial": self.trivial, "trivial_error": self.trivial_error,
                "period": self.period,
                "arnoldi": None if self.arnoldi is None else self.arnoldi.to_dict()}


def floquet_multipliers(flow, x0, *args, k=None, autonomous=False, period=None,
                        dense_max=DENSE_MAX, arnoldi_tol=0.0, ncv=None, maxiter=None,
                        seed=0):
    """Leading Floquet multipliers of a periodic orbit through ``x0``.

    The monodromy matrix ``M = d flow / d x0`` is applied matrix-free through the forward
    sensitivity of the integrator (:func:`jvp`) and its leading eigenvalues found by
    Arnoldi iteration; small systems may form ``M`` densely (:func:`jacobian`).

    Parameters
    ----------
    flow : casadi.Function
        One-period flow map, e.g. from :func:`period_flow`, state as input 0.
    x0 : array-like
        A point on the orbit.
    *args : array-like
        Remaining inputs of ``flow`` (parameters).
    k : int or None
        Number of multipliers (largest magnitude) by Arnoldi; None: all, densely, if
        ``n <= dense_max`` (else 6 by Arnoldi).
    autonomous : bool
        Mark the multiplier closest to 1 as the trivial one (autonomous orbit).
    period : float or None
        Period, for the exponents.
    dense_max : int
        Largest state for the dense path.
    arnoldi_tol : float
        ARPACK relative accuracy (0: machine precision).
    ncv : int or None
        Arnoldi basis size.
    maxiter : int or None
        ARPACK restart limit (ARPACK default if None).
    seed : int or None
        Seed of the Arnoldi start vector (:func:`arnoldi`); on no convergence the report
        holds the multipliers that converged and ``arnoldi.converged`` is False.

    Returns
    -------
    FloquetReport

    Examples
    --------
    The Hopf normal form has the limit cycle ``r = 1`` of period ``2 pi``; its
    non-trivial multiplier is ``exp(-4 pi)``:

    >>> import casadi as ca
    >>> import numpy as np
    >>> from symmotor.analysis.stability import floquet_multipliers, period_flow
    >>> z = ca.SX.sym("z", 2)
    >>> r2 = z[0] ** 2 + z[1] ** 2
    >>> F = ca.Function("hopf", [z], [ca.vertcat(z[0] - z[1] - z[0] * r2,
    ...                                          z[0] + z[1] - z[1] * r2)])
    >>> rep = floquet_multipliers(period_flow(F, 2 * np.pi, substeps=400), [1.0, 0.0], [],
    ...                           autonomous=True, period=2 * np.pi)
    >>> rep.method, rep.closure < 1e-8, rep.trivial_error < 1e-8
    ('dense', True, True)
    >>> print(f"{rep.nontrivial[0].real:.4e} vs {np.exp(-4 * np.pi):.4e}")
    3.4873e-06 vs 3.4873e-06
    """
    vals = _check_function(flow, (x0,) + args, 0, 0)
    n = flow.numel_in(0)
    if flow.numel_out(0) != n:
        raise ValueError(f"flow must map the state to itself: {n} inputs vs "
                         f"{flow.numel_out(0)} outputs")
    xf = np.asarray(ca.vec(flow.call(vals)[0]).full(), float).ravel()
    closure = float(np.max(np.abs(xf - np.asarray(vals[0].full()).ravel(order="F"))))
    if (k is None and n <= dense_max) or (k is not None and k >= n - 1):
        mu = np.linalg.eigvals(jacobian(flow, *vals))
        method = "dense"
        if k is not None:
            mu = mu[np.argsort(-np.abs(mu), kind="stable")[:int(k)]]
        run = None
    else:
        run = arnoldi(jvp(flow, *vals), 6 if k is None else int(k), "LM", seed=seed,
                      tol=arnoldi_tol, ncv=ncv, maxiter=maxiter)
        mu = run.values
        method = "arnoldi"
    mu = mu[np.lexsort((-mu.imag, -np.abs(mu)))].astype(complex)
    trivial = int(np.argmin(np.abs(mu - 1))) if autonomous and mu.size else None
    return FloquetReport(mu, method, int(n), closure, trivial,
                         None if period is None else float(period), run)

