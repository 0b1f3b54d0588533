"""Special points of a branch and the test functions that locate them: the eigenvalue
condition of each kind (fold and Hopf of equilibria; fold, flip and Neimark-Sacker of
fixed points of a map), the eigenvalue nearest it, and the sign-changing test whose root
along the branch is the point."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

__all__ = ["SpecialPoint"]

EQUILIBRIUM, FIXED_POINT = "equilibrium", "fixed_point"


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
