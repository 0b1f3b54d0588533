"""Spectra of the full controller at rest (chapter 8; the set-up and the equilibrium are
:mod:`symmotor.analysis.atrest`): the complete spectrum from the low-rank factorisation
and the analytic count of its structural zeros, the dense Jacobian at small sizes, the
boundary layers on, the arm block alone, and all of it in one call
(:func:`at_rest_spectrum`).

The right-hand side depends on the weights only through the observation ``c(X)`` of
:func:`symmotor.analysis.atrest.observation_function` (``m = 6 + 4N`` numbers), so the
Jacobian is ``A = J^ D`` and its spectrum that of the m x m matrix ``D J^`` plus
``n - m`` exact zeros (Sylvester's determinant identity): the complete spectrum of the
19,308-state system costs 14 Jacobian-vector products (:func:`low_rank_spectrum`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from symmotor.analysis import stability as st
from symmotor.analysis.atrest import (AtRestProblem, EquilibriumInfo, _check_simplex,
                                      _observe, _unit, at_rest_equilibrium, at_rest_problem,
                                      continuous_form, observation_function)
from symmotor.control.controller import Controller
from symmotor.control.coupled import StateLayout
from symmotor.model.params import check_finite

__all__ = ["neutral_count", "LowRankSpectrum", "low_rank_spectrum", "dense_spectrum",
           "boundary_layer_spectrum", "arm_block_spectrum", "AtRestAnalysis",
           "at_rest_spectrum"]


def neutral_count(layout: StateLayout, n_gate=None):
    """Analytic number of structurally neutral directions of the at-rest Jacobian.

    ``n - m`` with ``m = 4 + 2N + n_z + 2 + 2N`` (the observation of
    :func:`observation_function`): ``2 N n_id - 2`` inverse-weight directions (only
    ``sum_j lambda_j W_j g_id`` enters the rates, (8.2)) and ``2 n_fd - 2`` per forward
    model (only ``V_i g_fd`` enters, (8.6)), per output pair of the rank-one rules.

    Parameters
    ----------
    layout : StateLayout
        Layout of the coupled state.
    n_gate : int, optional
        Size of the gating strategy's state (``layout.z_size`` by default).

    Returns
    -------
    dict
        ``total`` and per block: ``w`` (all inverse weights jointly), ``v1``.. .

    Examples
    --------
    Two modules with the smallest grids (64-node forward and inverse nets):

    >>> from symmotor.analysis.restspectrum import neutral_count
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.control.coupled import StateLayout
    >>> from symmotor.recipes import empty_module
    >>> ctrl = Controller([empty_module(2, 2, name=str(i)) for i in range(2)])
    >>> layout = StateLayout.of(ctrl)
    >>> layout.size, neutral_count(layout)
    (520, {'total': 506, 'm': 14, 'w': 254, 'v1': 126, 'v2': 126})
    """
    N = layout.n_modules
    nz = layout.z_size if n_gate is None else int(n_gate)
    m = 4 + 2 * N + nz + 2 + 2 * N
    out = {"total": layout.size - m, "m": m, "w": N * layout.id_size - 2}
    for i in range(N):
        out[f"v{i + 1}"] = layout.fd_size - 2
    return out


@dataclass(frozen=True, eq=False)
class LowRankSpectrum:
    """Complete spectrum of the at-rest Jacobian from its low-rank factorisation.

    Parameters
    ----------
    n : int
        State dimension.
    m : int
        Observation size (rank bound of the Jacobian).
    reduced : ndarray of complex
        The m eigenvalues of ``S = D J^`` (sorted by decreasing real part); the rest of
        the spectrum is ``n - m`` exact zeros.
    shares : ndarray
        ``(m, n_blocks)``: share of each reduced eigenvalue's full eigenvector
        ``J^ y`` in the named blocks (rows of eigenvalues ~0 use ``y`` in c-space).
    block_names : tuple of str
        Column names of ``shares`` (the layout's blocks).
    c_shares : ndarray
        ``(m, n_cblocks)``: shares of the reduced eigenvectors in the observation blocks.
    c_block_names : tuple of str
        Observation block names.
    counts : dict
        ``stable``, ``neutral``, ``unstable`` over all n eigenvalues.
    neutral_blocks : dict
        Analytic dimension of the structurally neutral subspace per block
        (:func:`neutral_count`) plus ``reduced`` (neutral reduced eigenvalues).
    tol : float
        Neutral band |Re| <= tol.
    checks : dict
        Numerical verification at full size: ``null_residual`` (``|A d| / (|A| |d|)`` for
        random ``d`` in the null space of D), ``eig_residual`` (largest
        ``|A x - mu x| / |mu x|``), ``products`` used; with ``arnoldi_k``: ``arnoldi``
        (largest-magnitude eigenvalues from seeded Arnoldi on Jacobian-vector products,
        :func:`symmotor.analysis.stability.arnoldi`), ``arnoldi_vs_reduced`` (largest
        relative distance to the reduced spectrum), ``arnoldi_converged``,
        ``arnoldi_residual`` (largest ``|A x - mu x| / |mu|``, unit x) and
        ``arnoldi_products``.
    wall_s : float
        Seconds.
    """

    n: int
    m: int
    reduced: np.ndarray
    shares: np.ndarray
    block_names: tuple
    c_shares: np.ndarray
    c_block_names: tuple
    counts: dict
    neutral_blocks: dict
    tol: float
    checks: dict
    wall_s: float

    def leading(self, k=8):
        """The ``k`` reduced eigenvalues of largest real part (``[re, im]`` pairs).

        Parameters
        ----------
        k : int
            How many.
        """
        return [[float(v.real), float(v.imag)] for v in self.reduced[:k]]

    def lambda_modes(self, min_share=0.1):
        """Reduced eigenvalues whose eigenvector has at least ``min_share`` in lambda.

        Parameters
        ----------
        min_share : float
            Threshold on the lambda share.
        """
        j = self.block_names.index("lambda")
        return [{"value": [float(v.real), float(v.imag)], "kind": k,
                 "share_lambda": float(s[j]),
                 "shares": {b: float(x) for b, x in zip(self.block_names, s) if x > 1e-3}}
                for v, k, s in zip(self.reduced,
                                   st.classify_eigenvalues(self.reduced, self.tol),
                                   self.shares) if s[j] >= min_share]

    def to_dict(self):
        """JSON-safe summary."""
        return {"n": self.n, "m": self.m, "counts": self.counts,
                "reduced": [[float(v.real), float(v.imag)] for v in self.reduced],
                "kinds": list(st.classify_eigenvalues(self.reduced, self.tol)),
                "blocks": list(self.block_names),
                "shares": self.shares.tolist(), "c_blocks": list(self.c_block_names),
                "c_shares": self.c_shares.tolist(), "neutral_blocks": self.neutral_blocks,
                "tol": self.tol, "checks": self.checks, "wall_s": self.wall_s}


def low_rank_spectrum(problem: AtRestProblem, X, tol=None, arnoldi_k=0, n_null_checks=3,
                      seed=0):
    """Complete spectrum of ``A = dF/dX`` at ``X`` through ``A = J^ D`` (module docstring).

    Parameters
    ----------
    problem : AtRestProblem
        The system.
    X : array-like
        The point (an equilibrium from :func:`at_rest_equilibrium`).
    tol : float, optional
        Neutral band |Re| <= tol; default ``1e-9 max(1, |S|)``.
    arnoldi_k : int
        If > 0, also compute that many largest-magnitude eigenvalues by Arnoldi on the
        matrix-free Jacobian (:func:`symmotor.analysis.stability.jvp`) as a cross-check.
    n_null_checks : int
        Random null-space directions of ``D`` applied to ``A`` to verify that they are
        exactly neutral.
    seed : int
        Seed of those directions and of the Arnoldi start vector (two independent
        generators: the checks do not depend on ``arnoldi_k``).

    Returns
    -------
    LowRankSpectrum

    Examples
    --------
    The complete spectrum of the 520-state system of :func:`at_rest_equilibrium`'s
    example from 14 products, cross-checked by Arnoldi:

    >>> import numpy as np
    >>> from symmotor.analysis import atrest
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.recipes import random_modules
    >>> mods = random_modules(2)   # seeded small random weights
    >>> problem = atrest.at_rest_problem(atrest.continuous_form(
    ...     Controller(mods, lam=[0.5, 0.5], sig2=[0.3, 0.72])))
    >>> X, _ = atrest.at_rest_equilibrium(problem, lam0=[0.5, 0.5])
    >>> from symmotor.analysis.restspectrum import low_rank_spectrum
    >>> spec = low_rank_spectrum(problem, X, arnoldi_k=4)
    >>> spec.n, spec.m, spec.counts
    (520, 14, {'stable': 10, 'neutral': 508, 'unstable': 2})
    >>> spec.checks["arnoldi_converged"], spec.checks["arnoldi_vs_reduced"] < 1e-10
    (True, True)
    """
    t0 = time.time()
    lay = problem.layout
    X = check_finite("X", X).astype(float)
    _, _, _, D, cblocks = _observe(problem, X)
    D = D.toarray()
    m, n = D.shape
    P = np.linalg.solve(D @ D.T, D).T  # right inverse: D P = I
    A = st.jvp(problem.F, X, *problem.args)
    Jh = np.column_stack([A @ P[:, k] for k in range(m)])
    S = D @ Jh
    mu, Y = np.linalg.eig(S)
    order = np.lexsort((-mu.imag, -mu.real))
    mu, Y = mu[order], Y[:, order]
    scale = max(1.0, float(np.abs(S).max()))
    tol = 1e-9 * scale if tol is None else float(tol)
    Xv = Jh @ Y
    names = tuple(lay.blocks)
    shares = np.zeros((m, len(names)))
    cnames = tuple(cblocks)
    cshares = np.zeros((m, len(cnames)))
    for k in range(m):
        cshares[k] = st.eigenvector_shares(Y[:, k], cblocks, floor=1e-300)[0]
        xk = Xv[:, k]
        if abs(mu[k]) > tol and np.linalg.norm(xk) > 0:
            shares[k] = st.eigenvector_shares(xk, lay.blocks, floor=1e-300)[0]
        else:  # eigenvector of a zero eigenvalue of S: attribute through c-space
            for name in cblocks:
                tgt = {"u": "w1", "z": "z"}.get(name, name.replace("xdd_hat", "v"))
                if tgt in names:
                    shares[k, names.index(tgt)] += cshares[k, list(cnames).index(name)]
            shares[k] /= max(shares[k].sum(), 1e-300)
    kinds = st.classify_eigenvalues(mu, tol)
    nc = neutral_count(lay)
    counts = {kd: kinds.count(kd) for kd in st.KINDS}
    counts["neutral"] += n - m
    neutral_blocks = {k: v for k, v in nc.items() if k not in ("total", "m")}
    neutral_blocks["reduced"] = kinds.count("neutral")
    # Checks: exact neutrality of null(D) and eigen-residuals, by matrix-free products.
    rng = np.random.default_rng(seed)
    normA = np.linalg.norm(Jh, 2) * np.linalg.norm(D, 2)
    null_res = []
    for _ in range(int(n_null_checks)):
        d = rng.standard_normal(n)
        d -= P @ (D @ d)
        null_res.append(float(np.linalg.norm(A @ d) / (normA * np.linalg.norm(d))))
    eig_res = []
    for k in range(m):
        if abs(mu[k]) > tol:
            xk = Xv[:, k]
            eig_res.append(float(np.linalg.norm(A @ xk - mu[k] * xk)
                                 / np.linalg.norm(mu[k] * xk)))
    checks = {"null_residual": max(null_res) if null_res else None,
              "eig_residual": max(eig_res) if eig_res else None,
              "products": m + len(null_res) + len(eig_res)}
    if arnoldi_k:
        run = st.arnoldi(A, int(arnoldi_k), "LM", seed=seed, tol=1e-10,
                         ncv=min(n - 1, max(2 * int(arnoldi_k) + 1, 20)))
        vals = run.values[np.argsort(-np.abs(run.values))]
        checks["arnoldi"] = [[float(v.real), float(v.imag)] for v in vals]
        checks["arnoldi_vs_reduced"] = float(max(
            min(abs(v - r) for r in mu) / max(1.0, abs(v)) for v in vals)) \
            if vals.size else None
        checks["arnoldi_converged"] = run.converged
        checks["arnoldi_residual"] = run.max_relative_residual
        checks["arnoldi_products"] = run.products
    return LowRankSpectrum(n, m, mu, shares, names, cshares, cnames, counts,
                           neutral_blocks, float(tol), checks, time.time() - t0)


def dense_spectrum(problem: AtRestProblem, X, tol=None):
    """Dense AD Jacobian and its eigen report, for small networks (verification).

    Parameters
    ----------
    problem : AtRestProblem
        The system.
    X : array-like
        The point.
    tol : float, optional
        Neutral band; default ``1e-9 max(1, max |A_ij|)`` (as :func:`low_rank_spectrum`).

    Returns
    -------
    symmotor.analysis.stability.EigenReport
    """
    A = st.jacobian(problem.F, X, *problem.args)
    tol = 1e-9 * max(1.0, float(np.abs(A).max())) if tol is None else float(tol)
    return st.eigen_report(A, problem.layout.blocks, tol=tol, dense_max=A.shape[0])


def boundary_layer_spectrum(problem: AtRestProblem, X, n_checks=3, seed=0):
    """Spectrum at rest with the boundary layers **on** (section 5.2, Fig. 7-16).

    At an at-rest equilibrium the errors are zero, inside every layer ``tol / lambda_i``,
    so every learning rate and its derivative vanish: the weight rows of ``A`` are zero,
    ``A = [[A_cc, A_cw], [0, 0]]`` in (core, weights) order, and the spectrum is that of
    the core block (arm, lambda, sigma^2, z) plus one exact zero per weight.

    Parameters
    ----------
    problem : AtRestProblem
        Built from a controller with the boundary layers on.
    X : array-like
        An at-rest equilibrium (e.g. found in the continuous form).
    n_checks : int
        Random directions whose image is checked to have zero weight rows.
    seed : int
        Seed of those directions.

    Returns
    -------
    dict
        ``weight_row_norm`` (largest ``|(A d)_weights| / |d|``), ``core_eigenvalues``,
        ``counts`` over all n eigenvalues, ``n_weight_zeros``.
    """
    lay = problem.layout
    X = check_finite("X", X).astype(float)
    A = st.jvp(problem.F, X, *problem.args)
    core = np.concatenate([np.arange(lay.size)[lay.blocks[b]]
                           for b in ("arm", "lambda", "sigma2", "z")])
    wmask = np.ones(lay.size, bool)
    wmask[core] = False
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(int(n_checks)):
        d = rng.standard_normal(lay.size)
        worst = max(worst, float(np.linalg.norm((A @ d)[wmask]) / np.linalg.norm(d)))
    Acc = np.column_stack([(A @ _unit(lay.size, i))[core] for i in core])
    ev = np.linalg.eigvals(Acc)
    ev = ev[np.lexsort((-ev.imag, -ev.real))]
    tol = 1e-9 * max(1.0, float(np.abs(Acc).max()))
    kinds = st.classify_eigenvalues(ev, tol)
    counts = {k: kinds.count(k) for k in st.KINDS}
    counts["neutral"] += int(wmask.sum())
    return {"weight_row_norm": worst, "n_weight_zeros": int(wmask.sum()),
            "core_eigenvalues": [[float(v.real), float(v.imag)] for v in ev],
            "core_kinds": list(kinds), "counts": counts}


def arm_block_spectrum(ctrl: Controller, lam, field=None, home=None):
    """Eigenvalues of the arm alone at rest under the frozen blended command (5.8).

    Every learned block and the gating are frozen; the arm settles where ``u = theta``
    and the 4 x 4 arm block of the Jacobian is formed by 4 Jacobian-vector products. This
    separates the arm's own stability under the trained inverse models from the learning
    and gating modes of :func:`low_rank_spectrum`.

    Parameters
    ----------
    ctrl : Controller
        Supplies the networks (deep-copied by :func:`continuous_form`).
    lam : array-like
        Responsibilities blending the inverse models.
    field : dict, optional
        Field parameter values (e.g. the curl gain ``{"b_c": 40.0}`` [N s/m]).
    home : array-like, optional
        Desired (and initial) hand position.

    Returns
    -------
    dict
        ``lambda``, ``field``, ``eigenvalues`` (``[re, im]``), ``stable`` (all Re < 0),
        ``hand_error`` of the rest point [m].
    """
    cc = continuous_form(ctrl, lam=lam)
    frozen = tuple(b for b in StateLayout.of(cc).blocks if b != "arm")
    pb = at_rest_problem(cc, home=home, field=field, frozen=frozen)
    X, info = at_rest_equilibrium(pb)
    A = st.jvp(pb.F, X, *pb.args)
    arm = np.arange(pb.layout.size)[pb.layout.blocks["arm"]]
    M = np.column_stack([(A @ _unit(pb.layout.size, i))[arm] for i in arm])
    ev = np.linalg.eigvals(M)
    ev = ev[np.lexsort((-ev.imag, -ev.real))]
    return {"lambda": [float(v) for v in lam], "field": dict(field or {}),
            "eigenvalues": [[float(v.real), float(v.imag)] for v in ev],
            "stable": all(k == "stable" for k in st.classify_eigenvalues(ev)),
            "hand_error": info.hand_error}



@dataclass(frozen=True, eq=False)
class AtRestAnalysis:
    """The full controller at rest: its equilibrium and complete spectrum.

    Parameters
    ----------
    problem : AtRestProblem
        The coupled system at home (continuous form).
    X : ndarray
        The equilibrium state.
    equilibrium : EquilibriumInfo
        How it was found.
    spectrum : LowRankSpectrum
        Its complete spectrum.
    """

    problem: AtRestProblem
    X: np.ndarray
    equilibrium: EquilibriumInfo
    spectrum: LowRankSpectrum

    def summary(self, k=4):
        """A few lines: state size, eigenvalue counts, the ``k`` leading eigenvalues and
        the modes with a share in lambda."""
        sp, eq = self.spectrum, self.equilibrium
        lead = ", ".join(f"{re:.4g}{im:+.4g}j" for re, im in sp.leading(k))
        lines = [f"at rest: {sp.n} states, equilibrium residual {eq.residual:.2g}, "
                 f"lambda {np.round(eq.lam, 3).tolist()}",
                 "eigenvalues: " + ", ".join(f"{c} {kind}" for kind, c in sp.counts.items()),
                 f"leading: {lead}"]
        lines += [f"lambda mode {m['value'][0]:.4g}{m['value'][1]:+.4g}j ({m['kind']}, "
                  f"share {m['share_lambda']:.2f})" for m in sp.lambda_modes(min_share=0.5)]
        return "\n".join(lines)

    def to_dict(self):
        """JSON-safe form: equilibrium and spectrum."""
        return {"equilibrium": self.equilibrium.to_dict(), "spectrum": self.spectrum.to_dict(),
                "lambda_modes": self.spectrum.lambda_modes()}


def at_rest_spectrum(ctrl: Controller, field=None, home=None, lam0=None, arnoldi_k=0,
                     seed=0, freeze=None):
    """Equilibrium and complete spectrum of a controller at rest, in one call.

    The continuous form of ``ctrl`` (:func:`continuous_form`, boundary layers off), its
    coupled system at ``home`` in the context ``field`` (:func:`at_rest_problem`), the
    equilibrium nearest its present weights (:func:`at_rest_equilibrium`; lambda solved
    on the simplex) and the complete spectrum by the low-rank factorisation
    (:func:`low_rank_spectrum`).

    What is solved for and what is held. At rest every module's prediction error is its
    own estimate ``e_i = -xdd_hat_i`` and, with the variances free, (8.9) gives
    ``sigma_i^2 = alpha |e_i|^2``: the soft max (8.10) of ``-|e_i|^2 / sigma_i^2 =
    -1 / alpha`` is uniform, so the equilibrium has ``lambda = 1/N`` whatever the
    training left (the soft-max and Bayesian strategies alike). To analyse the trained
    split, hold the variances (and lambda) at the trained values with ``freeze``. The
    consolidating strategies' state ``z`` (competent use) only accumulates
    (``dz_i/dt = lambda_i c_i > 0``): it has no equilibrium at rest, and unless it is
    frozen the call raises one line saying so.

    Parameters
    ----------
    ctrl : Controller
        Left unchanged.
    field : dict, optional
        Field parameter values of the context.
    home : array-like, optional
        Home hand position [m] (0, 0.35).
    lam0 : array-like, optional
        Starting responsibilities of the Newton solve (uniform by default), or the held
        values when ``lambda`` is frozen without values.
    arnoldi_k : int
        Leading eigenvalues cross-checked by Arnoldi on Jacobian-vector products (0: none).
    seed : int
        Seed of the Arnoldi start vector.
    freeze : iterable of str or dict, optional
        Blocks among ``"lambda"``, ``"sigma2"``, ``"z"`` held fixed (their rates set to
        zero, :func:`at_rest_problem`): names hold the controller's present values (e.g.
        the trained ones; ``lam0`` for lambda if given), a dict maps names to the values
        to hold. A frozen lambda must lie on the simplex.

    Returns
    -------
    AtRestAnalysis

    Raises
    ------
    symmotor.analysis.stability.EquilibriumError
        When Newton finds no equilibrium, when the strategy's state has none at rest (an
        accumulator that is not frozen), or when lambda is off the simplex.
    ValueError
        For an unknown block in ``freeze`` or values of the wrong size.

    Examples
    --------
    Two small modules with random weights (trained ones behave alike):

    >>> from symmotor.control.controller import Controller
    >>> from symmotor.recipes import random_modules
    >>> mods = random_modules(2)   # seeded small random weights
    >>> a = at_rest_spectrum(Controller(mods, lam=[0.5, 0.5], sig2=[0.3, 0.72]))
    >>> a.spectrum.n, sum(a.spectrum.counts.values())
    (520, 520)
    >>> print(a.summary().splitlines()[1])  # doctest: +ELLIPSIS
    eigenvalues: ... stable, ... neutral, ... unstable

    The consolidating strategies' usage state has no equilibrium at rest; held at the
    controller's values with the variances, lambda is solved on the simplex:

    >>> c = Controller(mods, lam=[0.9, 0.1], sig2=[0.3, 0.72], strategy="consolidating")
    >>> at_rest_spectrum(c)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    symmotor.analysis.stability.EquilibriumError: the consolidating strategy's state z[0, 1] ...
    >>> held = at_rest_spectrum(c, freeze=("sigma2", "z"))
    >>> [round(v, 4) for v in held.equilibrium.lam], held.equilibrium.sig2
    ([0.9943, 0.0057], [0.3, 0.72])
    """
    allowed = ("lambda", "sigma2", "z")
    if freeze is None:
        freeze = {}
    if isinstance(freeze, str):
        freeze = (freeze,)
    values = dict(freeze) if isinstance(freeze, dict) else {k: None for k in freeze}
    unknown = sorted(set(values) - set(allowed))
    if unknown:
        raise ValueError(f"freeze: unknown block(s) {unknown}; allowed: {list(allowed)}")
    own = {"lambda": ctrl.lam if lam0 is None else lam0, "sigma2": ctrl.sig2, "z": ctrl.z}
    held = {}
    for k, v in values.items():
        arr = np.asarray(own[k] if v is None else check_finite(f"freeze[{k!r}]", v),
                         float).ravel()
        if arr.size != np.size(own[k]):
            raise ValueError(f"freeze[{k!r}] has {arr.size} numbers, the controller's "
                             f"{k} {np.size(own[k])}")
        held[k] = arr
    if "lambda" in held:
        _check_simplex("frozen lambda", held["lambda"], strict=False)
    cc = continuous_form(ctrl, lam=held.get("lambda"), sig2=held.get("sigma2"))
    if "z" in held:
        cc.z = held["z"]
    problem = at_rest_problem(cc, home=home, field=field, frozen=tuple(held))
    if "lambda" in held:
        lam0 = held["lambda"]
    lam0 = np.full(ctrl.n, 1.0 / ctrl.n) if lam0 is None else lam0
    X, info = at_rest_equilibrium(problem, lam0=lam0)
    spec = low_rank_spectrum(problem, X, arnoldi_k=arnoldi_k, seed=seed)
    return AtRestAnalysis(problem, X, info, spec)
