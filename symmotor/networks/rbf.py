"""Gaussian radial basis function networks on a regular grid (chapter 3, Appendix B).

``phi(u, W) = W g(u)`` with ``g_i(u) = exp(-||z(u) - c_i||^2 / r)``, (3.3)/(B.1), where
``z`` is the input in normalised coordinates in which neighbouring centres are one unit
apart along each axis (``delta_k = range_k / (n_k - 1)``) and ``r`` is the width ratio
sigma^2/delta (1 in the thesis, section 7.2; reading 7 of the README). Centres sit on the grid points,
domain edges included.

The network is written once as CasADi expressions: :meth:`Grid.activations` builds the
tensor-product activation vector from one 1-D Gaussian vector per input (``kron``), so a
4096-node network costs 24 exponentials and an outer product. Numeric evaluation and
training go through ``casadi.Function`` objects built from those expressions.

Online training, (3.5)-(3.6), is a step Function folded over the samples of a pass.
:class:`CompiledPass` does that for any step ``(weights..., sample..., params...) ->
(weights_next..., per-sample outputs...)``: CasADi's C of the step called once per sample
by one compiled loop (:class:`symmotor.kernel.fold.FoldKernel`), or without a compiler a
``mapaccum`` over fixed-size chunks of samples; the two give the same numbers, bit for
bit, and only the final weights are returned. :meth:`RBFNet.train_pass` is the
supervised case; the distal teacher (3.9) of :mod:`symmotor.networks.kinematics` uses the
same machinery.

Weights are a matrix ``W`` of shape (n_out, n_nodes); in flat state vectors they are
``vec(W)`` in column-major (CasADi) order. Node ``i`` enumerates the grid with the first
input varying slowest.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, reduce

import casadi as ca
import numpy as np

from symmotor.model.params import check_finite, check_positive
from symmotor.util.io import (check_finite_array, error_line, read_checked_npz,
                              write_checked_npz)

__all__ = ["Grid", "RBFNet", "step_size", "online_update", "DomainStats", "CompiledPass",
           "train_pass_with"]


@dataclass(frozen=True)
class Grid:
    """A box domain with a regular grid of Gaussian centres, (3.3) and section 7.2.

    Parameters
    ----------
    lower, upper : tuple of float
        Domain bounds per input; ``lower < upper``.
    nodes : tuple of int
        Centres per input (>= 2), spread evenly from ``lower`` to ``upper`` inclusive.
    width : float
        Width ratio sigma^2/delta in normalised coordinates (1.0, section 7.2;
        reading 7 of the README); > 0.
    """

    lower: tuple
    upper: tuple
    nodes: tuple
    width: float = 1.0

    def __post_init__(self):
        lo, hi = check_finite("lower", self.lower), check_finite("upper", self.upper)
        nodes = np.asarray(self.nodes, dtype=object)
        if lo.ndim != 1 or lo.shape != hi.shape or nodes.shape != lo.shape:
            raise ValueError(f"lower {self.lower!r}, upper {self.upper!r} and nodes "
                             f"{self.nodes!r} must be 1-D sequences of one length")
        bad = np.flatnonzero(hi <= lo)
        if bad.size:
            k = bad[0]
            raise ValueError(f"upper[{k}]={hi[k]} must be > lower[{k}]={lo[k]}")
        for k, n in enumerate(nodes):
            if isinstance(n, bool) or not isinstance(n, (int, float, np.integer,
                                                          np.floating)) \
                    or int(n) != n or n < 2:
                raise ValueError(f"nodes[{k}] must be an integer >= 2, got {n!r}")
        check_positive("width", self.width)
        object.__setattr__(self, "lower", tuple(float(v) for v in lo))
        object.__setattr__(self, "upper", tuple(float(v) for v in hi))
        object.__setattr__(self, "nodes", tuple(int(n) for n in nodes))
        object.__setattr__(self, "width", float(self.width))

    @property
    def n_in(self):
        """Number of inputs."""
        return len(self.nodes)

    @property
    def n_nodes(self):
        """Number of centres, the product of ``nodes``, (3.10)."""
        return int(np.prod(self.nodes))

    @property
    def delta(self):
        """Centre spacing per input, in input units (the delta of section 7.2)."""
        return (np.array(self.upper) - np.array(self.lower)) / (np.array(self.nodes) - 1)

    def centres(self):
        """Centres xi_i of (3.3) in input units, shape (n_nodes, n_in), first input
        slowest."""
        axes = [np.linspace(a, b, n) for a, b, n in zip(self.lower, self.upper, self.nodes)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, self.n_in)

    def normalise(self, u):
        """Input in normalised coordinates ``z = (u - lower) / delta``, centres at the
        integers. Generic: CasADi expression or numpy array.

        Parameters
        ----------
        u : casadi.SX, casadi.MX or array-like
            One input (n_in,) (CasADi) or rows of inputs (N, n_in) (numpy).
        """
        if isinstance(u, (ca.SX, ca.MX, ca.DM)):
            return (u - ca.DM(self.lower)) / ca.DM(self.delta)
        return (np.asarray(u, float) - np.array(self.lower)) / self.delta

    def activations(self, u):
        """Activation vector g(u) of (3.3), (n_nodes, 1), as a CasADi expression of ``u``.

        Separable: ``exp(-||z - c||^2 / r)`` is the product over inputs of 1-D Gaussians,
        combined by ``kron`` (first input slowest, as :meth:`centres`).

        Parameters
        ----------
        u : casadi.SX or casadi.MX
            Input column (n_in, 1).
        """
        g = None
        for k in range(self.n_in):
            z = (u[k] - self.lower[k]) / self.delta[k]
            g1 = ca.exp(-(z - ca.DM(np.arange(self.nodes[k], dtype=float))) ** 2 / self.width)
            g = g1 if g is None else ca.kron(g, g1)
        return g

    def outside(self, u, rtol=1e-9):
        """Boolean mask of the rows of ``u`` that lie outside the box.

        Parameters
        ----------
        u : array-like
            Inputs (N, n_in) or one input (n_in,).
        rtol : float
            Slack as a fraction of each input's range, so that a point on an edge up to
            rounding (a target on the boundary of D_id) counts as inside.
        """
        lo, hi = self._box(rtol)
        u = np.atleast_2d(u)
        if len(u) and all((u.min(axis=0) >= lo).tolist()) and all(
                (u.max(axis=0) <= hi).tolist()):  # the usual case: every column inside
            return np.zeros(len(u), dtype=bool)
        bad = (u < lo) | (u > hi)
        return reduce(np.logical_or, bad.T)  # faster than any(axis=1) over short rows

    def _box(self, rtol):
        """``(lower - slack, upper + slack)`` as arrays, kept per ``rtol``."""
        boxes = self.__dict__.setdefault("_boxes", {})  # a cache, not a field
        if rtol not in boxes:
            lo, hi = np.array(self.lower), np.array(self.upper)
            boxes[rtol] = (lo - rtol * (hi - lo), hi + rtol * (hi - lo))
        return boxes[rtol]

    def to_dict(self):
        """JSON-safe description (the constructor's keywords)."""
        return {"lower": list(self.lower), "upper": list(self.upper),
                "nodes": list(self.nodes), "width": self.width}


def step_size(err_norm, alpha, tol=0.0, ramp=0.0):
    """Learning rate with a boundary layer and the shaped step (reading 6 of the README, Fig. 7-16 C).

    Zero while ``err_norm < tol``; rising as a smoothstep ``alpha s^2 (3 - 2 s)``,
    ``s = (err_norm - tol) / ramp``, over ``[tol, tol + ramp]`` to ``alpha``; ``alpha``
    beyond. ``ramp = 0`` is the plain boundary layer of section 5.2. CasADi expression,
    generic over SX/MX/DM (a DM for numeric arguments).

    Parameters
    ----------
    err_norm : casadi expression or float
        Norm of the training error.
    alpha : casadi expression or float
        Step size of (3.6) outside the boundary layer.
    tol : casadi expression or float
        Boundary-layer thickness (tolerance): no update below it.
    ramp : casadi expression or float
        Thickness alpha_delta of the shaped step above ``tol``; 0 for a hard step.
    """
    hard = ca.if_else(err_norm < tol, 0, alpha)
    if isinstance(ramp, (int, float)) and ramp == 0:
        return hard
    s = ca.fmin(ca.fmax((err_norm - tol) / ca.fmax(ramp, 1e-300), 0), 1)
    return ca.if_else(ramp > 0, alpha * s * s * (3 - 2 * s), hard)


def online_update(W, g, err, rate):
    """One gradient step of (3.5)-(3.6)/(B.4), ``W + rate * err g^T``, for
    E = 1/2 ||err||^2 with ``err = target - W g``.

    Parameters
    ----------
    W : casadi expression
        Weights (n_out, n_nodes).
    g : casadi expression
        Activation vector (n_nodes, 1).
    err : casadi expression
        Error ``target - W g`` (n_out, 1).
    rate : casadi expression or float
        Step size, e.g. from :func:`step_size`.
    """
    return W + rate * ca.mtimes(err, g.T)


@dataclass
class DomainStats:
    """Count of numeric evaluations and of inputs found outside the domain.

    Out-of-domain inputs are evaluated as they are (never clipped) and counted here.

    Parameters
    ----------
    evaluated : int
        Inputs seen.
    outside : int
        Inputs outside the grid's box.
    worst : list
        The first few outside inputs (at most 5).
    """

    evaluated: int = 0
    outside: int = 0
    worst: list = field(default_factory=list)

    def record(self, grid, u, mask=None):
        """Add the rows of ``u`` to the counts; keep the first few outside points.

        Parameters
        ----------
        grid : Grid
            Domain to test against.
        u : array-like
            Inputs (N, n_in).
        mask : array of bool, optional
            ``grid.outside(u)``, when the caller has it already (nets that share a grid
            and an input).
        """
        mask = grid.outside(u) if mask is None else mask
        n_out = int(np.count_nonzero(mask))
        self.evaluated += len(mask)
        self.outside += n_out
        if n_out and len(self.worst) < 5:
            self.worst.extend(np.atleast_2d(u)[mask][: 5 - len(self.worst)].tolist())

    @property
    def fraction_outside(self):
        """Fraction of the inputs seen that fell outside the domain (0 before any)."""
        return self.outside / max(self.evaluated, 1)

    def to_dict(self):
        """JSON-safe summary; :meth:`from_dict` reads it back."""
        return {"evaluated": self.evaluated, "outside": self.outside,
                "fraction_outside": self.fraction_outside,
                "examples": [list(map(float, row)) for row in self.worst]}

    @classmethod
    def from_dict(cls, d):
        """The counts of a :meth:`to_dict` summary (checkpoints store them, so that a
        resumed run counts as an uninterrupted one); ``ValueError`` if inconsistent."""
        try:
            evaluated, outside = d["evaluated"], d["outside"]
            worst = [[float(v) for v in row] for row in d["examples"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"domain statistics {d!r:.80} are incomplete: "
                             f"{type(exc).__name__}: {exc}") from exc
        for name, v in (("evaluated", evaluated), ("outside", outside)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"domain statistics: {name} must be an integer >= 0, "
                                 f"got {v!r}")
        if outside > evaluated or len(worst) > min(outside, 5):
            raise ValueError(f"domain statistics: outside={outside}, {len(worst)} examples "
                             f"do not fit evaluated={evaluated}")
        return cls(evaluated, outside, worst)


def _default_chunk(state_numel):
    # Largest power of two <= 1024 whose accumulated weight history stays <= 2M doubles.
    return int(2 ** max(3, min(10, math.floor(math.log2(max(2e6 / max(state_numel, 1), 1))))))


class CompiledPass:
    """One online pass: a step Function folded over samples in order.

    The step has signature ``(state_0..state_{k-1}, sample_0.., param_0..) ->
    (state_next_0..state_next_{k-1}, out_0..)``; the first ``n_state`` inputs and outputs
    are the accumulated weights, the sample inputs are column vectors (one per sample),
    the params are the same for every sample (step sizes, frozen weights). With a C
    compiler the whole pass is one call of a :class:`symmotor.kernel.fold.FoldKernel`
    (the step's generated C in a loop), the weights checked for non-finite numbers every
    ``chunk`` samples. Without one it runs in chunks of ``chunk`` samples, each an
    interpreted masked ``mapaccum`` whose last chunk is padded with inactive copies of
    its final sample. Both give the same numbers, bit for bit; compilation is cached.

    Parameters
    ----------
    step : casadi.Function
        The per-sample update (SX or MX; code-generatable), e.g. (3.6) or (3.9).
    n_state : int
        Number of accumulated inputs/outputs (leading).
    n_sample : int, optional
        Number of per-sample inputs after the state; the rest are params. Default: all
        remaining inputs are per-sample.
    chunk : int, optional
        Samples between checks of the weights (and per ``mapaccum`` call without a
        compiler); default a power of two <= 1024 chosen so that the weight history of
        a chunk stays below 2e6 numbers.
    name : str, optional
        Name of the generated Function and used in messages (default ``step.name()``).
    """

    def __init__(self, step: ca.Function, n_state=1, n_sample=None, chunk=None, name=None):
        self.step, self.n_state = step, int(n_state)
        rest = step.n_in() - self.n_state
        self.n_sample = rest if n_sample is None else int(n_sample)
        if not (1 <= self.n_state <= step.n_out() and 0 <= self.n_sample <= rest):
            raise ValueError(f"{step.name()}: n_state={n_state}, n_sample={n_sample} do not "
                             f"fit {step.n_in()} inputs and {step.n_out()} outputs")
        for i in range(self.n_state):
            if step.size_in(i) != step.size_out(i):
                raise ValueError(f"{step.name()}: state input {i} has shape "
                                 f"{step.size_in(i)} but output {i} {step.size_out(i)}")
        self.name = name or step.name()
        numel = sum(step.numel_in(i) for i in range(self.n_state))
        self.chunk = int(chunk) if chunk is not None else _default_chunk(numel)
        if self.chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk!r}")

    @cached_property
    def function(self):
        """The chunk Function ``(state.., samples (stacked), params.., active) ->
        (state_end.., outs (stacked))``, compiled (or interpreted without a compiler)."""
        from symmotor.kernel.build import compiled
        f, ns, nx, n = self.step, self.n_state, self.n_sample, self.chunk
        sx = f.is_a("SXFunction")
        ins = f.sx_in() if sx else f.mx_in()
        active = (ca.SX if sx else ca.MX).sym("active")
        outs = f(*ins)
        # An inactive (padding) sample leaves the state unchanged.
        masked = ca.Function(f"{self.name}_masked", [*ins, active],
                             [*(ca.if_else(active > 0, outs[i], ins[i]) for i in range(ns)),
                              *outs[ns:]])
        acc = masked.mapaccum(f"{self.name}_acc", n, ns)
        S = [ca.MX.sym(f"s{i}", f.size_in(i)) for i in range(ns)]
        X = [ca.MX.sym(f"x{j}", f.size1_in(ns + j), f.size2_in(ns + j) * n)
             for j in range(nx)]
        P = [ca.MX.sym(f"p{j}", f.size_in(ns + nx + j)) for j in range(f.n_in() - ns - nx)]
        A = ca.MX.sym("active", 1, n)
        res = acc(*S, *X, *[ca.repmat(p, 1, n) for p in P], A)
        last = [res[i][:, -f.size2_in(i):] for i in range(ns)]
        chunk_f = ca.Function(f"{self.name}_pass{n}", [*S, *X, *P, A], [*last, *res[ns:]])
        return compiled(chunk_f)

    @cached_property
    def fold(self):
        """The :class:`symmotor.kernel.fold.FoldKernel` of the step (one C loop over
        the samples, the same arithmetic as the chunked fold), or ``None`` without a C
        compiler; the chunks of :attr:`function` are used then."""
        from symmotor.kernel.build import jit_available
        from symmotor.kernel.fold import FoldKernel
        return FoldKernel(self.step, self.n_state, self.n_sample) if jit_available() else None

    def _diverged(self, a, b, chunk_outs, rates):
        largest = max((np.nanmax(np.abs(y)) for y in chunk_outs if y.size),
                      default=float("nan"))
        what = ", ".join(f"{k}={v}" for k, v in (rates or {}).items()) or "(none)"
        raise ValueError(
            f"{self.name}: weights became non-finite with step size {what} in "
            f"samples {a}..{b - 1} (largest |output| in the chunk {largest:.3g})")

    def __call__(self, state, samples, params=(), rates=None):
        """Run the pass.

        Parameters
        ----------
        state : sequence of array-like
            Initial accumulated weights, one array per state input.
        samples : sequence of array-like
            Per-sample inputs, each (N, numel) with one row per sample (row ``k`` is
            reshaped column-major into the step's input ``k``).
        params : sequence of array-like
            Inputs shared by all samples.
        rates : dict, optional
            Step sizes named in the error message if the weights become non-finite.

        Returns
        -------
        state : list of ndarray
            Weights after the last sample.
        outs : list of ndarray
            Each further step output per sample, (N, numel), in order.

        Raises
        ------
        ValueError
            If the weights become non-finite (naming ``rates`` and the chunk); the
            caller's weights are left as they were.
        """
        f, ns, nx = self.step, self.n_state, self.n_sample
        if len(state) != ns or len(samples) != nx or len(params) != f.n_in() - ns - nx:
            raise ValueError(f"{self.name}: expected {ns} state, {nx} sample and "
                             f"{f.n_in() - ns - nx} param arrays, got {len(state)}, "
                             f"{len(samples)}, {len(params)}")
        S = [np.asarray(s, float).reshape(f.size_in(i)) for i, s in enumerate(state)]
        X = []
        for j, x in enumerate(samples):
            x = np.asarray(x, float)
            x = x.reshape(len(x), -1) if x.ndim != 1 or f.numel_in(ns + j) != 1 \
                else x.reshape(-1, 1)
            if x.shape[1] != f.numel_in(ns + j):
                raise ValueError(f"{self.name}: samples[{j}] must have "
                                 f"{f.numel_in(ns + j)} columns, got shape {x.shape}")
            X.append(x)
        N = len(X[0]) if X else 0
        if any(len(x) != N for x in X):
            raise ValueError(f"{self.name}: samples have different lengths "
                             f"{[len(x) for x in X]}")
        P = []
        for j, p in enumerate(params):
            p = np.asarray(p, float)
            if p.size != f.numel_in(ns + nx + j):
                raise ValueError(f"{self.name}: params[{j}] must have shape "
                                 f"{f.size_in(ns + nx + j)}, got {p.shape}")
            P.append(p.reshape(f.size_in(ns + nx + j), order="F"))
        fold = self.fold
        if fold is not None:
            new, outs, bad = fold(S, X, P, check_every=self.chunk)
            if bad is None:  # column-major, as the chunks' concatenation (same reductions)
                return new, [np.asfortranarray(y) for y in outs]
            a, b = bad * self.chunk, min((bad + 1) * self.chunk, N)
            self._diverged(a, b, [y[a:b] for y in outs], rates)
        outs = [[] for _ in range(f.n_out() - ns)]
        n = self.chunk
        for a in range(0, N, n):
            b = min(a + n, N)
            pad = n - (b - a)
            cols = []
            for j, x in enumerate(X):
                blk = x[a:b]
                if pad:
                    blk = np.vstack([blk, np.repeat(blk[-1:], pad, axis=0)])
                r, c = f.size_in(ns + j)
                # sample k -> columns k*c .. k*c+c-1 of an (r, c*n) block
                cols.append(blk.reshape(n, c, r).transpose(2, 0, 1).reshape(r, n * c))
            active = np.r_[np.ones(b - a), np.zeros(pad)][None, :]
            res = self.function(*S, *cols, *P, active)
            res = res if isinstance(res, (list, tuple)) else [res]
            new = [np.asarray(res[i], float) for i in range(ns)]
            chunk_outs = []
            for j in range(f.n_out() - ns):
                r, c = f.size_out(ns + j)
                y = np.asarray(res[ns + j], float).reshape(r, n, c).transpose(1, 2, 0)
                chunk_outs.append(y.reshape(n, r * c)[: b - a])
            if not all(np.all(np.isfinite(w)) for w in new):
                self._diverged(a, b, chunk_outs, rates)
            S = new
            for j, y in enumerate(chunk_outs):
                outs[j].append(y)
        outs = [np.concatenate(o) if o else
                np.zeros((0, f.numel_out(ns + j))) for j, o in enumerate(outs)]
        return S, outs


_PASSES = {}


def train_pass_with(step, state, samples, params=(), n_state=1, rates=None, chunk=None):
    """Fold any compiled step over the samples of one online pass (see
    :class:`CompiledPass`); the :class:`CompiledPass` is cached per step Function.

    Parameters
    ----------
    step : casadi.Function
        ``(state.., sample.., param..) -> (state_next.., outs..)``.
    state : sequence of array-like
        Initial weights.
    samples : sequence of array-like
        Per-sample inputs, (N, numel) each.
    params : sequence of array-like
        Inputs shared by every sample.
    n_state : int
        Number of leading accumulated inputs/outputs.
    rates : dict, optional
        Step sizes to name if the weights become non-finite.
    chunk : int, optional
        Samples per compiled call (see :class:`CompiledPass`).

    Returns
    -------
    state : list of ndarray
    outs : list of ndarray
    """
    key = (id(step), n_state, len(samples), chunk)
    hit = _PASSES.get(key)
    if hit is None or hit[0] is not step:
        hit = _PASSES[key] = (step, CompiledPass(step, n_state, len(samples), chunk))
    return hit[1](state, samples, params, rates)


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
        if isinstance(n_out, bool) or int(n_out) != n_out or n_out < 1:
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
        """Network output ``W g(u)`` as a CasADi expression, (3.3).

        Parameters
        ----------
        u : casadi.SX or casadi.MX
            Input (n_in, 1).
        W : casadi.SX, casadi.MX or array-like
            Weights (n_out, n_nodes).
        """
        return ca.mtimes(W, self.grid.activations(u))

    def symbols(self, kind=ca.SX):
        """Fresh symbols ``(u, W)`` of the right sizes.

        Parameters
        ----------
        kind : type
            ``casadi.SX`` or ``casadi.MX``.
        """
        return kind.sym("u", self.grid.n_in), kind.sym("W", self.n_out, self.grid.n_nodes)

    @cached_property
    def function(self):
        """``casadi.Function`` (u, W) -> y of (3.3)."""
        u, W = self.symbols()
        return ca.Function(f"{self.name}_eval", [u, W], [self.output(u, W)],
                           ["u", "W"], ["y"])

    @cached_property
    def activation_function(self):
        """``casadi.Function`` u -> g(u) of (3.3)."""
        u = ca.SX.sym("u", self.grid.n_in)
        return ca.Function(f"{self.name}_g", [u], [self.grid.activations(u)], ["u"], ["g"])

    @cached_property
    def step_function(self):
        """``casadi.Function`` (W, u, target, alpha, tol, ramp) -> (W', err): one step of
        (3.5)-(3.6) with the boundary layer and shaped step of :func:`step_size`;
        ``err`` is the error before the update."""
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
    def _inputs(self, u, record=True):
        u = check_finite(f"{self.name} input", u)
        u2 = np.atleast_2d(u)
        if u2.ndim != 2 or u2.shape[1] != self.grid.n_in:
            raise ValueError(f"{self.name} input must have {self.grid.n_in} columns, "
                             f"got shape {u.shape}")
        if record:
            self.stats.record(self.grid, u2)
        return u2

    def _mapped(self, f, n, reduce_in=()):
        cache = self.__dict__.setdefault("_maps", {})
        key = (f.name(), n)
        if key not in cache:
            if len(cache) > 16:
                cache.clear()
            cache[key] = f.map(f"{f.name()}_map{n}", "serial", n, list(reduce_in), [])
        return cache[key]

    def _targets(self, targets, n, single=False):
        """``targets`` checked finite, of shape (n, n_out) (also (n_out,) for one input
        ``single``, (n,) for one output), as (n, n_out); otherwise a ValueError."""
        t = check_finite("targets", targets)
        ok = t.shape == (n, self.n_out) or (single and t.shape == (self.n_out,)) \
            or (self.n_out == 1 and t.shape == (n,))
        if not ok:
            raise ValueError(f"targets must have shape ({n}, {self.n_out}), got {t.shape}")
        return t.reshape(n, self.n_out)

    def predict(self, u, record=True):
        """Outputs ``W g(u)`` for inputs ``u``; out-of-domain inputs are counted in
        :attr:`stats` (unless ``record`` is False), never clipped.

        Parameters
        ----------
        u : array-like
            One input (n_in,) or rows of inputs (N, n_in).
        record : bool
            Count the inputs in :attr:`stats` (False for an analysis that only reads the
            net).

        Returns
        -------
        ndarray
            (n_out,) or (N, n_out).
        """
        u2 = self._inputs(u, record)
        if not len(u2):
            return np.zeros((0, self.n_out))
        y = np.asarray(self._mapped(self.function, len(u2), [1])(u2.T, self.W)).T
        return y[0] if np.ndim(u) == 1 else y

    def activations(self, u):
        """Activation matrix, shape (N, n_nodes), for inputs ``u``, (3.3).

        Parameters
        ----------
        u : array-like
            Rows of inputs (N, n_in) or one input (n_in,).
        """
        u2 = self._inputs(u)
        if not len(u2):
            return np.zeros((0, self.grid.n_nodes))
        return np.asarray(self._mapped(self.activation_function, len(u2))(u2.T)).T

    def train_pass(self, u, targets, alpha, tol=0.0, ramp=0.0):
        """One online pass of (3.5)-(3.6) over the samples in order, compiled as a CasADi
        fold (:class:`CompiledPass`).

        Parameters
        ----------
        u : array-like
            Inputs (N, n_in), presented in this order.
        targets : array-like
            Desired outputs (N, n_out).
        alpha : float
            Step size of (3.6).
        tol : float
            Boundary layer: no update while the error norm is below ``tol``.
        ramp : float
            Shaped-step thickness above ``tol`` (:func:`step_size`).

        Returns
        -------
        ndarray
            The error of each sample before its update, shape (N, n_out).

        Raises
        ------
        ValueError
            Naming the value if a step size is negative or not finite, or the targets
            have another shape than (N, n_out); naming the step size if the weights
            become non-finite (weights unchanged).
        """
        rates = {}
        for name, v in (("alpha", alpha), ("tol", tol), ("ramp", ramp)):
            try:
                f = float(v) if np.ndim(v) == 0 else math.nan
            except (TypeError, ValueError):
                f = math.nan
            if not math.isfinite(f) or f < 0:
                raise ValueError(f"{self.name}.train_pass: {name}={v!r} must be a "
                                 f"finite number >= 0")
            rates[name] = float(f)
        u2 = self._inputs(u, record=False)
        t2 = self._targets(targets, len(u2), single=np.ndim(u) == 1)
        self.stats.record(self.grid, u2)
        if not len(u2):
            return np.zeros((0, self.n_out))
        run = self.__dict__.get("_pass")
        if run is None:
            run = self.__dict__["_pass"] = CompiledPass(self.step_function, 1, 2)
        (W,), (errs,) = run([self.W], [u2, t2], list(rates.values()), rates)
        self.W = W
        return errs

    def fit_lstsq(self, u, targets, ridge=0.0):
        """Least-squares weights for samples ``(u, targets)`` (section 3.2, last
        paragraph), optionally with a ridge term.

        Parameters
        ----------
        u : array-like
            Inputs (N, n_in).
        targets : array-like
            Desired outputs (N, n_out).
        ridge : float
            Tikhonov term added to ``G^T G`` (0: plain least squares).

        Returns
        -------
        RBFNet
            ``self``, with the fitted weights.
        """
        u2 = self._inputs(u, record=False)
        T = self._targets(targets, len(u2), single=np.ndim(u) == 1)
        if not len(u2):
            raise ValueError(f"{self.name}.fit_lstsq needs at least one sample, got none")
        G = self.activations(u2)
        if ridge > 0:
            A = G.T @ G + ridge * np.eye(G.shape[1])
            self.W = np.linalg.solve(A, G.T @ T).T
        else:
            self.W = np.linalg.lstsq(G, T, rcond=None)[0].T
        return self

    # -- persistence ------------------------------------------------------------------
    def save(self, path, **metadata):
        """Save weights, grid and metadata to one ``.npz`` with an atomic rename; the
        metadata carries a sha256 of the contents (:func:`write_checked_npz`).

        Parameters
        ----------
        path : str or Path
            Target file.
        **metadata
            JSON-serialisable extras (numpy scalars and arrays are converted), returned
            by :meth:`load`.
        """
        meta = {"name": self.name, "n_out": self.n_out, "grid": self.grid.to_dict(),
                **metadata}
        write_checked_npz(path, {"W": self.W}, meta)

    @classmethod
    def load(cls, path, grid: Grid | None = None, n_out=None):
        """Load a network saved by :meth:`save`, checked: readable without unpickling,
        checksum, metadata, finite weights of the grid's shape.

        Parameters
        ----------
        path : str or Path
            File written by :meth:`save`.
        grid : Grid, optional
            Expected grid; a different stored grid raises ``ValueError``.
        n_out : int, optional
            Expected number of outputs; a different one raises ``ValueError``.

        Returns
        -------
        net : RBFNet
        metadata : dict

        Raises
        ------
        ValueError
            One line starting with the path, for a missing, damaged or altered file or
            one that does not match ``grid`` / ``n_out``.
        """
        arrays, meta = read_checked_npz(path, "model")
        try:
            W = arrays["W"]
            stored = Grid(**meta["grid"])
            stored_out, name = meta["n_out"], meta["name"]
            if isinstance(stored_out, bool) or not isinstance(stored_out, int):
                raise ValueError(f"n_out is {stored_out!r}")
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: incomplete model file ({error_line(exc)})") from None
        if grid is not None and grid != stored:
            raise ValueError(f"{path}: stored grid {stored} differs from expected {grid}")
        if n_out is not None and n_out != stored_out:
            raise ValueError(f"{path}: stored net has n_out={stored_out}, "
                             f"expected {n_out}")
        expected = (stored_out, stored.n_nodes)
        if W.shape != expected:
            raise ValueError(f"{path}: weights have shape {W.shape}, grid needs {expected}")
        W = check_finite_array(path, "W", W)
        return cls(stored, stored_out, W, str(name)), meta
