"""Branches of equilibria ``F(x, p) = 0`` and of fixed points ``P(x, p) = x`` of a map in
one parameter, with their stability and located special points."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import casadi as ca
import numpy as np

from symmotor.analysis.continuation.corrector import (_TRACE_OPTIONS, _Settings, _System, _check_function,
                           _check_start, _locate, _trace, _with_options)
from symmotor.analysis.continuation.numeric import NumericFunction
from symmotor.analysis.continuation.special import (_CRITICAL, _POINT_DATA, EQUILIBRIUM, FIXED_POINT, SpecialPoint,
                         _critical_index, _test_function)

__all__ = ["Branch", "continue_equilibria", "continue_fixed_points"]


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
