"""Spectra of linearisations: eigenvalues classified as stable, neutral or unstable (for
flows or maps), eigenvectors attributed to named blocks of the state, and Arnoldi
iteration for states too large for a dense eigensolver.

:func:`eigen_report` is the whole computation for a Jacobian (dense up to ``dense_max``
states, Arnoldi beyond or when ``k`` eigenvalues are asked for). Its building blocks are
public: :func:`classify_eigenvalues`, :func:`eigenvector_shares` (the share of every
eigenvector in named blocks, as (8.22)-(8.23) read off by hand) and :func:`arnoldi`
(ARPACK with a seeded start vector, convergence and residuals reported, never raised):
every Arnoldi computation of the package and of the full-controller modules goes through
it, so runs repeat to the last digit.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from symmotor.analysis.stability.jacobians import _indices

__all__ = ["KINDS", "classify_eigenvalues", "eigenvector_shares", "ArnoldiResult", "arnoldi",
           "EigenCluster", "EigenReport", "eigen_report"]

KINDS = ("stable", "neutral", "unstable")
DENSE_MAX = 3000


@dataclass(frozen=True)
class EigenCluster:
    """A group of (numerically) equal eigenvalues.

    Parameters
    ----------
    value : complex
        Mean of the members.
    multiplicity : int
        Number of members (algebraic multiplicity, as far as computed).
    kind : str
        "stable", "neutral" or "unstable", of ``value``.
    shares : dict
        Block name -> mean share of the members' eigenvectors in that block.
    """

    value: complex
    multiplicity: int
    kind: str
    shares: dict

    def to_dict(self):
        """JSON-safe form."""
        return {"value": [float(self.value.real), float(self.value.imag)],
                "multiplicity": int(self.multiplicity), "kind": self.kind,
                "shares": {k: float(v) for k, v in self.shares.items()}}


@dataclass(frozen=True, eq=False)
class EigenReport:
    """Spectrum of a linearisation with its classification and block attribution.

    Parameters
    ----------
    eigenvalues : ndarray of complex
        Computed eigenvalues, sorted by decreasing real part (then imaginary part).
    kinds : tuple of str
        "stable" (Re < -tol), "neutral" (|Re| <= tol) or "unstable" (Re > tol), per
        eigenvalue.
    shares : ndarray
        ``shares[i, b]``: share of the unit eigenvector ``i`` in block ``b``,
        ``sum_{j in b} |V_ji|^2``; each row sums to 1.
    block_names : tuple of str
        Names of the columns of ``shares`` ("other" collects unnamed coordinates).
    clusters : tuple of EigenCluster
        Eigenvalues grouped within ``cluster_tol``, with multiplicities.
    counts : dict
        Kind -> number of computed eigenvalues.
    n : int
        State dimension.
    complete : bool
        Whether all ``n`` eigenvalues were computed.
    method : str
        "dense" or "arnoldi".
    which : str
        Arnoldi selection ("LR": largest real part, "LM": largest magnitude), "all" when
        dense.
    tol : float
        Neutral band half-width on the real part.
    arnoldi : ArnoldiResult or None
        The Arnoldi run (convergence, residuals, start-vector seed); None when dense.
    """

    eigenvalues: np.ndarray
    kinds: tuple
    shares: np.ndarray
    block_names: tuple
    clusters: tuple
    counts: dict
    n: int
    complete: bool
    method: str
    which: str
    tol: float
    arnoldi: ArnoldiResult | None = None

    def block_shares(self, kind):
        """Summed eigenvector shares per block over the eigenvalues of one ``kind``.

        Parameters
        ----------
        kind : str
            "stable", "neutral" or "unstable".
        """
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        mask = np.array([k == kind for k in self.kinds], bool)
        tot = self.shares[mask].sum(axis=0) if mask.any() else np.zeros(len(self.block_names))
        return {b: float(t) for b, t in zip(self.block_names, tot)}

    def to_dict(self):
        """JSON-safe form (eigenvalues as ``[re, im]`` pairs)."""
        return {"n": int(self.n), "complete": bool(self.complete), "method": self.method,
                "which": self.which, "tol": float(self.tol),
                "counts": {k: int(v) for k, v in self.counts.items()},
                "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
                "kinds": list(self.kinds), "blocks": list(self.block_names),
                "shares": [[float(s) for s in row] for row in self.shares],
                "clusters": [c.to_dict() for c in self.clusters],
                "arnoldi": None if self.arnoldi is None else self.arnoldi.to_dict()}


def _as_operator_or_dense(A):
    if isinstance(A, spla.LinearOperator):
        return A, A.shape
    if sps.issparse(A):
        return A.tocsc().astype(float), A.shape
    arr = np.asarray(A)
    if arr.ndim != 2:
        raise ValueError(f"A must be a square matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("A must be finite")
    return arr.astype(complex if np.iscomplexobj(arr) else float), arr.shape


def _block_columns(blocks, n):
    names, idx, owner = [], [], np.full(n, -1)
    for name, sel in (blocks or {}).items():
        i = _indices(sel, n, f"block {name!r}")
        clash = i[owner[i] >= 0]
        if clash.size:
            raise ValueError(f"block {name!r} overlaps block {names[owner[clash[0]]]!r} "
                             f"at index {int(clash[0])}")
        owner[i] = len(names)
        names.append(str(name))
        idx.append(i)
    rest = np.flatnonzero(owner < 0)
    if rest.size:
        if "other" in names:
            raise ValueError("blocks leave coordinates uncovered and already use the "
                             "name 'other'")
        names.append("other")
        idx.append(rest)
    return tuple(names), idx



def classify_eigenvalues(vals, tol=0.0, discrete=False):
    """Stable, neutral or unstable, per eigenvalue of a flow or of a map.

    Flow (``xdot = A x``, ``discrete=False``): "unstable" if Re > tol, "stable" if
    Re < -tol, else "neutral". Map (``x_{k+1} = M x_k``, multipliers, ``discrete=True``):
    "unstable" if ``|mu| > 1 + tol``, "stable" if ``|mu| < 1 - tol``, else "neutral". A
    NaN decides nothing and counts as "neutral".

    Parameters
    ----------
    vals : array-like of complex
        Eigenvalues (or multipliers).
    tol : float
        Half-width of the neutral band, >= 0.
    discrete : bool
        Classify multipliers of a map against the unit circle instead of eigenvalues of a
        flow against the imaginary axis.

    Returns
    -------
    tuple of str
        One of :data:`KINDS` per value, in the order given.

    Examples
    --------
    >>> from symmotor.analysis.stability import classify_eigenvalues
    >>> classify_eigenvalues([-1.0, 1e-12, 0.5 + 2j], tol=1e-9)
    ('stable', 'neutral', 'unstable')
    >>> classify_eigenvalues([0.5j, -1.0, 1.2], discrete=True)
    ('stable', 'neutral', 'unstable')
    """
    if not tol >= 0:
        raise ValueError(f"tol must be >= 0, got {tol!r}")
    v = np.asarray(vals).ravel()
    if discrete:
        mag = np.abs(v)
        return tuple("unstable" if m > 1 + tol else "stable" if m < 1 - tol else "neutral"
                     for m in mag)
    return tuple("unstable" if e > tol else "stable" if e < -tol else "neutral"
                 for e in v.real)


def _normalise_rows(raw, floor=0.0):
    """``raw / raw.sum(axis=-1)`` (the divisor at least ``floor`` if ``floor > 0``)."""
    total = raw.sum(axis=-1, keepdims=True)
    if floor > 0:
        total = np.maximum(total, floor)
    return raw / total


def _shares(power, idx, floor=0.0):
    """Block sums of ``power`` (rows: coordinates), normalised over the blocks.

    The sums are numpy's ``power[i].sum(axis=0)`` (pairwise over a block for one vector,
    down the columns for several) and the normalisation sums each row of the C-ordered
    result: the floating-point order the callers have always used."""
    if not idx:
        return np.zeros(power.shape[1:] + (0,))
    return _normalise_rows(np.stack([power[i].sum(axis=0) for i in idx], axis=-1), floor)


def eigenvector_shares(vectors, blocks=None, floor=0.0):
    """Share of eigenvectors in named blocks of the state, ``sum_{j in b} |V_ji|^2``.

    The attribution of (8.22)-(8.23), read off by hand in the thesis: which blocks of the
    state (arm, weights, responsibilities, ...) a mode lives in. Each vector's shares are
    normalised to sum to 1.

    Parameters
    ----------
    vectors : array-like, shape (n,) or (n, m)
        One eigenvector, or one per column (any normalisation).
    blocks : dict, "coordinates" or None
        Block name -> slice, index array or boolean mask over the ``n`` coordinates;
        blocks must not overlap. Coordinates in no block are attributed to "other".
        "coordinates": every coordinate its own block, named ``"0"``, ``"1"``, ...
    floor : float
        Smallest divisor of the normalisation (0: none, so a zero vector gives NaN).

    Returns
    -------
    shares : ndarray, shape (n_blocks,) or (m, n_blocks)
        Row ``i``: the shares of vector ``i`` in the blocks ``names``.
    names : tuple of str
        Block names, in the order of ``blocks`` (then "other" if needed).

    Examples
    --------
    >>> import numpy as np
    >>> from symmotor.analysis.stability import eigenvector_shares
    >>> V = np.array([[3.0, 0.0], [4.0, 1.0], [0.0, 1.0]])
    >>> shares, names = eigenvector_shares(V, {"a": [0], "b": slice(1, 2)})
    >>> names
    ('a', 'b', 'other')
    >>> shares.tolist()
    [[0.36, 0.64, 0.0], [0.0, 0.5, 0.5]]
    """
    V = np.asarray(vectors)
    if V.ndim not in (1, 2):
        raise ValueError(f"vectors must have shape (n,) or (n, m), got {V.shape}")
    if isinstance(blocks, str):
        if blocks != "coordinates":
            raise ValueError(f"blocks must be a dict, 'coordinates' or None, got {blocks!r}")
        return (_normalise_rows((np.abs(V) ** 2).T, floor),
                tuple(str(i) for i in range(V.shape[0])))
    names, idx = _block_columns(blocks, V.shape[0])
    return _shares(np.abs(V) ** 2, idx, floor), names


@dataclass(frozen=True, eq=False)
class ArnoldiResult:
    """Outcome of :func:`arnoldi`: eigenpairs, whether ARPACK converged, residuals.

    Parameters
    ----------
    values : ndarray of complex
        Eigenvalues found, in ARPACK's order: all ``k`` if it converged, else only those
        that had converged (possibly none).
    vectors : ndarray of complex, shape (n, len(values))
        Their eigenvectors, as ARPACK returns them (unit 2-norm).
    residuals : ndarray
        ``||A v - mu v|| / ||v||`` per pair, from one extra operator product per pair
        (the two members of a complex-conjugate pair of a real operator share it).
    converged : bool
        False if ARPACK raised ``ArpackNoConvergence`` (caught: the converged values are
        kept and ``message`` says why).
    k : int
        Number of eigenvalues requested.
    which : str
        ARPACK selection ("LM", "LR", ...).
    seed : int or None
        Seed of the start vector; None if ``v0`` was given (or ARPACK's own random start
        was asked for).
    products : int
        Operator applications, the residual products included.
    message : str
        ARPACK's message on no convergence, else "".
    """

    values: np.ndarray
    vectors: np.ndarray
    residuals: np.ndarray
    converged: bool
    k: int
    which: str
    seed: int | None
    products: int
    message: str = ""

    @property
    def n_converged(self):
        """Number of eigenvalues returned."""
        return int(self.values.size)

    @property
    def relative_residuals(self):
        """``residuals / |mu|`` (the residual itself where ``mu = 0``)."""
        mag = np.abs(self.values)
        return np.where(mag > 0, self.residuals / np.where(mag > 0, mag, 1.0),
                        self.residuals)

    @property
    def max_relative_residual(self):
        """Largest of :attr:`relative_residuals` (None if no value converged)."""
        rel = self.relative_residuals
        return float(rel.max()) if rel.size else None

    def to_dict(self):
        """JSON-safe summary (no vectors)."""
        return {"k": int(self.k), "which": self.which, "seed": self.seed,
                "converged": bool(self.converged), "n_converged": self.n_converged,
                "products": int(self.products),
                "residuals": [float(r) for r in self.residuals],
                "max_relative_residual": self.max_relative_residual,
                "message": self.message}


def _pair_residuals(op, vals, vecs, real):
    res = np.empty(vals.size)
    for j in range(vals.size):
        v = vecs[:, j]
        if (real and j and vals[j].imag != 0 and vals[j] == np.conj(vals[j - 1])
                and np.array_equal(v, np.conj(vecs[:, j - 1]))):
            res[j] = res[j - 1]  # A conj(v) - conj(mu) conj(v) = conj(A v - mu v)
            continue
        res[j] = np.linalg.norm(op.matvec(v) - vals[j] * v) / np.linalg.norm(v)
    return res


def arnoldi(operator, k, which="LM", v0=None, seed=0, tol=0.0, ncv=None, maxiter=None):
    """``k`` eigenvalues of a square operator by ARPACK, repeatable and never raising on
    no convergence.

    Implicitly restarted Arnoldi (``scipy.sparse.linalg.eigs``) from the start vector
    ``v0``, by default ``np.random.default_rng(seed).standard_normal(n)``: the same call
    gives the same digits (ARPACK's own random start, used when no ``v0`` is given, makes
    the last digits and, on a tight budget, even which eigenvalues converge differ from
    run to run). ``ArpackNoConvergence`` is caught and reported as ``converged=False``
    with the eigenvalues that did converge. Every pair's residual is measured with one
    more operator product.

    Parameters
    ----------
    operator : ndarray, scipy.sparse matrix or LinearOperator
        Square, ``n x n``, ``n >= 3``.
    k : int
        Number of eigenvalues, ``1 <= k <= n - 2``.
    which : {"LM", "SM", "LR", "SR", "LI", "SI"}
        ARPACK selection: largest magnitude, smallest magnitude, largest/smallest real or
        imaginary part.
    v0 : array-like, shape (n,), optional
        Start vector; overrides ``seed``.
    seed : int or None
        Seed of the default start vector (None with no ``v0``: ARPACK's random start).
    tol : float
        ARPACK relative accuracy (0: machine precision).
    ncv : int or None
        Arnoldi basis size (ARPACK's default ``min(n, max(2 k + 1, 20))`` if None).
    maxiter : int or None
        ARPACK restart limit (``10 n`` if None).

    Returns
    -------
    ArnoldiResult

    Examples
    --------
    >>> import numpy as np
    >>> from symmotor.analysis.stability import arnoldi
    >>> A = np.diag(np.arange(1.0, 11.0))
    >>> res = arnoldi(A, 2)
    >>> print(np.sort(res.values.real), res.converged, bool(res.residuals.max() < 1e-12))
    [ 9. 10.] True True
    >>> bool(np.array_equal(res.values, arnoldi(A, 2).values))  # seed 0 both times
    True
    """
    op = spla.aslinearoperator(operator)
    n = int(op.shape[0])
    if op.shape[1] != n:
        raise ValueError(f"operator must be square, got shape {op.shape}")
    if int(k) != k or not 1 <= k <= n - 2:
        raise ValueError(f"k must be an integer in [1, n - 2] = [1, {n - 2}] for ARPACK, "
                         f"got {k!r}")
    if v0 is not None:
        v0 = np.asarray(v0)
        if v0.shape != (n,) or not np.all(np.isfinite(v0)):
            raise ValueError(f"v0 must be a finite vector of shape ({n},), got shape "
                             f"{v0.shape}")
        seed = None
    elif seed is not None:
        v0 = np.random.default_rng(seed).standard_normal(n)
    count = [0]

    def mv(x):
        count[0] += 1
        return op.matvec(x)

    counted = spla.LinearOperator(op.shape, matvec=mv, dtype=op.dtype)
    try:
        vals, vecs = spla.eigs(counted, k=int(k), which=which, v0=v0, tol=tol, ncv=ncv,
                               maxiter=maxiter)
        converged, message = True, ""
    except spla.ArpackNoConvergence as exc:
        vals, vecs = exc.eigenvalues, exc.eigenvectors
        converged, message = False, str(exc)
    vals = np.asarray(vals, complex).ravel()
    vecs = np.asarray(vecs, complex).reshape(n, vals.size)
    res = _pair_residuals(counted, vals, vecs, np.dtype(op.dtype).kind != "c")
    return ArnoldiResult(vals, vecs, res, converged, int(k), which, seed, count[0],
                         message)

def _cluster(vals, tol, shares, names, cluster_tol):
    groups = []
    for i in np.argsort(-vals.real, kind="stable"):
        for g in groups:
            c = np.mean(vals[g])
            if abs(vals[i] - c) <= cluster_tol * max(1.0, abs(c)):
                g.append(i)
                break
        else:
            groups.append([i])
    out = []
    for g in groups:
        c = complex(np.mean(vals[g]))
        out.append(EigenCluster(c, len(g), classify_eigenvalues([c], tol)[0],
                                {b: float(s) for b, s in zip(names, shares[g].mean(0))}))
    return tuple(out)


def eigen_report(A, blocks=None, tol=1e-9, k=None, which="LR", dense_max=DENSE_MAX,
                 cluster_tol=1e-6, arnoldi_tol=0.0, ncv=None, maxiter=None, seed=0):
    """Eigenvalues of a linearisation, classified and attributed to named state blocks.

    Lyapunov's indirect method (8.21)-(8.23), (C.34): which modes are stable, neutral or
    unstable, how often each eigenvalue occurs, and in which blocks of the state (arm,
    weights, responsibilities, ...) its eigenvector lives.

    Parameters
    ----------
    A : ndarray, scipy.sparse matrix or LinearOperator
        Square Jacobian (e.g. from :func:`jacobian` or :func:`jvp`).
    blocks : dict or None
        Block name -> slice, index array or boolean mask; blocks must not overlap.
        Coordinates in no block are attributed to "other".
    tol : float
        Half-width of the neutral band: |Re| <= tol is "neutral".
    k : int or None
        Number of eigenvalues wanted. None: all, by dense ``numpy.linalg.eig`` (a
        LinearOperator is applied to the identity) when ``n <= dense_max``. An integer
        ``k < n - 1`` (or None with ``n > dense_max``, then ``k = 6``): Arnoldi iteration,
        ``scipy.sparse.linalg.eigs``.
    which : {"LR", "LM"}
        Arnoldi selection: largest real part (the ones that decide stability) or largest
        magnitude.
    dense_max : int
        Largest ``n`` for the dense path.
    cluster_tol : float
        Relative distance ``|a - b| <= cluster_tol * max(1, |b|)`` under which eigenvalues
        count as one with multiplicity.
    arnoldi_tol : float
        Relative accuracy for ARPACK (0: machine precision).
    ncv : int or None
        Arnoldi basis size (ARPACK default if None).
    maxiter : int or None
        ARPACK restart limit (ARPACK default if None).
    seed : int or None
        Seed of the Arnoldi start vector (:func:`arnoldi`); on no convergence the report
        holds the eigenvalues that converged and ``arnoldi.converged`` is False.

    Returns
    -------
    EigenReport

    Examples
    --------
    A saddle with a neutral direction, blocks "x" (coordinates 0, 1) and "v" (2):

    >>> import numpy as np
    >>> from symmotor.analysis.stability import eigen_report, lyapunov_verdict
    >>> A = np.array([[-1.0, 2.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.0]])
    >>> rep = eigen_report(A, {"x": slice(0, 2), "v": [2]})
    >>> print(rep.eigenvalues.real, rep.kinds)
    [ 0.5  0.  -1. ] ('unstable', 'neutral', 'stable')
    >>> rep.counts, rep.block_shares("neutral")
    ({'stable': 1, 'neutral': 1, 'unstable': 1}, {'x': 0.0, 'v': 1.0})
    >>> lyapunov_verdict(rep).verdict
    'unstable'
    """
    if not tol >= 0:
        raise ValueError(f"tol must be >= 0, got {tol!r}")
    if which not in ("LR", "LM"):
        raise ValueError(f"which must be 'LR' or 'LM', got {which!r}")
    op, shape = _as_operator_or_dense(A)
    if shape[0] != shape[1]:
        raise ValueError(f"A must be square, got shape {shape}")
    n = int(shape[0])
    names, idx = _block_columns(blocks, n)
    if k is not None and (int(k) != k or k < 1):
        raise ValueError(f"k must be a positive integer or None, got {k!r}")
    use_dense = (k is None and n <= dense_max) or (k is not None and k >= n - 1)
    if use_dense:
        if isinstance(op, spla.LinearOperator):
            M = op.matmat(np.eye(n))
        elif sps.issparse(op):
            M = op.toarray()
        else:
            M = op
        vals, vecs = np.linalg.eig(M)
        method, sel_which = "dense", "all"
        if k is not None:
            key = -vals.real if which == "LR" else -np.abs(vals)
            keep = np.argsort(key, kind="stable")[:int(k)]
            vals, vecs = vals[keep], vecs[:, keep]
        run = None
    else:
        run = arnoldi(op, 6 if k is None else int(k), which, seed=seed, tol=arnoldi_tol,
                      ncv=ncv, maxiter=maxiter)
        vals, vecs = run.values, run.vectors
        method, sel_which = "arnoldi", which
    vecs = vecs / np.linalg.norm(vecs, axis=0, keepdims=True)
    order = np.lexsort((-vals.imag, -vals.real))
    vals, vecs = vals[order], vecs[:, order]
    shares = _shares(np.abs(vecs) ** 2, idx)
    kinds = classify_eigenvalues(vals, tol)
    counts = {kd: int(sum(1 for x in kinds if x == kd)) for kd in KINDS}
    clusters = _cluster(vals, tol, shares, names, cluster_tol)
    return EigenReport(eigenvalues=vals.astype(complex), kinds=kinds, shares=shares,
                       block_names=names, clusters=clusters, counts=counts, n=n,
                       complete=vals.size == n, method=method, which=sel_which,
                       tol=float(tol), arnoldi=run)
