"""Lyapunov's indirect method (chapter 8, App. C): the verdict of a spectrum, and quadratic
Lyapunov functions ``V = x^T P x`` of Hurwitz linearisations."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sps

from symmotor.analysis.stability.spectrum import EigenReport
from symmotor.model.params import check_finite, check_spd

__all__ = ["LyapunovVerdict", "lyapunov_verdict", "LyapunovCertificate",
           "quadratic_lyapunov"]


@dataclass(frozen=True)
class LyapunovVerdict:
    """Outcome of Lyapunov's indirect method (chapter 8, C.1-C.4).

    Parameters
    ----------
    verdict : str
        "stable" (all Re < -tol), "unstable" (some Re > tol) or "inconclusive".
    reason : str
        One sentence: the deciding eigenvalue(s), or why no conclusion can be drawn.
    n_unstable : int
        Computed eigenvalues with Re > tol.
    n_neutral : int
        Computed eigenvalues with |Re| <= tol.
    neutral_blocks : dict
        Block name -> summed share of the neutral eigenvectors in that block.
    """

    verdict: str
    reason: str
    n_unstable: int
    n_neutral: int
    neutral_blocks: dict

    def to_dict(self):
        """JSON-safe form."""
        return {"verdict": self.verdict, "reason": self.reason,
                "n_unstable": int(self.n_unstable), "n_neutral": int(self.n_neutral),
                "neutral_blocks": {k: float(v) for k, v in self.neutral_blocks.items()}}


def lyapunov_verdict(report: EigenReport):
    """Lyapunov's indirect method on an :class:`EigenReport` (chapter 8, App. C).

    Stable if every eigenvalue has Re < -tol, unstable if any has Re > tol, otherwise
    inconclusive (eigenvalues on the imaginary axis: the linearisation decides nothing).
    A partial Arnoldi spectrum decides "stable" only when selected by largest real part
    and converged; a converged eigenvalue with Re > tol proves "unstable" either way.

    Parameters
    ----------
    report : EigenReport
        From :func:`eigen_report`.

    Returns
    -------
    LyapunovVerdict
    """
    ev, tol = report.eigenvalues, report.tol
    nu, nn = report.counts["unstable"], report.counts["neutral"]
    nb = report.block_shares("neutral")
    if nu:
        worst = ev[int(np.argmax(ev.real))]
        reason = (f"{nu} eigenvalue(s) with Re > {tol:g}; largest Re = {worst.real:.6g} "
                  f"({worst.real:.6g}{worst.imag:+.6g}j)")
        return LyapunovVerdict("unstable", reason, nu, nn, nb)
    if nn:
        where = ", ".join(f"{b} {s:.3g}" for b, s in nb.items() if s > 1e-6)
        reason = (f"{nn} neutral eigenvalue(s) with |Re| <= {tol:g} (eigenvector weight "
                  f"by block: {where}); the linearisation decides nothing about them")
        return LyapunovVerdict("inconclusive", reason, nu, nn, nb)
    if report.arnoldi is not None and not report.arnoldi.converged:
        reason = (f"Arnoldi did not converge ({report.arnoldi.n_converged} of "
                  f"{report.arnoldi.k} eigenvalues converged, none unstable): the rest "
                  f"are unknown")
        return LyapunovVerdict("inconclusive", reason, nu, nn, nb)
    if not report.complete and report.which != "LR":
        reason = (f"only {ev.size} of {report.n} eigenvalues computed (which="
                  f"{report.which!r}); all of them stable, but the rest are unknown")
        return LyapunovVerdict("inconclusive", reason, nu, nn, nb)
    top = ev[int(np.argmax(ev.real))] if ev.size else complex("nan")
    reason = (f"all {'computed ' if not report.complete else ''}eigenvalues have "
              f"Re < -{tol:g}; largest Re = {top.real:.6g}")
    return LyapunovVerdict("stable", reason, nu, nn, nb)


@dataclass(frozen=True, eq=False)
class LyapunovCertificate:
    """A quadratic Lyapunov function V = x^T P x of a Hurwitz linearisation.

    Parameters
    ----------
    P : ndarray
        Solution of ``A^T P + P A = -Q``.
    Q : ndarray
        The right-hand side used.
    min_eig_P : float
        Smallest eigenvalue of P (> 0 for a certificate).
    max_eig_dV : float
        Largest eigenvalue of ``A^T P + P A`` (< 0 for a certificate).
    residual : float
        ``||A^T P + P A + Q||_F / ||Q||_F``.
    valid : bool
        ``min_eig_P > 0`` and ``max_eig_dV < 0``.
    """

    P: np.ndarray
    Q: np.ndarray
    min_eig_P: float
    max_eig_dV: float
    residual: float
    valid: bool

    def to_dict(self):
        """JSON-safe form (the numbers of the check, not P itself)."""
        return {"min_eig_P": self.min_eig_P, "max_eig_dV": self.max_eig_dV,
                "residual": self.residual, "valid": bool(self.valid),
                "n": int(self.P.shape[0])}


def quadratic_lyapunov(A, Q=None):
    """Quadratic Lyapunov function of ``xdot = A x``: solve ``A^T P + P A = -Q``.

    Uses ``control.lyap`` and checks the certificate, ``P > 0`` and ``A^T P + P A < 0``.

    Parameters
    ----------
    A : array-like or scipy.sparse matrix
        Square, Hurwitz (every eigenvalue with Re < 0).
    Q : array-like or None
        Symmetric positive definite; the identity if None.

    Returns
    -------
    LyapunovCertificate

    Raises
    ------
    ValueError
        If A is not square or not Hurwitz, or Q is not symmetric positive definite.

    Examples
    --------
    >>> import numpy as np
    >>> from symmotor.analysis.stability import quadratic_lyapunov
    >>> cert = quadratic_lyapunov(np.array([[0.0, 1.0], [-4.0, -0.5]]))
    >>> cert.valid, cert.residual < 1e-12
    (True, True)
    >>> print(np.round(cert.P, 4))
    [[5.0625 0.125 ]
     [0.125  1.25  ]]
    """
    import control

    A = A.toarray() if sps.issparse(A) else check_finite("A", A)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be a square matrix, got shape {A.shape}")
    n = A.shape[0]
    lam = np.linalg.eigvals(A)
    top = float(lam.real.max())
    if not top < 0:
        raise ValueError(f"A is not Hurwitz: largest real part of its eigenvalues is "
                         f"{top:.6g} >= 0, so no quadratic Lyapunov function exists")
    Q = np.eye(n) if Q is None else check_spd("Q", Q)
    if Q.shape != (n, n):
        raise ValueError(f"Q must have shape ({n}, {n}), got {Q.shape}")
    P = np.asarray(control.lyap(A.T, Q), float)
    P = 0.5 * (P + P.T)
    dV = A.T @ P + P @ A
    res = float(np.linalg.norm(dV + Q) / np.linalg.norm(Q))
    mP = float(np.linalg.eigvalsh(P).min())
    mdV = float(np.linalg.eigvalsh(0.5 * (dV + dV.T)).max())
    return LyapunovCertificate(P, Q, mP, mdV, res, bool(mP > 0 and mdV < 0))
