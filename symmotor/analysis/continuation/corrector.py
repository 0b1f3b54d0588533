"""The pseudo-arclength predictor-corrector that every continuation of the package runs.

:func:`_trace` follows a curve ``G(y) = 0`` (``y = (z, q)``, ``q`` the continued
parameter) from a solution towards a parameter value: tangent predictor, Newton (or, for
a numerically known ``G``, chord) corrections on the bordered system ``[G_z G_q; t^T]``
built by CasADi AD (:class:`_System`), adaptive steps, and an exact landing on the end
value. :func:`_locate` finds the root of a test function between two points of the curve
by Brent's method, each trial point corrected onto the curve. The options shared by the
public routines (:class:`_Settings`, documented once and inserted into their docstrings
by :func:`_with_options`) and the checks of their arguments are here too.
"""
from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np
from scipy.optimize import brentq

__all__ = []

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

