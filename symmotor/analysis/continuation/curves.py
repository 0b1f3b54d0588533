"""Curves of special points in two parameters: a fold, Hopf, flip or Neimark-Sacker point
continued through the extended system that keeps its critical eigenvalue."""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from symmotor.analysis.continuation.corrector import (_TRACE_OPTIONS, _Settings, _System, _check_function,
                           _check_start, _trace, _with_options)
from symmotor.analysis.continuation.special import _CRITICAL, EQUILIBRIUM, FIXED_POINT, SpecialPoint, _critical_index

__all__ = ["Curve", "continue_special_point"]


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

    >>> from symmotor.analysis.continuation import continue_equilibria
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
