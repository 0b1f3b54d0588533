"""Numerical continuation and bifurcation detection on CasADi derivatives.

Recipe:

1. Write the rate ``F(x, p)`` (equilibria, ``F = 0``) or the map ``P(x, p)`` (fixed points,
   ``P(x, p) = x``, e.g. a cycle map) as a :class:`casadi.Function` of an n-vector ``x`` and
   a scalar ``p``.
2. Trace the branch from a known solution ``(x0, p0)`` towards ``p_stop`` with
   :func:`continue_equilibria` or :func:`continue_fixed_points`: a pseudo-arclength
   predictor-corrector on ``G(x, p) = 0`` (``G = F`` or ``G = P - x``) whose tangent and
   Newton steps solve the bordered system ``[G_x G_p; t^T]`` built by CasADi AD, with
   adaptive steps.
3. Read the :class:`Branch`: ``p``, ``x``, eigenvalues and ``stable`` for every point, and the
   :class:`SpecialPoint` s (``fold``, ``hopf``; for maps ``fold``, ``flip``,
   ``neimark_sacker``), located by Brent's method (bisection/secant) on a sign-changing
   test function and inserted into the arrays where they lie.
   :meth:`Branch.segments` splits the branch into runs of equal stability for plotting.
4. Follow a special point in a second parameter with :func:`continue_special_point`, which
   continues the extended system ``G = 0, (A - lambda) v = 0, <v0, v> = 1`` (``A = G_x`` or
   ``P_x``, ``lambda`` the critical eigenvalue) with the same predictor-corrector.
5. A map known only numerically (a cycle of simulated reaches, say) becomes a Function
   with :func:`numeric_function`: difference Jacobians, and chord corrections that reuse
   the Jacobian of the previous branch point, so that a branch point costs about one
   Jacobian. For a large state, pass ``eigenvalues`` (e.g. Arnoldi on Jacobian-vector
   products, :func:`symmotor.analysis.stability.arnoldi`) for the stability of each point.

An SX Function is differentiated in SX (expanded); an MX Function (e.g. one built from
the controller's networks) in MX.
"""
from __future__ import annotations

import math
import textwrap
import threading
from dataclasses import dataclass
from typing import Callable, Iterator

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from symmotor.util.parallel import thread_map

__all__ = ["Branch", "SpecialPoint", "Curve", "continue_equilibria", "continue_fixed_points",
           "continue_special_point", "numeric_function", "NumericFunction"]

EQUILIBRIUM, FIXED_POINT = "equilibrium", "fixed_point"
_COS_MIN = 0.9          # consecutive tangents must agree this well, else the step is refused
_FAST_NEWTON = 3        # Newton iterations counted as fast convergence: the step grows
_FAST_CHORD = 5         # the same for chord iterations (linear convergence)
_CHORD_RATE = 0.25      # a chord iteration must shrink the residual this much, else Newton
_DIVERGED = 10.0        # a residual growing this much (and beyond 1) ends the correction
_CHORD_REFRESH = 2      # fresh Jacobians a continuation step may take before it is shortened
_GROW, _SHRINK = 1.5, 0.5
_VERIFY = 1e-3          # a located root must shrink |test| by this factor (else: a jump)

_OPTION_DOCS = {
    "step": "step : float, default 0.05\n    Initial pseudo-arclength step in (x, p).\n",
    "min_step": "min_step : float, default 1e-6\n    Continuation stops when failed"
                " corrections shrink the step below this.\n",
    "max_step": "max_step : float, default 0.2\n    Largest step; steps grow after fast"
                " Newton convergence.\n",
    "max_points": "max_points : int, default 500\n    Number of regular points after which"
                  " continuation stops (located special points come on top).\n",
    "tol": "tol : float, default 1e-10\n    Newton tolerance on the residual (inf-norm).\n",
    "max_newton": "max_newton : int, default 8\n    Newton iterations per correction.\n",
    "direction": "direction : {1, -1}, default 1\n    1 starts towards ``p_stop``, -1 away"
                 " from it.\n",
    "locate_tol": "locate_tol : float, default 1e-10\n    Tolerance of the special-point"
                  " location along the branch (about the error in p).\n",
    "imag_tol": "imag_tol : float, default 1e-8\n    Eigenvalues with ``|Im| <= imag_tol *"
                " max(1, |lambda|)`` count as real: a real pair crossing (neutral saddle) is"
                " no Hopf point.\n",
    "eigenvalues": "eigenvalues : callable, optional\n    ``eigenvalues(x, p) -> array`` (e.g."
                   " Arnoldi for large n) replacing the dense spectrum of ``A`` for"
                   " stability and test functions.\n",
}
_TRACE_OPTIONS = ("step", "min_step", "max_step", "max_points", "tol", "max_newton", "direction")


def _with_options(*names):
    """Insert the documentation of the named options at the ``<options>`` line."""
    def decorate(function):
        text = textwrap.indent("".join(_OPTION_DOCS[n] for n in names), "    ")
        function.__doc__ = function.__doc__.replace("    <options>\n", text)
        return function
    return decorate


@dataclass(frozen=True)
class _Settings:
    step: float = 0.05
    min_step: float = 1e-6
    max_step: float = 0.2
    max_points: int = 500
    tol: float = 1e-10
    max_newton: int = 8
    direction: int = 1
    locate_tol: float = 1e-10
    imag_tol: float = 1e-8

    def __post_init__(self):
        for name in ("step", "min_step", "max_step", "tol", "locate_tol"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not self.min_step <= self.step <= self.max_step:
            raise ValueError(f"step must lie in [min_step, max_step] = [{self.min_step:g}, "
                             f"{self.max_step:g}], got {self.step:g}")
        for name, low in (("max_points", 2), ("max_newton", 1)):
            value = getattr(self, name)
            if int(value) != value or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.direction not in (1, -1):
            raise ValueError(f"direction must be 1 or -1, got {self.direction!r}")
        if not (np.isfinite(self.imag_tol) and self.imag_tol >= 0):
            raise ValueError(f"imag_tol must be finite and >= 0, got {self.imag_tol!r}")


# --------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class SpecialPoint:
    """A located special point: ``kind``, parameter ``p``, state ``x``, its ``index`` in the
    branch arrays, and ``data`` (``frequency`` [rad/s] and ``frequency_hz`` of a Hopf point,
    ``theta`` [rad] of a Neimark-Sacker point)."""

    kind: str
    p: float
    x: np.ndarray
    index: int
    data: dict

    def to_dict(self) -> dict:
        """JSON-serialisable copy.

        Returns
        -------
        dict
            ``kind``, ``p``, ``x`` (list), ``index`` and ``data``.

        Examples
        --------
        >>> SpecialPoint("fold", 0.0, np.array([0.0]), 3, {}).to_dict()["x"]
        [0.0]
        """
        return {"kind": self.kind, "p": float(self.p), "x": self.x.tolist(),
                "index": int(self.index), "data": {k: float(v) for k, v in self.data.items()}}


@dataclass(frozen=True, eq=False)
class Branch:
    """A continued branch of m points: ``p`` (m,), ``x`` (m, n), ``stable`` (m,) bool,
    ``eigenvalues`` (m, k) complex (sorted by decreasing real part for equilibria, modulus
    for fixed points), ``kind`` ('equilibrium' or 'fixed_point'), the located ``special``
    points (marginal, hence ``stable`` False there) and why it ended, ``stop`` ('p_stop',
    'max_points' or 'min_step')."""

    p: np.ndarray
    x: np.ndarray
    stable: np.ndarray
    eigenvalues: np.ndarray
    kind: str
    special: tuple
    stop: str

    def to_dict(self) -> dict:
        """JSON-serialisable copy; eigenvalues split into real and imaginary parts.

        Returns
        -------
        dict
            ``kind``, ``stop``, ``p``, ``x``, ``stable``, ``eigenvalues_real``,
            ``eigenvalues_imag`` (nested lists) and ``special`` (list of dicts).

        Examples
        --------
        >>> import json
        >>> x, p = ca.SX.sym("x"), ca.SX.sym("p")
        >>> branch = continue_equilibria(ca.Function("F", [x, p], [p - x]), [0.0], 0.0, 1.0)
        >>> sorted(json.loads(json.dumps(branch.to_dict())))[:3]
        ['eigenvalues_imag', 'eigenvalues_real', 'kind']
        """
        return {"kind": self.kind, "stop": self.stop, "p": self.p.tolist(),
                "x": self.x.tolist(), "stable": self.stable.tolist(),
                "eigenvalues_real": self.eigenvalues.real.tolist(),
                "eigenvalues_imag": self.eigenvalues.imag.tolist(),
                "special": [s.to_dict() for s in self.special]}

    def segments(self) -> Iterator[tuple[np.ndarray, np.ndarray, bool]]:
        """Runs of equal stability, ``(p, x, stable)``, for solid/dashed plotting.

        Consecutive runs share their boundary point (the special point if there is one), so
        that the plotted lines join.

        Returns
        -------
        iterator of (numpy.ndarray, numpy.ndarray, bool)
            Parameter values, states and the stability of each run, in branch order.

        Examples
        --------
        >>> x, r = ca.SX.sym("x"), ca.SX.sym("r")
        >>> logistic = ca.Function("P", [x, r], [r * x * (1 - x)])
        >>> branch = continue_fixed_points(logistic, [0.5], 2.0, 3.5)  # flip at r = 3
        >>> [(round(float(p[0]), 9), round(float(p[-1]), 9), stable)
        ...  for p, _, stable in branch.segments()]
        [(2.0, 3.0, True), (3.0, 3.5, False)]
        """
        for idx, stable in self.runs():
            yield self.p[idx], self.x[idx], stable

    def runs(self) -> Iterator[tuple[np.ndarray, bool]]:
        """Index arrays of the runs of :meth:`segments`, with their stability (to plot any
        other quantity of the branch solid and dashed alike)."""
        m = len(self.p)
        change = list(np.flatnonzero(self.stable[1:] != self.stable[:-1]) + 1)
        special = {s.index for s in self.special}
        for a, b in zip([0] + change, change + [m]):
            lo = a - 1 if a > 0 and a - 1 in special else a
            hi = b + 1 if b < m and b - 1 not in special else b
            yield np.arange(lo, hi), bool(self.stable[a])


@dataclass(frozen=True, eq=False)
class Curve:
    """A two-parameter curve of special points: ``p1``, ``p2`` (m,), ``x`` (m, n), ``kind``,
    the critical ``eigenvalue`` (m,) complex along it (``i*omega`` on a Hopf curve,
    ``exp(i*theta)`` on a Neimark-Sacker curve) and ``stop`` as for :class:`Branch`."""

    p1: np.ndarray
    p2: np.ndarray
    x: np.ndarray
    kind: str
    eigenvalue: np.ndarray
    stop: str


# --------------------------------------------------------------------------- numerics
class _System:
    """Residual ``G(z, q)`` (N equations, N unknowns z, parameter q) and ``[G_z G_q]`` by AD.

    The last few evaluations are kept: the tracer asks for the Jacobian at the corrected
    point again for its tangent and the tests, which matters when ``G`` is a simulation
    (:func:`numeric_function`)."""

    _KEEP_BYTES = 5e7  # recent evaluations kept: at least 4, up to ~50 MB of Jacobians

    def __init__(self, size: int, build: Callable, expand: bool = False, chord: bool = False):
        z, q = ca.MX.sym("z", size), ca.MX.sym("q")
        g = ca.vec(build(z, q))
        if expand:  # F is an SX Function: differentiate the system in SX (much faster)
            G = ca.Function("G", [z, q], [g]).expand()
            z, q = ca.SX.sym("z", size), ca.SX.sym("q")
            g = G(z, q)
        self._fun = ca.Function("G", [z, q], [g, ca.jacobian(g, ca.vertcat(z, q))])
        self._residual = ca.Function("g", [z, q], [g])
        self.chord = chord  # Newton reuses Jacobians (G is a simulation)
        self._cache = {}

    def __call__(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = np.asarray(y, dtype=float).tobytes()
        if key not in self._cache:
            g, jac = self._fun(y[:-1], y[-1])
            if len(self._cache) >= max(4, self._KEEP_BYTES // (8 * jac.numel() + 1)):
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = (g.full().ravel(), jac.full())
        g, jac = self._cache[key]
        return g.copy(), jac.copy()

    def residual(self, y: np.ndarray) -> np.ndarray:
        """``G(y)`` alone (no Jacobian)."""
        key = np.asarray(y, dtype=float).tobytes()
        if key in self._cache:
            return self._cache[key][0].copy()
        return self._residual(y[:-1], y[-1]).full().ravel()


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


def _norm(v: np.ndarray) -> float:
    return float(np.max(np.abs(v))) if len(v) else 0.0


def _solve(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.solve(matrix, rhs)
    except np.linalg.LinAlgError:  # singular: least-norm step
        return np.linalg.lstsq(matrix, rhs, rcond=None)[0]


def _correct(system: _System, guess, a, b, settings: _Settings, jac=None):
    """Newton on ``G(y) = 0, a.y = b`` (the bordered system); returns (y, iterations, ok).

    For a system marked ``chord`` (a simulation, :func:`numeric_function`) the Jacobian
    ``jac`` of a nearby point (or the one at ``guess``) is kept while the residual falls
    fast enough and refreshed where it does not; otherwise every iteration is Newton's."""
    def bordered(y):
        g, jac = system(y)
        return np.append(g, a @ y - b), np.vstack([jac, a])

    y = np.array(guess, dtype=float)
    if system.chord:
        return _correct_chord(system, y, a, b, settings, jac)
    r, jac = bordered(y)
    for iteration in range(1, settings.max_newton + 1):
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(jac))):
            break
        dy = _solve(jac, -r)
        y = y + dy
        r, jac = bordered(y)
        if _norm(r) <= settings.tol and _norm(dy) <= math.sqrt(settings.tol) * (1 + _norm(y)):
            return y, iteration, True
    return y, settings.max_newton, False


def _correct_chord(system: _System, y, a, b, settings: _Settings, jac):
    def residual(y):
        return np.append(system.residual(y), a @ y - b)

    r = residual(y)
    stepping, refreshed = jac is not None, 0
    J = np.vstack([system(y)[1] if jac is None else jac, a])
    for iteration in range(1, settings.max_newton + 1):
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
            break
        dy = _solve(J, -r)
        r_new = residual(y + dy)
        y = y + dy
        if _norm(r_new) <= settings.tol and _norm(dy) <= math.sqrt(settings.tol) * (1 + _norm(y)):
            return y, iteration, True
        if not np.all(np.isfinite(r_new)) or _norm(r_new) > max(_DIVERGED * _norm(r), 1.0):
            break  # diverging: the step is too long
        if _norm(r_new) > _CHORD_RATE * _norm(r):  # slow: a Newton step from here
            refreshed += 1
            if stepping and refreshed > _CHORD_REFRESH:
                break  # still slow with fresh Jacobians: a shorter step is cheaper
            J = np.vstack([system(y)[1], a])
        r = r_new
    return y, settings.max_newton, False


def _tangent(jac: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Unit null vector of ``jac`` (N x N+1) with positive component along ``reference``."""
    t = _solve(np.vstack([jac, reference]), np.append(np.zeros(len(jac)), 1.0))
    return t / np.linalg.norm(t)


def _trace(system: _System, y0, p_stop: float, settings: _Settings, start: str):
    """Pseudo-arclength continuation of ``G(y) = 0`` from ``y0`` (last entry the parameter).

    Returns the list of (point, tangent) and the stop reason."""
    e_p = np.zeros(len(y0))
    e_p[-1] = 1.0
    y, _, ok = _correct(system, y0, e_p, y0[-1], settings)
    if not ok:
        raise ValueError(
            f"{start} is not a solution at p = {y0[-1]:g}: residual {_norm(system(y0)[0]):.3g}"
            f", still {_norm(system(y)[0]):.3g} after {settings.max_newton} Newton steps, "
            f"tol = {settings.tol:g}")
    t = np.linalg.svd(system(y)[1])[2][-1]
    t *= settings.direction * (np.sign(t[-1] * (p_stop - y[-1])) or 1.0)
    points, h, stop = [(y, t)], settings.step, "max_points"
    while len(points) < settings.max_points:
        predicted = y + h * t
        y_new, iterations, ok = _correct(system, predicted, t, t @ predicted, settings,
                                         system(y)[1])
        t_new = _tangent(system(y_new)[1], t) if ok else t
        secant = y_new - y
        # The new point must lie ahead along the branch and turn it little (a long step on
        # a curved branch can land on another crossing of the hyperplane).
        ok = ok and t_new @ t >= _COS_MIN and secant @ t >= _COS_MIN * np.linalg.norm(secant)
        if ok and (p_stop - y[-1]) * (p_stop - y_new[-1]) <= 0:  # land exactly on p_stop
            share = (p_stop - y[-1]) / (y_new[-1] - y[-1])
            y_end, _, ok = _correct(system, y + share * (y_new - y), e_p, p_stop, settings,
                                    system(y_new)[1])
            if ok:
                points.append((y_end, _tangent(system(y_end)[1], t)))
                stop = "p_stop"
                break
        if not ok:
            h *= _SHRINK
            if h < settings.min_step:
                stop = "min_step"
                break
            continue
        points.append((y_new, t_new))
        y, t = y_new, t_new
        if iterations <= (_FAST_CHORD if system.chord else _FAST_NEWTON):
            h = min(h * _GROW, settings.max_step)
    return points, stop


def _locate(system, start, end, test, settings: _Settings):
    """Root of ``test(y, t)`` between two branch points, each trial point corrected on the
    hyperplane ``t0.(y - y0) = s`` through the start; returns (s, y) or None."""
    (y0, t0), (y1, _) = start, end
    s_end = t0 @ (y1 - y0)
    cache = {}

    def value(s):
        if s not in cache:
            guess = y0 + (s / s_end) * (y1 - y0)
            near = cache[min(cache, key=lambda c: abs(c - s))][0] if cache else y0
            y, _, ok = _correct(system, guess, t0, t0 @ y0 + s, settings, system(near)[1])
            if not ok:
                raise ValueError("correction failed")
            cache[s] = (y, test(y, _tangent(system(y)[1], t0)))
        return cache[s][1]

    try:
        s = brentq(value, 0.0, s_end, xtol=settings.locate_tol, maxiter=200)
        if abs(value(s)) <= _VERIFY * max(abs(value(0.0)), abs(value(s_end))):
            return s, cache[s][0]
    except (ValueError, RuntimeError, np.linalg.LinAlgError):
        pass
    return None


# --------------------------------------------------------------------------- criticality
@dataclass(frozen=True)
class _Critical:
    """Eigenvalue condition of a special point: signed ``distance(lambda)`` from it, the
    critical eigenvalue ``(Re, Im)`` as function of a phase, and the ``phase(lambda)`` of a
    complex critical eigenvalue (None: the critical eigenvalue is real)."""

    distance: Callable
    eigenvalue: Callable
    phase: Callable | None = None


_CRITICAL = {
    (EQUILIBRIUM, "fold"): _Critical(lambda lam: lam.real, lambda phi: (0.0, 0.0)),
    (EQUILIBRIUM, "hopf"): _Critical(lambda lam: lam.real, lambda phi: (0.0, phi),
                                     lambda lam: lam.imag),
    (FIXED_POINT, "fold"): _Critical(lambda lam: lam.real - 1, lambda phi: (1.0, 0.0)),
    (FIXED_POINT, "flip"): _Critical(lambda lam: -lam.real - 1, lambda phi: (-1.0, 0.0)),
    (FIXED_POINT, "neimark_sacker"): _Critical(lambda lam: abs(lam) - 1,
                                               lambda phi: (ca.cos(phi), ca.sin(phi)),
                                               np.angle),
}
_POINT_DATA = {
    "hopf": lambda lam: {"frequency": lam.imag, "frequency_hz": lam.imag / (2 * np.pi)},
    "neimark_sacker": lambda lam: {"theta": np.angle(lam)},
}


def _eligible(critical: _Critical, eigs: np.ndarray, imag_tol: float) -> np.ndarray:
    """Indices of the eigenvalues that can meet the condition: real ones, or Im > 0."""
    slack = imag_tol * np.maximum(1.0, np.abs(eigs))
    return np.flatnonzero(eigs.imag > slack if critical.phase else np.abs(eigs.imag) <= slack)


def _critical_index(critical: _Critical, eigs: np.ndarray, imag_tol: float):
    """Index of the eligible eigenvalue nearest the critical condition, or None."""
    eligible = _eligible(critical, eigs, imag_tol)
    if not len(eligible):
        return None
    return eligible[np.argmin(np.abs(critical.distance(eigs[eligible])))]


def _test_function(mode: str, kind: str, spectrum: Callable, imag_tol: float) -> Callable:
    """``test(y, t)``: tangent p-component for folds, else the signed smallest distance of
    the eligible eigenvalues from criticality (sign: product of their signs)."""
    if kind == "fold":
        return lambda y, t: t[-1]
    critical = _CRITICAL[mode, kind]

    def test(y, t):
        eigs = spectrum(y)
        d = critical.distance(eigs[_eligible(critical, eigs, imag_tol)])
        return float(np.prod(np.sign(d)) * np.min(np.abs(d))) if len(d) else 1.0
    return test


# --------------------------------------------------------------------------- validation
def _check_function(F, n_params: int) -> int:
    """Size n of x after checking F is a casadi.Function (x, p...) -> (n-vector, ...)."""
    if not isinstance(F, ca.Function):
        raise ValueError(f"F must be a casadi.Function, got {type(F).__name__}")
    if F.n_in() != 1 + n_params:
        raise ValueError(f"F must have {1 + n_params} inputs (x and {n_params} scalar "
                         f"parameter(s)), got {F.n_in()}")
    n = F.numel_in(0)
    if n < 1 or min(F.size_in(0)) != 1:
        raise ValueError(f"F's input x must be a non-empty vector, got shape {F.size_in(0)}")
    for i in range(1, 1 + n_params):
        if F.numel_in(i) != 1:
            raise ValueError(f"F's input {i} must be a scalar parameter, got shape "
                             f"{F.size_in(i)}")
    if F.n_out() < 1 or F.numel_out(0) != n:
        size = F.numel_out(0) if F.n_out() else 0
        raise ValueError(f"F's first output must have the size of x, {n}, got {size}")
    return n


def _check_start(x0, n: int, p0, p_stop, names=("p0", "p_stop")) -> np.ndarray:
    x0 = np.asarray(x0, dtype=float).ravel()
    if x0.size != n:
        raise ValueError(f"x0 has size {x0.size}, but F's input x has size {n}")
    if not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be finite, got {x0}")
    for name, value in zip(names, (p0, p_stop)):
        if not (np.ndim(value) == 0 and np.isfinite(value)):
            raise ValueError(f"{name} must be a finite scalar, got {value!r}")
    if p_stop == p0:
        raise ValueError(f"{names[1]} must differ from {names[0]} = {p0!r}")
    return x0


# --------------------------------------------------------------------------- branches
def _continue_branch(F, x0, p0, p_stop, mode: str, settings: _Settings, eigenvalues):
    n = _check_function(F, 1)
    x0 = _check_start(x0, n, p0, p_stop)
    if eigenvalues is not None and not callable(eigenvalues):
        raise TypeError(f"eigenvalues must be callable or None, got {type(eigenvalues).__name__}")
    is_map = mode == FIXED_POINT
    system = _System(n, lambda z, q: ca.vec(F.call([z, q])[0]) - (z if is_map else 0),
                     F.is_a("SXFunction"), isinstance(F, NumericFunction))
    if eigenvalues is None:
        def compute(y):
            return np.linalg.eigvals(system(y)[1][:, :n] + (np.eye(n) if is_map else 0))
    else:
        def compute(y):
            return np.asarray(eigenvalues(y[:-1].copy(), float(y[-1])), dtype=complex).ravel()
    known = {}  # every spectrum once: the test functions of each kind share them

    def spectrum(y):
        key = np.asarray(y, dtype=float).tobytes()
        if key not in known:
            known[key] = compute(y)
        return known[key].copy()
    points, stop = _trace(system, np.append(x0, float(p0)), float(p_stop), settings, "x0")

    found = {}  # branch interval k -> [(s, kind, y)]
    spectra = [spectrum(y) for y, _ in points]
    for kind in ("fold", "hopf") if mode == EQUILIBRIUM else ("fold", "flip", "neimark_sacker"):
        test = _test_function(mode, kind, spectrum, settings.imag_tol)
        values = [test(y, t) for y, t in points]
        for k in np.flatnonzero(np.multiply(values[:-1], values[1:]) < 0):
            hit = _locate(system, points[k], points[k + 1], test, settings)
            if hit is not None:
                found.setdefault(k, []).append((hit[0], kind, hit[1]))

    ys, eigs, stable, special = [], [], [], []
    for k, ((y, _), ev) in enumerate(zip(points, spectra)):
        ys.append(y)
        eigs.append(ev)
        stable.append(bool(np.all(np.abs(ev) < 1) if is_map else np.all(ev.real < 0)))
        for _, kind, y_s in sorted(found.get(k, []), key=lambda hit: hit[0]):
            ev_s = spectrum(y_s)
            i = _critical_index(_CRITICAL[mode, kind], ev_s, settings.imag_tol)
            data = _POINT_DATA[kind](ev_s[i]) if kind in _POINT_DATA and i is not None else {}
            special.append(SpecialPoint(kind, float(y_s[-1]), y_s[:-1].copy(), len(ys),
                                        {key: float(v) for key, v in data.items()}))
            ys.append(y_s)
            eigs.append(ev_s)
            stable.append(False)
    if len({len(ev) for ev in eigs}) > 1:
        raise ValueError(f"eigenvalues returned arrays of varying sizes "
                         f"{sorted({len(ev) for ev in eigs})}; a fixed number is required")
    eigs = np.array([ev[np.lexsort((-ev.imag, -(np.abs(ev) if is_map else ev.real)))]
                     for ev in eigs])
    ys = np.array(ys)
    return Branch(ys[:, -1].copy(), ys[:, :-1].copy(), np.array(stable), eigs, mode,
                  tuple(special), stop)


@_with_options(*_TRACE_OPTIONS, "locate_tol", "imag_tol", "eigenvalues")
def continue_equilibria(F, x0, p0, p_stop, *, step=0.05, min_step=1e-6, max_step=0.2,
                        max_points=500, tol=1e-10, max_newton=8, direction=1,
                        locate_tol=1e-10, imag_tol=1e-8, eigenvalues=None) -> Branch:
    """Continue equilibria ``F(x, p) = 0`` from ``(x0, p0)`` towards ``p_stop``.

    Stability from the eigenvalues of ``F_x`` (stable iff all ``Re < 0``); special points
    ``fold`` (sign change of the tangent's p-component) and ``hopf`` (a complex pair
    crossing the imaginary axis; ``data`` has ``frequency`` [rad/s] and ``frequency_hz``).

    Parameters
    ----------
    F : casadi.Function
        ``F(x, p)``, x an n-vector and p a scalar; the first output is the n-vector rate.
    x0 : array_like
        Equilibrium (or a guess Newton corrects at fixed p) at ``p0``.
    p0, p_stop : float
        Start and end parameter; the branch lands exactly on ``p_stop`` if it gets there.
    <options>

    Returns
    -------
    Branch
        Points, stability, eigenvalues and located special points.

    Raises
    ------
    ValueError
        Bad F, x0, p0, p_stop or option values, or x0 not a solution after Newton.
    TypeError
        Unknown keyword.

    Examples
    --------
    >>> x, p = ca.SX.sym("x"), ca.SX.sym("p")
    >>> branch = continue_equilibria(ca.Function("F", [x, p], [p - x**2]), [1.0], 1.0, -1.0,
    ...                              max_points=60)
    >>> fold = branch.special[0]
    >>> fold.kind, abs(fold.p) < 1e-9
    ('fold', True)
    >>> bool(branch.stable[fold.index - 1]), bool(branch.stable[fold.index + 1])
    (True, False)
    """
    settings = _Settings(step, min_step, max_step, max_points, tol, max_newton, direction,
                         locate_tol, imag_tol)
    return _continue_branch(F, x0, p0, p_stop, EQUILIBRIUM, settings, eigenvalues)


@_with_options(*_TRACE_OPTIONS, "locate_tol", "imag_tol", "eigenvalues")
def continue_fixed_points(P, x0, p0, p_stop, *, step=0.05, min_step=1e-6, max_step=0.2,
                          max_points=500, tol=1e-10, max_newton=8, direction=1,
                          locate_tol=1e-10, imag_tol=1e-8, eigenvalues=None) -> Branch:
    """Continue fixed points ``P(x, p) = x`` of a map from ``(x0, p0)`` towards ``p_stop``.

    Stability from the multipliers, eigenvalues of ``P_x`` (stable iff all ``|mu| < 1``);
    special points ``fold`` (limit point, mu = 1), ``flip`` (mu = -1) and
    ``neimark_sacker`` (complex pair on the unit circle; ``data`` has its angle ``theta``).

    Parameters
    ----------
    P : casadi.Function
        ``P(x, p)``, x an n-vector and p a scalar; the first output is the image of x.
    x0 : array_like
        Fixed point (or a guess Newton corrects at fixed p) at ``p0``.
    p0, p_stop : float
        Start and end parameter; the branch lands exactly on ``p_stop`` if it gets there.
    <options>

    Returns
    -------
    Branch
        Points, stability, multipliers (``eigenvalues``) and located special points.

    Raises
    ------
    ValueError
        Bad P, x0, p0, p_stop or option values, or x0 not a fixed point after Newton.
    TypeError
        Unknown keyword.

    Examples
    --------
    >>> x, r = ca.SX.sym("x"), ca.SX.sym("r")
    >>> logistic = ca.Function("P", [x, r], [r * x * (1 - x)])
    >>> branch = continue_fixed_points(logistic, [0.5], 2.0, 3.5)
    >>> [(s.kind, round(s.p, 9)) for s in branch.special]
    [('flip', 3.0)]
    >>> branch.stop, float(branch.p[-1])
    ('p_stop', 3.5)
    """
    settings = _Settings(step, min_step, max_step, max_points, tol, max_newton, direction,
                         locate_tol, imag_tol)
    return _continue_branch(P, x0, p0, p_stop, FIXED_POINT, settings, eigenvalues)


# --------------------------------------------------------------------------- curves
@_with_options(*_TRACE_OPTIONS, "imag_tol")
def continue_special_point(F, point, p2_0, p2_stop, *, kind=None, map=False, step=0.05,
                           min_step=1e-6, max_step=0.2, max_points=500, tol=1e-10,
                           max_newton=8, direction=1, imag_tol=1e-8) -> Curve:
    """Continue a special point in a second parameter: its curve in ``(p1, p2)``.

    Solves the extended system ``G = 0``, ``(A - lambda) v = 0``, ``<v0, v> = 1`` in
    ``(x, p1, v[, phase])`` with ``G = F`` and ``A = F_x`` (equilibria) or ``G = P - x``
    and ``A = P_x`` (maps); ``lambda`` is 0 (fold), ``i omega`` (Hopf), 1 (map fold),
    -1 (flip) or ``exp(i theta)`` (Neimark-Sacker), complex ``v`` split into real parts.
    ``v0`` is the critical eigenvector at the start.

    Parameters
    ----------
    F : casadi.Function
        ``F(x, p1, p2)``: the rate (or, with ``map=True``, the map) with a second scalar
        parameter.
    point : SpecialPoint
        Start, located on a branch of ``F(., ., p2_0)`` (only ``p``, ``x`` and ``kind``
        are used).
    p2_0, p2_stop : float
        Start and end of the second parameter.
    kind : {"fold", "hopf", "flip", "neimark_sacker"}, optional
        Defaults to ``point.kind``; "flip" and "neimark_sacker" need ``map=True``.
    map : bool, default False
        F is a map whose fixed points are continued.
    <options>

    Returns
    -------
    Curve
        ``p1``, ``p2``, ``x`` and the critical eigenvalue along the curve.

    Raises
    ------
    ValueError
        Bad F, point, p2 values, kind or options, or no eigenvalue of the kind at the start.
    TypeError
        Unknown keyword.

    Examples
    --------
    Fold curve ``4 b**3 = 27 a**2`` of ``x' = a + b x - x**3``:

    >>> x, a, b = ca.SX.sym("x"), ca.SX.sym("a"), ca.SX.sym("b")
    >>> F = ca.Function("F", [x, a, b], [a + b * x - x**3])
    >>> at_b1 = ca.Function("F1", [x, a], [F(x, a, 1)])
    >>> fold = continue_equilibria(at_b1, [1.0], 0.0, -1.0).special[0]
    >>> curve = continue_special_point(F, fold, 1.0, 2.0)
    >>> round(float(curve.p2[-1]), 12), round(float(curve.p1[-1]), 8)
    (2.0, -1.08866211)
    """
    settings = _Settings(step, min_step, max_step, max_points, tol, max_newton, direction,
                         imag_tol=imag_tol)
    n = _check_function(F, 2)
    if not isinstance(point, SpecialPoint):
        raise ValueError(f"point must be a SpecialPoint, got {type(point).__name__}")
    x0 = _check_start(point.x, n, p2_0, p2_stop, ("p2_0", "p2_stop"))
    if not np.isfinite(point.p):
        raise ValueError(f"point.p must be finite, got {point.p!r}")
    kind = point.kind if kind is None else kind
    mode = FIXED_POINT if map else EQUILIBRIUM
    if (mode, kind) not in _CRITICAL:
        raise ValueError(f"kind must be one of {[k for m, k in _CRITICAL if m == mode]} "
                         f"with map={map}, got {kind!r}")
    critical = _CRITICAL[mode, kind]

    xs, p1s, p2s = ca.MX.sym("x", n), ca.MX.sym("p1"), ca.MX.sym("p2")
    f = ca.vec(F.call([xs, p1s, p2s])[0])
    state_matrix = ca.Function("A", [xs, p1s, p2s], [ca.jacobian(f, xs)])
    rate = ca.Function("G", [xs, p1s, p2s], [f - xs if map else f])
    lam, vectors = np.linalg.eig(state_matrix(x0, point.p, p2_0).full())
    i = _critical_index(critical, lam, imag_tol)
    if i is None:
        raise ValueError(f"no {'complex' if critical.phase else 'real'} eigenvalue for a "
                         f"{kind} point at p = {point.p:g}, p2 = {p2_0:g}; eigenvalues {lam}")
    v0 = vectors[:, i] / vectors[np.argmax(np.abs(vectors[:, i])), i]
    v0 /= np.linalg.norm(v0)
    vr0, vi0 = ca.DM(v0.real), ca.DM(v0.imag)

    def extended(z, q):
        x, p1, vr = z[:n], z[n], z[n + 1:2 * n + 1]
        A = state_matrix(x, p1, q)
        if critical.phase is None:
            lam_re, _ = critical.eigenvalue(None)
            return ca.vertcat(rate(x, p1, q), A @ vr - lam_re * vr, ca.dot(vr0, vr) - 1)
        vi, phase = z[2 * n + 1:3 * n + 1], z[3 * n + 1]
        lam_re, lam_im = critical.eigenvalue(phase)
        return ca.vertcat(rate(x, p1, q), A @ vr - lam_re * vr + lam_im * vi,
                          A @ vi - lam_re * vi - lam_im * vr,
                          ca.dot(vr0, vr) + ca.dot(vi0, vi) - 1,
                          ca.dot(vr0, vi) - ca.dot(vi0, vr))

    z0 = [x0, [point.p], v0.real]
    if critical.phase is not None:
        z0 += [v0.imag, [critical.phase(lam[i])]]
    z0 = np.concatenate(z0)
    points, stop = _trace(_System(len(z0), extended, F.is_a("SXFunction")),
                          np.append(z0, float(p2_0)),
                          float(p2_stop), settings, "point")
    ys = np.array([y for y, _ in points])
    phases = ys[:, -2] if critical.phase else np.zeros(len(ys))
    eigenvalue = np.array([complex(*(float(v) for v in critical.eigenvalue(ph)))
                           for ph in phases])
    return Curve(ys[:, n].copy(), ys[:, -1].copy(), ys[:, :n].copy(), kind, eigenvalue, stop)
