"""Gaussian radial basis function networks on a regular grid (chapter 3, Appendix B).

``phi(u, W) = W g(u)`` with ``g_i(u) = exp(-||z(u) - c_i||^2 / r)``, (3.3)/(B.1), where
``z`` is the input in normalised coordinates in which neighbouring centres are one unit
apart along each axis (``delta_k = range_k / (n_k - 1)``) and ``r`` is the width ratio
sigma^2/delta (1 in the thesis, section 7.2; SPEC item 7). Centres sit on the grid points,
domain edges included.

The network is written once as CasADi expressions: :meth:`Grid.activations` builds the
tensor-product activation vector from one 1-D Gaussian vector per input (``kron``), so a
4096-node network costs 24 exponentials and an outer product. Numeric evaluation and
training go through ``casadi.Function`` objects built from those expressions.

Weights are a matrix ``W`` of shape (n_out, n_nodes); in flat state vectors they are
``vec(W)`` in column-major (CasADi) order. Node ``i`` enumerates the grid with the first
input varying slowest.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from .params import check_finite, check_positive

__all__ = ["Grid", "RBFNet", "step_size", "online_update", "DomainStats"]


@dataclass(frozen=True)
class Grid:
    """A box domain with a regular grid of Gaussian centres.

    Parameters
    ----------
    lower, upper : tuple of float
        Domain bounds per input; ``lower < upper``.
    nodes : tuple of int
        Centres per input (>= 2).
    width : float
        Width ratio sigma^2/delta in normalised coordinates (1.0, section 7.2).
    """

    lower: tuple
    upper: tuple
    nodes: tuple
    width: float = 1.0

    def __post_init__(self):
        lo, hi = check_finite("lower", self.lower), check_finite("upper", self.upper)
        if lo.ndim != 1 or lo.shape != hi.shape or len(self.nodes) != lo.size:
            raise ValueError(f"lower {self.lower!r}, upper {self.upper!r} and nodes "
                             f"{self.nodes!r} must be 1-D of one length")
        bad = np.flatnonzero(hi <= lo)
        if bad.size:
            k = bad[0]
            raise ValueError(f"upper[{k}]={hi[k]} must be > lower[{k}]={lo[k]}")
        for k, n in enumerate(self.nodes):
            if int(n) != n or n < 2:
                raise ValueError(f"nodes[{k}] must be an integer >= 2, got {n!r}")
        check_positive("width", self.width)
        object.__setattr__(self, "lower", tuple(float(v) for v in lo))
        object.__setattr__(self, "upper", tuple(float(v) for v in hi))
        object.__setattr__(self, "nodes", tuple(int(n) for n in self.nodes))

    @property
    def n_in(self):
        """Number of inputs."""
        return len(self.nodes)

    @property
    def n_nodes(self):
        """Number of centres, the product of ``nodes``."""
        return int(np.prod(self.nodes))

    @property
    def delta(self):
        """Centre spacing per input, in input units."""
        return (np.array(self.upper) - np.array(self.lower)) / (np.array(self.nodes) - 1)

    def centres(self):
        """Centres in input units, shape (n_nodes, n_in), first input slowest."""
        axes = [np.linspace(a, b, n) for a, b, n in zip(self.lower, self.upper, self.nodes)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, self.n_in)

    def activations(self, u):
        """Activation vector g(u), (n_nodes, 1), as a CasADi expression of ``u``.

        Separable: the product of the 1-D Gaussians of each input, combined by ``kron``.
        """
        g = None
        for k in range(self.n_in):
            z = (u[k] - self.lower[k]) / self.delta[k]
            g1 = ca.exp(-(z - ca.DM(np.arange(self.nodes[k], dtype=float))) ** 2 / self.width)
            g = g1 if g is None else ca.kron(g, g1)
        return g

    def outside(self, u):
        """Boolean mask of the rows of ``u`` (N, n_in) that lie outside the box."""
        u = np.atleast_2d(u)
        return np.any((u < np.array(self.lower)) | (u > np.array(self.upper)), axis=1)

    def to_dict(self):
        """JSON-safe description."""
        return {"lower": list(self.lower), "upper": list(self.upper),
                "nodes": list(self.nodes), "width": self.width}


def step_size(err_norm, alpha, tol=0.0, ramp=0.0):
    """Learning rate with a boundary layer and the shaped step (SPEC item 6, Fig. 7-16 C).

    Zero while ``err_norm < tol``; rising as a smoothstep over ``[tol, tol + ramp]`` to
    ``alpha``; ``alpha`` beyond. ``ramp = 0`` is the plain boundary layer. CasADi
    expression, generic over SX/MX/DM.
    """
    hard = ca.if_else(err_norm < tol, 0, alpha)
    if isinstance(ramp, (int, float)) and ramp == 0:
        return hard
    s = ca.fmin(ca.fmax((err_norm - tol) / ca.fmax(ramp, 1e-300), 0), 1)
    return ca.if_else(ramp > 0, alpha * s * s * (3 - 2 * s), hard)


def online_update(W, g, err, rate):
    """One gradient step of (3.6)/(B.4): ``W + rate * err g^T`` for E = 1/2 ||err||^2."""
    return W + rate * ca.mtimes(err, g.T)


@dataclass
class DomainStats:
    """Count of numeric evaluations and of inputs found outside the domain."""

    evaluated: int = 0
    outside: int = 0
    worst: list = field(default_factory=list)

    def record(self, grid, u):
        """Add the rows of ``u`` to the counts; keep the first few outside points."""
        mask = grid.outside(u)
        self.evaluated += len(mask)
        self.outside += int(mask.sum())
        if mask.any() and len(self.worst) < 5:
            self.worst.extend(np.atleast_2d(u)[mask][: 5 - len(self.worst)].tolist())

    def to_dict(self):
        """JSON-safe summary."""
        return {"evaluated": self.evaluated, "outside": self.outside,
                "fraction_outside": self.outside / max(self.evaluated, 1),
                "examples": self.worst}


class RBFNet:
    """A grid GRBF network with its weights, (3.3).

    Parameters
    ----------
    grid : Grid
        Domain and centres.
    n_out : int
        Number of outputs.
    weights : array-like, optional
        Initial weights (n_out, n_nodes); zeros by default (section 7.3).
    name : str
        Used in Function names, messages and saved files.
    """

    def __init__(self, grid: Grid, n_out: int, weights=None, name="net"):
        if int(n_out) != n_out or n_out < 1:
            raise ValueError(f"n_out must be an integer >= 1, got {n_out!r}")
        self.grid, self.n_out, self.name = grid, int(n_out), name
        shape = (self.n_out, grid.n_nodes)
        if weights is None:
            self.W = np.zeros(shape)
        else:
            w = check_finite("weights", weights)
            if w.shape != shape:
                raise ValueError(f"weights must have shape {shape}, got {w.shape}")
            self.W = w.astype(float).copy()
        self.stats = DomainStats()

    # -- symbolic ---------------------------------------------------------------------
    def output(self, u, W):
        """Network output W g(u) as a CasADi expression, (3.3)."""
        return ca.mtimes(W, self.grid.activations(u))

    def symbols(self, kind=ca.SX):
        """Fresh symbols ``(u, W)`` of the right sizes."""
        return kind.sym("u", self.grid.n_in), kind.sym("W", self.n_out, self.grid.n_nodes)

    @cached_property
    def function(self):
        """``casadi.Function`` (u, W) -> y."""
        u, W = self.symbols()
        return ca.Function(f"{self.name}_eval", [u, W], [self.output(u, W)],
                           ["u", "W"], ["y"])

    @cached_property
    def activation_function(self):
        """``casadi.Function`` u -> g(u)."""
        u = ca.SX.sym("u", self.grid.n_in)
        return ca.Function(f"{self.name}_g", [u], [self.grid.activations(u)], ["u"], ["g"])

    @cached_property
    def step_function(self):
        """``casadi.Function`` (W, u, target, alpha, tol, ramp) -> (W', err): one step of
        (3.6) with the boundary layer and shaped step of :func:`step_size`."""
        u, W = self.symbols()
        t = ca.SX.sym("target", self.n_out)
        alpha, tol, ramp = ca.SX.sym("alpha"), ca.SX.sym("tol"), ca.SX.sym("ramp")
        g = self.grid.activations(u)
        err = t - ca.mtimes(W, g)
        rate = step_size(ca.norm_2(err), alpha, tol, ramp)
        return ca.Function(f"{self.name}_step", [W, u, t, alpha, tol, ramp],
                           [online_update(W, g, err, rate), err],
                           ["W", "u", "target", "alpha", "tol", "ramp"], ["W_next", "err"])

    # -- numeric ----------------------------------------------------------------------
    def _inputs(self, u):
        u = check_finite(f"{self.name} input", u)
        u2 = np.atleast_2d(u)
        if u2.shape[1] != self.grid.n_in:
            raise ValueError(f"{self.name} input must have {self.grid.n_in} columns, "
                             f"got shape {u.shape}")
        self.stats.record(self.grid, u2)
        return u2

    def predict(self, u):
        """Outputs for inputs ``u`` (n_in,) or (N, n_in); out-of-domain inputs are counted
        in :attr:`stats`, never clipped."""
        u2 = self._inputs(u)
        y = np.asarray(self.function.map(len(u2))(u2.T, self.W)).T
        return y[0] if np.ndim(u) == 1 else y

    def activations(self, u):
        """Activation matrix, shape (N, n_nodes), for inputs ``u`` (N, n_in)."""
        u2 = self._inputs(u)
        return np.asarray(self.activation_function.map(len(u2))(u2.T)).T

    def train_pass(self, u, targets, alpha, tol=0.0, ramp=0.0):
        """One online pass of (3.6) over the samples in order, compiled as a CasADi fold.

        Returns the error of each sample before its update, shape (N, n_out). Raises
        ``ValueError`` naming the step size and the error if the weights become
        non-finite.
        """
        u2 = self._inputs(u)
        t2 = check_finite("targets", targets).reshape(len(u2), self.n_out)
        W, errs = self.W, []
        for a in range(0, len(u2), self._CHUNK):
            b = min(a + self._CHUNK, len(u2))
            W_all, e = self._pass_function(b - a)(W, u2[a:b].T, t2[a:b].T, alpha, tol, ramp)
            W, e = np.asarray(W_all)[:, -self.grid.n_nodes:], np.asarray(e).T
            errs.append(e)
            if not np.all(np.isfinite(W)):
                raise ValueError(
                    f"{self.name}: weights became non-finite with step size alpha={alpha} "
                    f"(largest error norm in the chunk {np.nanmax(np.linalg.norm(e, axis=1)):.3g})")
        self.W = W
        return np.concatenate(errs) if errs else np.zeros((0, self.n_out))

    _CHUNK = 2000

    def _pass_function(self, n):
        cache = self.__dict__.setdefault("_passes", {})
        if n not in cache:
            from .codegen import compiled
            step = self.__dict__.get("_compiled_step")
            if step is None:
                step = self.__dict__["_compiled_step"] = compiled(self.step_function)
            cache[n] = step.mapaccum(f"{self.name}_pass{n}", n, ["W"], ["W_next"])
        return cache[n]

    def fit_lstsq(self, u, targets, ridge=0.0):
        """Least-squares weights for samples ``(u, targets)`` (optional ridge term)."""
        G = self.activations(u)
        T = check_finite("targets", targets).reshape(len(G), self.n_out)
        if ridge > 0:
            A = G.T @ G + ridge * np.eye(G.shape[1])
            self.W = np.linalg.solve(A, G.T @ T).T
        else:
            self.W = np.linalg.lstsq(G, T, rcond=None)[0].T
        return self

    # -- persistence ------------------------------------------------------------------
    def save(self, path, **metadata):
        """Save weights, grid and metadata to one ``.npz`` with an atomic rename."""
        from .report import write_atomic
        import io
        buf = io.BytesIO()
        meta = {"name": self.name, "n_out": self.n_out, "grid": self.grid.to_dict(),
                **metadata}
        np.savez(buf, W=self.W, meta=json.dumps(meta))
        write_atomic(Path(path), buf.getvalue())

    @classmethod
    def load(cls, path, grid: Grid | None = None):
        """Load a network saved by :meth:`save`; checks the weights' shape against the
        stored (or given) grid. Returns ``(net, metadata)``."""
        with np.load(path) as data:
            W = data["W"]
            meta = json.loads(str(data["meta"]))
        stored = Grid(**meta["grid"])
        if grid is not None and grid != stored:
            raise ValueError(f"{path}: stored grid {stored} differs from expected {grid}")
        expected = (meta["n_out"], stored.n_nodes)
        if W.shape != expected:
            raise ValueError(f"{path}: weights have shape {W.shape}, grid needs {expected}")
        return cls(stored, meta["n_out"], W, meta["name"]), meta
