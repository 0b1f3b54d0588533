"""Maps known only numerically (a cycle of simulated reaches, say) as CasADi Functions with
difference Jacobians, for the continuation routines of :mod:`symmotor.analysis.continuation`."""
from __future__ import annotations

import threading

import casadi as ca
import numpy as np

from symmotor.util.parallel import thread_map

__all__ = ["numeric_function", "NumericFunction"]


class NumericFunction(ca.Callback):
    """A numeric ``fun(x, *p)`` as a :class:`casadi.Function` with a Jacobian
    (see :func:`numeric_function`); ``evaluations`` counts the calls of ``fun``."""

    def __init__(self, name, fun, n, n_params, jacobian, h, central, parallel=False):
        ca.Callback.__init__(self)
        self._f, self._n, self._np, self._jacobian, self._h = fun, n, n_params, jacobian, h
        self._central, self._parallel = central, parallel
        self._keep = []  # the Jacobian callbacks handed to CasADi must stay alive
        self._count = threading.Lock()
        self.evaluations = 0
        self.construct(name, {})

    def get_n_in(self):
        """Inputs: x and the parameters (CasADi Callback interface)."""
        return 1 + self._np

    def get_n_out(self):
        """One output, the n-vector (CasADi Callback interface)."""
        return 1

    def get_sparsity_in(self, i):
        """Dense x (n) and scalar parameters (CasADi Callback interface)."""
        return ca.Sparsity.dense(self._n if i == 0 else 1, 1)

    def get_sparsity_out(self, i):
        """Dense n-vector (CasADi Callback interface)."""
        return ca.Sparsity.dense(self._n, 1)

    def value(self, x, params):
        """``fun(x, *params)`` as a float n-vector (NaN where ``fun`` overflowed)."""
        with self._count:
            self.evaluations += 1
        try:
            out = np.asarray(self._f(np.array(x, dtype=float), *params), dtype=float).ravel()
        except (FloatingPointError, ArithmeticError):
            return np.full(self._n, np.nan)
        if out.size != self._n:
            raise ValueError(f"{self.name()}: fun returned {out.size} numbers, expected "
                             f"{self._n}")
        return out

    def jacobians(self, x, params, nominal=None):
        """``[J_x, J_p1, ...]``: the user's ``jacobian``, or central or forward differences
        (forward ones from ``nominal = fun(x, *params)``)."""
        if self._jacobian is not None:
            parts = self._jacobian(np.array(x, dtype=float), *params)
            return [np.asarray(J, dtype=float).reshape(self._n, -1) for J in parts]
        with np.errstate(invalid="ignore", over="ignore"):  # inf - inf: NaN, step refused
            return self._differences(np.append(x, params), params, nominal)

    def _differences(self, y, params, nominal):
        x = y[:self._n]
        if not self._central and nominal is None:
            nominal = self.value(x, params)
        points = []
        for k in range(len(y)):
            h = self._h * max(1.0, abs(y[k]))
            for sign in ((1, -1) if self._central else (1,)):
                shifted = y.copy()
                shifted[k] += sign * h
                points.append((shifted, h))
        def at(point):
            return self.value(point[0][:self._n], point[0][self._n:])
        values = thread_map(at, points) if self._parallel else [at(p) for p in points]
        if self._central:
            cols = [(values[2 * k] - values[2 * k + 1]) / (2 * points[2 * k][1])
                    for k in range(len(y))]
        else:
            cols = [(values[k] - nominal) / points[k][1] for k in range(len(y))]
        J = np.column_stack(cols)
        return [J[:, :self._n]] + [J[:, self._n + j:self._n + j + 1] for j in range(self._np)]

    def eval(self, arg):
        """``[fun(x, *p)]`` (CasADi Callback interface)."""
        x = np.asarray(arg[0], dtype=float).ravel()
        return [ca.DM(self.value(x, [float(a) for a in arg[1:]]))]

    def has_jacobian(self):
        """True: CasADi asks :meth:`get_jacobian` for derivatives."""
        return True

    def get_jacobian(self, name, inames, onames, opts):
        """The Jacobian as a Function of ``(x, p..., nominal output)`` (CasADi Callback
        interface; kept alive by this object)."""
        jac = _NumericJacobian(name, self)
        self._keep.append(jac)
        return jac


class _NumericJacobian(ca.Callback):
    """Jacobian of a :class:`NumericFunction`: inputs ``(x, p..., nominal output)``,
    outputs ``(J_x, J_p...)``."""

    def __init__(self, name, parent):
        ca.Callback.__init__(self)
        self._parent = parent
        self.construct(name, {})

    def get_n_in(self):
        return 2 + self._parent._np

    def get_n_out(self):
        return 1 + self._parent._np

    def get_sparsity_in(self, i):
        n = self._parent._n
        if i == 0:
            return ca.Sparsity.dense(n, 1)
        return ca.Sparsity.dense(1, 1) if i <= self._parent._np else ca.Sparsity.dense(n, 1)

    def get_sparsity_out(self, i):
        n = self._parent._n
        return ca.Sparsity.dense(n, n if i == 0 else 1)

    def eval(self, arg):
        x = np.asarray(arg[0], dtype=float).ravel()
        params = [float(a) for a in arg[1:1 + self._parent._np]]
        nominal = np.asarray(arg[1 + self._parent._np], dtype=float).ravel()
        return [ca.DM(J) for J in self._parent.jacobians(x, params, nominal)]


def numeric_function(fun, n, n_params=1, *, jacobian=None, h=1e-6, central=True,
                     parallel=False, name="numeric"):
    """Wrap a numeric ``fun(x, *p)`` (e.g. a map computed by simulation) as a
    :class:`casadi.Function` that the continuation routines accept.

    Its Jacobian is ``jacobian(x, *p)`` if given, else central differences with the step
    ``h max(1, |y_k|)`` in each of the n + n_params inputs (2 (n + n_params) calls of
    ``fun``; forward differences, ``central=False``: n + n_params calls). A
    ``FloatingPointError`` or ``ArithmeticError`` raised by ``fun`` gives NaN, so the
    continuation refuses that step and shortens it. The continuation routines recognise
    the Function and correct with chord iterations (the Jacobian of the previous branch
    point is kept while the residual falls fast; one Jacobian per branch point in
    practice). The Function is evaluated numerically only (no code generation, no
    symbolic second derivatives): :func:`continue_equilibria` and
    :func:`continue_fixed_points` work with it, :func:`continue_special_point` needs
    symbolic second derivatives and does not.

    Parameters
    ----------
    fun : callable
        ``fun(x, *p) -> array`` of n numbers, ``x`` a float n-vector, each ``p`` a float.
    n : int
        Size of ``x`` and of the output.
    n_params : int, default 1
        Number of scalar parameters.
    jacobian : callable, optional
        ``jacobian(x, *p) -> (J_x (n, n), J_p1 (n,), ...)``.
    h : float, default 1e-6
        Relative difference step (error ~ ``h**2`` times the third derivative for central
        differences, ``h`` times the second for forward ones: take ~1e-8 then).
    central : bool, default True
        Central (True) or forward differences.
    parallel : bool, default False
        Evaluate the difference points side by side in threads
        (:func:`symmotor.util.parallel.thread_map`; the same numbers). Only for a ``fun``
        that may be called from several threads at once and spends its time in code that
        releases the interpreter lock (e.g. compiled reaches called through ``ctypes``).
    name : str
        Name of the Function.

    Returns
    -------
    NumericFunction
        A :class:`casadi.Function` (keep a reference while it is used); ``evaluations``
        counts the calls of ``fun``.

    Examples
    --------
    >>> from symmotor.analysis.continuation import continue_fixed_points
    >>> P = numeric_function(lambda x, r: r * x * (1 - x), 1)
    >>> flip = continue_fixed_points(P, [0.5], 2.0, 3.5, tol=1e-9).special[0]
    >>> flip.kind, abs(flip.p - 3.0) < 1e-6
    ('flip', True)
    """
    if not callable(fun):
        raise ValueError(f"fun must be callable, got {type(fun).__name__}")
    for label, value, low in (("n", n, 1), ("n_params", n_params, 0)):
        if int(value) != value or value < low:
            raise ValueError(f"{label} must be an integer >= {low}, got {value!r}")
    if jacobian is not None and not callable(jacobian):
        raise ValueError(f"jacobian must be callable or None, got {type(jacobian).__name__}")
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"h must be finite and > 0, got {h!r}")
    return NumericFunction(name, fun, int(n), int(n_params), jacobian, float(h),
                           bool(central), bool(parallel))
