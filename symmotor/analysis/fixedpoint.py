"""Fixed points of maps by Newton's method: one solver for the periodic cycles of
:func:`symmotor.analysis.cyclemap.periodic_cycle` (exact block Jacobians) and the gating
regimes of :func:`symmotor.analysis.regimes.gating_regimes` (difference Jacobians, damped
steps). Continuation's own corrector (:mod:`symmotor.analysis.continuation`) solves the
bordered system along a branch instead.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FixedPointSolve", "newton_fixed_point"]


@dataclass(frozen=True, eq=False)
class FixedPointSolve:
    """Result of :func:`newton_fixed_point`.

    Parameters
    ----------
    y : ndarray
        The last iterate.
    residual : float
        ``max |P(y) - y|`` (inf where the map was not finite).
    iterations : int
        Newton iterations taken.
    converged : bool
        ``residual <= tol``.
    jacobian : ndarray or None
        The last Jacobian of ``P`` computed (at ``y`` when converged with
        ``jacobian_at_solution``).
    """

    y: np.ndarray
    residual: float
    iterations: int
    converged: bool
    jacobian: np.ndarray | None


def newton_fixed_point(value, jacobian, y, max_iter=12, tol=1e-10, max_step=None,
                       halvings=0, jacobian_at_solution=False):
    """A fixed point ``P(y) = y`` of a map by Newton's method on ``P(y) - y``.

    Each step solves ``(J - I) dy = -(P(y) - y)`` in the least-squares sense, is scaled
    to at most ``max_step`` in its largest entry (where the map's slow directions make
    the first steps long) and halved up to ``halvings`` times while the map is not
    finite at the new point.

    Parameters
    ----------
    value : callable
        ``value(y) -> P(y)``.
    jacobian : callable
        ``jacobian(y, P(y)) -> dP/dy`` (the second argument lets forward differences
        reuse the nominal value).
    y : array-like
        Start.
    max_iter : int
        Newton iterations.
    tol : float
        Converged when ``max |P(y) - y| <= tol``.
    max_step : float, optional
        Largest entry of a step (unlimited by default).
    halvings : int
        Step halvings while ``P`` is not finite at the new point.
    jacobian_at_solution : bool
        Also compute the Jacobian at the converged point (its multipliers).

    Returns
    -------
    FixedPointSolve

    Examples
    --------
    >>> import numpy as np
    >>> from symmotor.analysis.fixedpoint import newton_fixed_point
    >>> sol = newton_fixed_point(np.cos, lambda y, f: np.diag(-np.sin(y)), [1.0],
    ...                          jacobian_at_solution=True)
    >>> sol.converged, round(float(sol.y[0]), 12), round(float(sol.jacobian[0, 0]), 6)
    (True, 0.739085133215, -0.673612)
    """
    y = np.array(y, dtype=float).ravel()
    n = y.size
    f = np.asarray(value(y), float).ravel()
    r = f - y
    J, it = None, 0
    for it in range(1, int(max_iter) + 1):
        if not np.all(np.isfinite(r)):
            return FixedPointSolve(y, float("inf"), it - 1, False, J)
        if jacobian_at_solution:
            J = np.asarray(jacobian(y, f), float)
        if np.max(np.abs(r)) <= tol:
            return FixedPointSolve(y, float(np.max(np.abs(r))), it, True, J)
        if not jacobian_at_solution:
            J = np.asarray(jacobian(y, f), float)
        dy = np.linalg.lstsq(J - np.eye(n), -r, rcond=None)[0]
        if max_step is not None:
            dy *= min(1.0, max_step / max(np.max(np.abs(dy)), 1e-300))
        for _ in range(int(halvings) + 1):
            f_new = np.asarray(value(y + dy), float).ravel()
            if np.all(np.isfinite(f_new)):
                break
            dy = dy / 2
        else:
            return FixedPointSolve(y, float("inf"), it, False, J)
        y, f = y + dy, f_new
        r = f - y
    res = float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else float("inf")
    return FixedPointSolve(y, res, it, res <= tol, J)
