"""Equilibria ``F(x, *args) = 0`` (C.1) by Newton's method (``casadi.rootfinder``), with
the coordinates along a neutral manifold held at their guessed values."""
from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sps

from symmotor.analysis.stability.jacobians import _check_function, _indices

__all__ = ["find_equilibrium", "EquilibriumError"]


class EquilibriumError(RuntimeError):
    """Newton's method did not find an equilibrium to the requested tolerance."""


# Tracebacks, doctests and pickles name the error by its public path.
EquilibriumError.__module__ = "symmotor.analysis.stability"


def find_equilibrium(F, guess, *args, free=None, equations=None, out=0, tol=1e-12,
                     residual_tol=1e-8, max_iter=50, linear_solver="csparse"):
    """An equilibrium ``F(x, *args) = 0`` (C.1) by Newton's method (``casadi.rootfinder``).

    Where the equilibrium is not isolated (a neutral manifold, e.g. the weights
    ``lambda_1 v_1 + lambda_2 v_2 = v*`` of chapter 8), fix the coordinates along the
    manifold at their ``guess`` values by leaving them out of ``free``; Newton then solves
    the ``equations`` (by default the rows of the free coordinates) for the free
    coordinates, and every row of ``F`` is checked afterwards.

    Parameters
    ----------
    F : casadi.Function
        Right-hand side with the state as input 0.
    guess : array-like
        Starting state (and the values of the fixed coordinates).
    *args : array-like
        Values of the remaining inputs of ``F``, held constant.
    free : slice, index array, boolean mask or None
        Coordinates Newton may move; all of them if None.
    equations : slice, index array, boolean mask or None
        Rows of ``F`` that Newton solves; the same indices as ``free`` if None. Must be as
        many as the free coordinates.
    out : int
        Output of ``F`` holding the rate.
    tol : float
        Newton stopping tolerance on ``max |F_equations|``.
    residual_tol : float
        Largest ``max |F|`` over all rows accepted at the end.
    max_iter : int
        Newton iteration limit.
    linear_solver : str
        CasADi linear solver for the Newton steps ("csparse" suits large sparse states).

    Returns
    -------
    ndarray
        The equilibrium state, same size as ``guess``.

    Raises
    ------
    EquilibriumError
        If Newton does not converge or a row of ``F`` exceeds ``residual_tol``.

    Examples
    --------
    The pendulum's upright equilibrium, from a nearby guess:

    >>> import casadi as ca
    >>> import numpy as np
    >>> from symmotor.analysis.stability import find_equilibrium
    >>> x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    >>> F = ca.Function("F", [x, p], [ca.vertcat(x[1], -p * ca.sin(x[0]) - 0.5 * x[1])])
    >>> x_eq = find_equilibrium(F, [3.0, 0.1], 4.0)
    >>> bool(np.allclose(x_eq, [np.pi, 0.0], rtol=0, atol=1e-12))
    True

    Holding ``theta`` at its guess and solving only the second row for ``theta'``:

    >>> print(find_equilibrium(F, [0.0, 0.3], 4.0, free=[1], equations=[1]))
    [0. 0.]
    """
    vals = _check_function(F, (guess,) + args, 0, out)
    x0 = np.asarray(vals[0].full(), float).ravel(order="F")
    n = x0.size
    free_i = _indices(free, n, "free")
    eq_i = free_i if equations is None else _indices(equations, F.numel_out(out),
                                                     "equations")
    if eq_i.size != free_i.size:
        raise ValueError(f"equations ({eq_i.size}) must be as many as free coordinates "
                         f"({free_i.size})")
    if free_i.size == 0:
        raise ValueError("free selects no coordinate")
    z = ca.MX.sym("z", int(free_i.size))
    xfix = ca.MX.sym("x_fixed", n)
    syms = [ca.MX.sym(F.name_in(i), F.sparsity_in(i)) for i in range(1, F.n_in())]
    sel = np.zeros((n, free_i.size))
    sel[free_i, np.arange(free_i.size)] = 1.0
    keep = np.ones(n)
    keep[free_i] = 0.0
    xfull = ca.DM(keep) * xfix + ca.mtimes(ca.DM(sps.csc_matrix(sel)), z)
    res = F.call([ca.reshape(xfull, F.size_in(0))] + syms)[out]
    res = ca.vec(res)[eq_i.tolist()]
    G = ca.Function("equilibrium_residual", [z, xfix] + syms, [res])
    rf = ca.rootfinder("equilibrium", "newton", G,
                       {"abstol": tol, "max_iter": int(max_iter), "error_on_fail": False,
                        "linear_solver": linear_solver})
    try:
        zs = rf(ca.DM(x0[free_i]), ca.DM(x0), *vals[1:])
    except RuntimeError as exc:
        hint = ("the Jacobian of the free equations is singular: if the equilibrium is "
                "not isolated, fix the coordinates along the neutral manifold by leaving "
                "them out of `free`" if "singular" in str(exc) else "see the cause")
        raise EquilibriumError(f"Newton failed for {F.name()} from the given guess; "
                               f"{hint}. CasADi: {str(exc).strip()}") from exc
    stats = rf.stats()
    x = x0.copy()
    x[free_i] = np.asarray(zs.full(), float).ravel()
    r = np.asarray(ca.vec(F.call([ca.DM(x.reshape(F.size_in(0), order="F"))]
                                 + vals[1:])[out]).full(), float).ravel()
    rmax = float(np.max(np.abs(r))) if r.size else 0.0
    if not stats.get("success", False) or not np.isfinite(x).all():
        raise EquilibriumError(
            f"Newton did not converge for {F.name()}: {stats.get('return_status')} after "
            f"{stats.get('iter_count')} iterations (max_iter={max_iter}, tol={tol}); "
            f"max |F| = {rmax:.3g}. If the equilibrium is not isolated, fix the "
            f"coordinates along the neutral manifold by leaving them out of `free`.")
    if not rmax <= residual_tol:
        worst = int(np.argmax(np.abs(r)))
        raise EquilibriumError(
            f"Newton converged on the chosen equations of {F.name()}, but row {worst} of F "
            f"has |F| = {rmax:.3g} > residual_tol={residual_tol}: the fixed coordinates "
            f"are not on an equilibrium.")
    return x
