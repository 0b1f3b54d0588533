"""What carries a change of the adaptation index over a phase: the change of expression
(the responsibilities lambda) or the change of the modules' weights
(:func:`relative_change`, :func:`mechanism`). Plain functions of stored numbers.

Examples
--------
>>> m = mechanism(lam_start=[0.1, 0.9], lam_end=[0.6, 0.4], index_start=0.05,
...               index_end=0.45, modules_start=[0.9, -0.05], modules_end=[0.9, -0.05],
...               a_module=0)
>>> round(m["expression_change"], 6), m["carried_by"]
(0.475, 'expression')
>>> m = mechanism([1.0], [1.0], 0.0, 0.3, [0.0], [0.3], a_module=0)
>>> m["expression_change"], m["weights_change"], m["carried_by"]
(0.0, 0.3, 'weights')
"""
from __future__ import annotations

import numpy as np

__all__ = ["relative_change", "weight_changes", "mechanism", "MECHANISM_FRACTION",
           "MECHANISM_TOL"]

#: The share of the observed index change that the change of expression must account for.
MECHANISM_FRACTION = 0.5
#: An observed index change smaller than this (index units) has nothing to explain.
MECHANISM_TOL = 0.02


def relative_change(before, after):
    """Relative Frobenius change ``||after - before|| / ||before||`` of a weight matrix
    (the absolute change when ``before`` is zero).

    Parameters
    ----------
    before, after : array-like
        The matrix at the start and at the end of a phase.
    """
    a, b = np.asarray(before, float), np.asarray(after, float)
    d = float(np.linalg.norm(b - a))
    n = float(np.linalg.norm(a))
    return d / n if n > 0 else d


def weight_changes(start, end):
    """Per-module :func:`relative_change` of the inverse (``W``) and forward (``V``)
    weights between two controller states.

    Parameters
    ----------
    start, end : ControllerState
        The states at the start and at the end of the phase (same modules).

    Returns
    -------
    dict
        ``{"W": [per module], "V": [per module]}``.
    """
    return {"W": [relative_change(a, b) for a, b in zip(start.W, end.W)],
            "V": [relative_change(a, b) for a, b in zip(start.V, end.V)]}


def mechanism(lam_start, lam_end, index_start, index_end, modules_start, modules_end,
              a_module, fraction=MECHANISM_FRACTION, tol=MECHANISM_TOL):
    """Whether a change of the adaptation index over a phase is carried by expression or
    by the weights.

    With ``lam`` the responsibilities and ``I_i`` module ``i``'s own index (module ``i``
    alone, lambda = 1), at the start (``s``) and at the end (``e``) of the phase, and
    ``D = index_end - index_start`` the observed change of the gated index:

    - ``expression_change = sum_i (lam_e,i - lam_s,i) I_s,i``: the change that the new
      responsibilities predict with every module's index frozen at the start;
    - ``weights_change = sum_i lam_e,i (I_e,i - I_s,i)``: the change of the modules' own
      indices, weighted by the final responsibilities (the two add up to the change of
      ``sum_i lam_i I_i``; the gated index is that only approximately, since lambda
      moves within a reach);
    - ``explained = expression_change / D``;
    - ``carried_by``: ``"none"`` if ``|D| < tol`` (no change to explain), else
      ``"expression"`` if ``explained > fraction`` (expression accounts for most of the
      observed change), else ``"weights"``.

    Parameters
    ----------
    lam_start, lam_end : array-like (n,)
        Responsibilities at the start and at the end of the phase.
    index_start, index_end : float
        The gated adaptation index at the start and at the end.
    modules_start, modules_end : array-like (n,)
        Each module's own index at the start and at the end.
    a_module : int
        The module that holds A (reported as ``lambda_A_start`` / ``lambda_A_end``).
    fraction : float
        Share of the observed change that expression must account for.
    tol : float
        Smallest observed change that is classified.

    Returns
    -------
    dict
        ``a_module``, ``lambda_A_start``, ``lambda_A_end``, ``index_start``,
        ``index_end``, ``index_change``, ``expression_change``, ``weights_change``,
        ``explained`` (NaN when ``D`` is 0), ``carried_by``.
    """
    ls, le = np.asarray(lam_start, float), np.asarray(lam_end, float)
    ms, me = np.asarray(modules_start, float), np.asarray(modules_end, float)
    if not ls.shape == le.shape == ms.shape == me.shape or ls.ndim != 1:
        raise ValueError("lambda and module indices must be vectors of one length, got "
                         f"{ls.shape}, {le.shape}, {ms.shape}, {me.shape}")
    a = int(a_module)
    if not 0 <= a < ls.size:
        raise ValueError(f"a_module {a} is not one of the {ls.size} modules")
    d = float(index_end) - float(index_start)
    expr = float((le - ls) @ ms)
    wts = float(le @ (me - ms))
    explained = expr / d if d != 0 else float("nan")
    if abs(d) < tol:
        carried = "none"
    else:
        carried = "expression" if explained > fraction else "weights"
    return {"a_module": a, "lambda_A_start": float(ls[a]), "lambda_A_end": float(le[a]),
            "index_start": float(index_start), "index_end": float(index_end),
            "index_change": d, "expression_change": expr, "weights_change": wts,
            "explained": explained, "carried_by": carried}
