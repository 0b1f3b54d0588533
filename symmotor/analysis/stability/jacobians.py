"""AD Jacobians of a ``casadi.Function`` at a point: the matrix ``A = dF/dX`` of (C.3),
dense, sparse or as matrix-free products.

:func:`jacobian` forms the matrix (CasADi's ``jac:`` factory, cached per Function);
:func:`jvp` applies it without forming it, by one forward-mode product per ``A @ v`` and
one reverse-mode product per ``A.T @ w``, for states too large for a matrix. The checks
of a Function's argument values and of coordinate selections (slices, index arrays,
boolean masks) that the other modules of :mod:`symmotor.analysis.stability` share are
here too.
"""
from __future__ import annotations

from collections import OrderedDict

import casadi as ca
import numpy as np
import scipy.sparse.linalg as spla

from symmotor.model.params import check_finite

__all__ = ["jacobian", "jvp"]


def _check_function(F, args, wrt, out):
    if not isinstance(F, ca.Function):
        raise TypeError(f"F must be a casadi.Function, got {type(F).__name__}")
    if len(args) != F.n_in():
        raise ValueError(f"{F.name()} takes {F.n_in()} inputs, got {len(args)} values "
                         f"(x and {len(args) - 1} extra arguments)")
    if not 0 <= wrt < F.n_in():
        raise ValueError(f"wrt must be an input index in [0, {F.n_in() - 1}], got {wrt!r}")
    if not 0 <= out < F.n_out():
        raise ValueError(f"out must be an output index in [0, {F.n_out() - 1}], got {out!r}")
    vals = []
    for i, a in enumerate(args):
        arr = check_finite(f"input {F.name_in(i)!r}", a)
        if arr.size != F.numel_in(i):
            raise ValueError(f"input {F.name_in(i)!r} of {F.name()} needs {F.numel_in(i)} "
                             f"numbers, got {arr.size}")
        vals.append(ca.DM(arr.reshape(F.size_in(i), order="F")))
    return vals


_JAC_CACHE: OrderedDict = OrderedDict()


def _jacobian_function(F, wrt, out):
    key = (id(F), wrt, out)
    hit = _JAC_CACHE.get(key)
    if hit is not None and hit[0] is F:
        _JAC_CACHE.move_to_end(key)
        return hit[1]
    J = F.factory(f"jac_{F.name()}", F.name_in(),
                  [f"jac:{F.name_out(out)}:{F.name_in(wrt)}"])
    _JAC_CACHE[key] = (F, J)
    while len(_JAC_CACHE) > 32:
        _JAC_CACHE.popitem(last=False)
    return J


def jacobian(F, x, *args, wrt=0, out=0, sparse=False):
    """AD Jacobian ``d F[out] / d input[wrt]`` at a point, the matrix A of (C.3).

    Parameters
    ----------
    F : casadi.Function
        Right-hand side, e.g. ``F(x, p) -> xdot``.
    x : array-like
        Value of the first input (the state).
    *args : array-like
        Values of the remaining inputs, in order.
    wrt : int
        Index of the input to differentiate with respect to (0: the state).
    out : int
        Index of the output to differentiate.
    sparse : bool
        Return a ``scipy.sparse.csc_matrix`` (structural zeros kept out) instead of a dense
        ``ndarray``.

    Returns
    -------
    ndarray or scipy.sparse.csc_matrix
        Shape ``(F.numel_out(out), F.numel_in(wrt))``.

    Examples
    --------
    A damped pendulum ``theta'' = -p sin(theta) - theta' / 2`` at the bottom:

    >>> import casadi as ca
    >>> from symmotor.analysis.stability import jacobian
    >>> x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    >>> F = ca.Function("F", [x, p], [ca.vertcat(x[1], -p * ca.sin(x[0]) - 0.5 * x[1])])
    >>> print(jacobian(F, [0.0, 0.0], 4.0))
    [[ 0.   1. ]
     [-4.  -0.5]]
    >>> jacobian(F, [0.0, 0.0], 4.0, sparse=True).nnz  # the structural zero stays out
    3
    """
    vals = _check_function(F, (x,) + args, wrt, out)
    J = _jacobian_function(F, wrt, out)(*vals)
    return J.sparse() if sparse else np.asarray(J.full(), dtype=float)


def jvp(F, x, *args, wrt=0, out=0):
    """Matrix-free Jacobian ``d F[out] / d input[wrt]`` as a ``LinearOperator``.

    ``A @ v`` is one forward-mode product (``F.forward(1)``), ``A.T @ w`` one reverse-mode
    product (``F.reverse(1)``); the Jacobian is never formed, so this scales to states
    where a dense ``A`` of (C.3) would not fit in memory.

    Parameters
    ----------
    F : casadi.Function
        Right-hand side, e.g. ``F(x, p) -> xdot``.
    x : array-like
        Value of the first input (the state).
    *args : array-like
        Values of the remaining inputs, in order.
    wrt : int
        Index of the input the products are taken in.
    out : int
        Index of the output.

    Returns
    -------
    scipy.sparse.linalg.LinearOperator
        Real, shape ``(F.numel_out(out), F.numel_in(wrt))``; complex vectors are applied to
        their real and imaginary parts.

    Examples
    --------
    >>> import casadi as ca
    >>> import numpy as np
    >>> from symmotor.analysis.stability import jvp
    >>> x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    >>> F = ca.Function("F", [x, p], [ca.vertcat(x[1], -p * ca.sin(x[0]) - 0.5 * x[1])])
    >>> print(jvp(F, [0.0, 0.0], 4.0) @ np.array([1.0, 0.0]))
    [ 0. -4.]
    """
    vals = _check_function(F, (x,) + args, wrt, out)
    nominal = F.call(vals)
    fwd, rev = F.forward(1), F.reverse(1)
    n_in, n_out = F.numel_in(wrt), F.numel_out(out)
    zeros_in = [ca.DM.zeros(F.sparsity_in(i)) for i in range(F.n_in())]
    zeros_out = [ca.DM.zeros(F.sparsity_out(j)) for j in range(F.n_out())]

    def _real(apply, v):
        v = np.asarray(v).ravel()
        if np.iscomplexobj(v):
            return apply(v.real) + 1j * apply(v.imag)
        return apply(v)

    def _mv(v):
        seeds = list(zeros_in)
        seeds[wrt] = ca.DM(np.asarray(v, float).reshape(F.size_in(wrt), order="F"))
        res = fwd.call(vals + nominal + seeds)[out]
        return np.asarray(ca.densify(res).full(), float).ravel(order="F")

    def _rmv(w):
        seeds = list(zeros_out)
        seeds[out] = ca.DM(np.asarray(w, float).reshape(F.size_out(out), order="F"))
        res = rev.call(vals + nominal + seeds)[wrt]
        return np.asarray(ca.densify(res).full(), float).ravel(order="F")

    return spla.LinearOperator((n_out, n_in), matvec=lambda v: _real(_mv, v),
                               rmatvec=lambda w: _real(_rmv, w), dtype=float)


def _indices(sel, n, name):
    if sel is None:
        return np.arange(n)
    if isinstance(sel, slice):
        return np.arange(n)[sel]
    arr = np.asarray(sel)
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise ValueError(f"{name} as a boolean mask must have shape ({n},), "
                             f"got {arr.shape}")
        return np.flatnonzero(arr)
    arr = arr.astype(int).ravel()
    if arr.size and (arr.min() < 0 or arr.max() >= n):
        raise ValueError(f"{name} indices must lie in [0, {n - 1}], got {arr.tolist()}")
    if np.unique(arr).size != arr.size:
        raise ValueError(f"{name} indices must not repeat, got {arr.tolist()}")
    return arr
