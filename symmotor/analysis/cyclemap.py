"""Cycle maps of the full controller: the slow state over one cycle of the 8 centre-out
reaches, its Jacobian, leading multipliers and periodic cycles (chapter 8 "while the arm
is active", section 9.2).

The thesis's argument is about an active arm. Two maps are built from the controller's own
compiled 5 ms move:

:class:`CycleMap`
    The map of the slow state ``y = [w, v, lambda, sigma^2, z]`` over one cycle of the 8
    centre-out reaches (each from rest at the centre, learning on). Its Jacobian is
    applied matrix-free by forward-mode AD through the move (compiled forward
    sensitivities) or by central differences, so Arnoldi
    (:func:`symmotor.analysis.stability.arnoldi`, seeded) gives the leading eigenvalues of
    the averaged dynamics ``log(mu) / T`` (first-order averaging over the cycle) and the
    Floquet multipliers of the periodic reaching cycle (the arm is reset at the start of
    each reach, so its own four multipliers are 0).
:func:`lambda_cycle_map`
    With the weights frozen and sigma^2 held, the responsibilities at the start of a
    cycle to those at its end, ``lam -> P(lam)``, by running the controller's reaches
    (2 modules). A fixed point of ``P`` is a periodic regime of the gating; its multiplier
    ``dP/dlam`` (taken in log-odds coordinates, which are smooth up to the simplex's
    edges; by AD, :func:`lambda_cycle_multiplier`) is the Floquet multiplier of the
    lambda direction: inside the unit circle means the regime is stable
    (:func:`lambda_fixed_point`). It is the regime of the frozen models; with learning
    on (``learn=True``) the responsible module also learns within each reach, and the
    regime can differ (a module whose forward model tracks the acceleration while it
    learns keeps a context that its frozen model loses).

Usage
-----
1. Take the controller into the smooth continuous form (boundary layers off: with them on
   the map is not differentiable; :func:`symmotor.analysis.atrest.continuous_form`) and
   build the map for a context (field values), learning and gating on or off::

       from symmotor.analysis import atrest, cyclemap
       cmap = cyclemap.CycleMap(atrest.continuous_form(ctrl), field={"b_c": 0.0})
       y = cmap.with_state(cmap.pack(), lam=[0.5, 0.5])

2. Iterate it (the slow dynamics, cycle by cycle)::

       y_end, history = cyclemap.iterate_cycles(cmap, y, 10)

3. Its leading multipliers at a slow state (Arnoldi on monodromy-vector products, start
   vector from ``seed``; convergence and residuals are reported) and the exact
   (lambda, sigma^2) block::

       sp = cyclemap.cycle_spectrum(cmap, y, k=4)
       sp.multipliers, sp.arnoldi_converged, sp.gating_block["multipliers"]

4. With the weights frozen, the periodic cycle of the gating and its Floquet
   multipliers::

       frozen = cyclemap.CycleMap(atrest.continuous_form(ctrl), learn=False)
       pc = cyclemap.periodic_cycle(frozen, y)

5. Or, for two modules and the plain controller, the lambda map and its fixed point;
   with learning frozen (the default) the multiplier is taken by forward-mode AD
   through the controller's step (:class:`GatingTangent`: no boundary layer acts, the
   map is smooth), cross-checked by a step study of central differences
   (:func:`step_study`) and the iteration's contraction; with ``learn=True`` (the
   regime of training, where the boundary layers make the map piecewise smooth) by the
   step study alone, ``reliable`` False where its steps disagree::

       fp = cyclemap.lambda_fixed_point(ctrl, field={"b_c": 40.0}, cue=1.0)
       fp["multiplier"], fp["reliable"], fp["differences"], fp["contraction"]
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse.linalg as spla

from symmotor.analysis import stability as st
# Re-exported (not in __all__) for symmotor/reproduce/sections/gating.py, whose
from symmotor.control.controller import Controller
from symmotor.control.coupled import StateLayout
from symmotor.control.protocol import reach_pairs
from symmotor.model.arm import Arm
from symmotor.model.params import TargetParams, check_finite
from symmotor.model.trajectory import targets as centre_out_targets
from symmotor.kernel.build import compiled, jit_available
from symmotor.util.parallel import thread_map

__all__ = ["CycleMap", "iterate_cycles", "CycleSpectrum", "cycle_spectrum",
           "PeriodicCycle", "periodic_cycle", "lambda_cycle_map", "lambda_fixed_point",
           "GatingTangent", "lambda_cycle_multiplier", "step_study"]


# --------------------------------------------------------------------------- the slow state

class CycleMap:
    """The slow state over one cycle of centre-out reaches, ``y -> Phi(y)``, and its
    Jacobian-vector products (section 6.2; chapter 8 "while the arm is active").

    ``y = [vec W_1..W_N, vec V_1..V_N, lambda, sigma^2, z]`` (the coupled layout without
    the arm). Each reach starts from rest at ``start`` (the thesis's protocol: the arm
    state is reset, so it carries no memory from reach to reach and its own multipliers
    are 0) and runs the controller's compiled 5 ms steps with learning on: the discrete
    updates of (5.4)-(5.10), (7.7), whose continuous limit is (8.1)-(8.9).

    Parameters
    ----------
    ctrl : Controller
        Supplies the move Function (e.g. :func:`continuous_form` of a trained one).
    field : dict, optional
        Field parameter values of the context (the defaults, no field, for context one).
    goals : array-like, optional
        Targets in cycle order (the 8 centre-out targets, 1..8, by default).
    start : array-like, optional
        Start of every reach (the target centre by default).
    learn : bool
        Weight learning on.
    gate : bool
        Responsibility and variance dynamics on.
    jit : bool
        Run the reaches in the controller's in-place kernel (``move_function(jit=
        ctrl.kernel_jit())``: the fast kernel, or with ``SYMMOTOR_KERNEL=reference`` the
        one bit-identical to the interpreted step) and compile their forward sensitivity
        (cached by :func:`symmotor.kernel.build.compiled`); otherwise both interpreted.
    log : callable, optional
        ``log(message)``: called at most every 10 s during long runs of products with
        the count so far (progress; e.g. ``Context.log``).
    """

    def __init__(self, ctrl: Controller, field=None, goals=None, start=None, learn=True,
                 gate=True, jit=True, log=None):
        tp = TargetParams()
        self.ctrl = ctrl
        self.goals = centre_out_targets(tp) if goals is None else \
            np.atleast_2d(check_finite("goals", goals))
        self.start = np.asarray(tp.center if start is None else check_finite("start", start),
                                float)
        arm = Arm(ctrl.arm_params)
        arm.check_reach(np.vstack([self.start, self.goals]))
        self.s0 = np.r_[arm.ik(self.start), 0.0, 0.0]
        self.layout = StateLayout.of(ctrl)
        self.blocks = {k: slice(s.start - 4, s.stop - 4)
                       for k, s in self.layout.blocks.items() if k != "arm"}
        self.dim = self.layout.size - 4
        self.period = len(self.goals) * ctrl.move.sim_time
        self.Wk = ctrl.ik.W if ctrl.ik is not None else np.zeros((0, 0))
        self.hyper = ctrl.hyper(field, learn=learn, gate=gate)
        self.field = dict(field or {})
        self._jit = bool(jit)
        self._kernel = (ctrl.move_function(jit=ctrl.kernel_jit()) if jit and jit_available()
                        else None)
        self.move = self._functions("move") if self._kernel is None else self._kernel_reach
        self._tangent = None
        self.products = 0
        self.log, self._logged = log, time.time()

    def _symbolic_move(self):
        mv = self.ctrl.move_function(jit=False)
        ns = mv.n_in() - 3  # state inputs: s, W.., V.., lam, sig2, z
        y = ca.MX.sym("y", self.dim)
        tgt = ca.MX.sym("target", 4)
        Wk = ca.MX.sym("Wk", mv.sparsity_in(ns + 1))
        hy = ca.MX.sym("hyper", mv.sparsity_in(ns + 2))
        parts, k = [], 0
        for i in range(1, ns):
            n = mv.numel_in(i)
            parts.append(ca.reshape(y[k:k + n], mv.size1_in(i), mv.size2_in(i)))
            k += n
        if k != self.dim:
            raise ValueError(f"move state has {k} slow numbers, layout {self.dim}")
        out = mv(ca.DM(self.s0), *parts, tgt, Wk, hy)
        yn = ca.vertcat(*[ca.vec(o) for o in out[1:ns]])
        return y, tgt, Wk, hy, yn

    def _functions(self, which):
        y, tgt, Wk, hy, yn = self._symbolic_move()
        if which == "move":
            f = ca.Function("cycle_move", [y, tgt, Wk, hy], [yn])
        else:
            dy = ca.MX.sym("dy", self.dim)
            f = ca.Function("cycle_move_jvp", [y, tgt, Wk, hy, dy],
                            [yn, ca.jtimes(yn, y, dy)])
        return compiled(f) if self._jit else f

    def _both(self, a, b):
        """``(Phi(a), Phi(b))``; the kernel releases the interpreter lock, so with it the
        two cycles run side by side (:func:`symmotor.util.parallel.thread_map`)."""
        if self._kernel is None:
            return self(a), self(b)
        return tuple(thread_map(self, (a, b)))

    def _kernel_reach(self, y, target, Wk, hyper):
        """One reach of the slow state through the controller's in-place kernel (in the
        reference mode the same numbers as the compiled ``cycle_move``, bit for bit)."""
        mv, parts, k = self._kernel.step, [], 0
        for i in range(1, 4 + 2 * self.ctrl.n):
            n = mv.numel_in(i)
            parts.append(np.reshape(y[k:k + n], mv.size_in(i), order="F"))
            k += n
        out = self._kernel(self.s0, *parts, target, Wk, hyper)
        return np.concatenate([np.ravel(o, order="F") for o in out[1:-1]])

    @property
    def tangent(self):
        """Per-reach forward sensitivity ``(y, target, Wk, hyper, dy) -> (y', dy')``
        (built and compiled on first use)."""
        if self._tangent is None:
            self._tangent = self._functions("tangent")
        return self._tangent

    def function(self):
        """The whole cycle as one (interpreted) CasADi Function ``(y, Wk, hyper) -> y'``
        for AD (e.g. :func:`symmotor.analysis.stability.floquet_multipliers` at small sizes)."""
        y, tgt, Wk, hy, yn = self._symbolic_move()
        M = ca.Function("cycle_move", [y, tgt, Wk, hy], [yn])
        Y = ca.MX.sym("y", self.dim)
        cur = Y
        for g in self.goals:
            cur = M(cur, ca.DM(np.r_[self.start, g]), Wk, hy)
        return ca.Function("cycle", [Y, Wk, hy], [cur], ["y", "Wk", "hyper"], ["y_next"])

    def pack(self, ctrl=None):
        """Slow state of ``ctrl`` (default: the map's controller).

        Parameters
        ----------
        ctrl : Controller, optional
            Controller whose weights, lambda, sigma^2 and z are packed.
        """
        return self.layout.pack(ctrl or self.ctrl, np.zeros(4))[4:]

    def with_state(self, y, lam=None, sig2=None):
        """A copy of ``y`` with lambda and/or sigma^2 replaced.

        Parameters
        ----------
        y : array-like
            Slow state.
        lam, sig2 : array-like, optional
            New responsibilities / variances.
        """
        y = check_finite("y", y).astype(float).copy()
        if lam is not None:
            y[self.blocks["lambda"]] = check_finite("lam", lam)
        if sig2 is not None:
            y[self.blocks["sigma2"]] = check_finite("sig2", sig2)
        return y

    def trajectory(self, y):
        """Slow states before each reach and after the last, ``[y_0, ..., y_8]``.

        Parameters
        ----------
        y : array-like
            Slow state at the start of the cycle.
        """
        ys = [check_finite("y", y).astype(float)]
        for g in self.goals:
            ys.append(np.asarray(self.move(ys[-1], np.r_[self.start, g], self.Wk,
                                           self.hyper), float).ravel())
        if not np.all(np.isfinite(ys[-1])):
            raise FloatingPointError("the cycle diverged (non-finite slow state)")
        return ys

    def __call__(self, y):
        """``Phi(y)``: the slow state after one cycle.

        Parameters
        ----------
        y : array-like
            Slow state.
        """
        return self.trajectory(y)[-1]

    def jacobian_operator(self, y, shift=0.0, scale=1.0, method="ad", h=1e-6):
        """``scale (DPhi(y) - shift I)`` as a LinearOperator (monodromy-vector products).

        ``method="ad"``: one forward-mode sweep through the compiled reaches per product
        (exact; the nominal reaches are computed once). ``method="fd"``: a central
        difference ``(Phi(y + h v) - Phi(y - h v)) / (2 h)`` along the unit vector ``v``
        (two cycles with the compiled reaches, several times cheaper than the forward
        sweep at thesis size; cross-checked against ``"ad"`` in the tests).

        Parameters
        ----------
        y : array-like
            Base point.
        shift : float
            Subtracted multiple of the identity (1 gives the averaged map's ``DPhi - I``).
        scale : float
            Factor (``1 / period`` gives the averaged Jacobian ``(DPhi - I) / T``).
        method : {"ad", "fd"}
            How products are computed.
        h : float
            Finite-difference step along a unit vector, relative to ``max(1, |y|)``.
        """
        if method not in ("ad", "fd"):
            raise ValueError(f"method must be 'ad' or 'fd', got {method!r}")
        y = check_finite("y", y).astype(float)
        ys = self.trajectory(y) if method == "ad" else None
        step = float(h) * max(1.0, float(np.linalg.norm(y)))

        def fwd(d):
            if method == "fd":
                nd = float(np.linalg.norm(d))
                if nd == 0:
                    return np.zeros_like(d)
                v = d / nd
                plus, minus = self._both(y + step * v, y - step * v)
                return nd * (plus - minus) / (2 * step)
            for yk, g in zip(ys[:-1], self.goals):
                d = np.asarray(self.tangent(yk, np.r_[self.start, g], self.Wk, self.hyper,
                                            d)[1], float).ravel()
            return d

        def mv(v):
            v = np.asarray(v)
            if np.iscomplexobj(v):
                return mv(v.real) + 1j * mv(v.imag)
            v0 = np.asarray(v, float).ravel()
            self.products += 1
            out = scale * (fwd(v0) - shift * v0)
            if self.log is not None and time.time() - self._logged > 10:
                self._logged = time.time()
                self.log(f"cycle map: {self.products} monodromy-vector products so far")
            return out

        return spla.LinearOperator((self.dim, self.dim), matvec=mv, dtype=float)

    def block_jacobian(self, y, block, method="ad", h=1e-6):
        """The square sub-Jacobian ``d Phi[block] / d y[block]`` (e.g. lambda, sigma^2),
        by one product per column.

        Parameters
        ----------
        y : array-like
            Base point.
        block : str or list of str
            Names in :attr:`blocks`.
        method : {"ad", "fd"}
            Products by forward-mode AD or central differences
            (:meth:`jacobian_operator`).
        h : float
            Difference step of ``method="fd"`` (:meth:`jacobian_operator`).
        """
        idx = self.indices(block)
        op = self.jacobian_operator(y, method=method, h=h)
        cols = []
        for i in idx:
            e = np.zeros(self.dim)
            e[i] = 1.0
            cols.append((op @ e)[idx])
        return np.column_stack(cols)

    def indices(self, block):
        """Indices of the named block(s) in the slow state.

        Parameters
        ----------
        block : str or list of str
            Names in :attr:`blocks`.
        """
        names = [block] if isinstance(block, str) else list(block)
        return np.concatenate([np.arange(self.dim)[self.blocks[b]] for b in names])


def _exponents(mu, period):
    mu = np.asarray(mu, complex)
    with np.errstate(divide="ignore"):
        return np.log(np.where(mu == 0, 1e-300, mu)) / float(period)


def iterate_cycles(cmap: CycleMap, y, n):
    """Apply the cycle map ``n`` times; returns the final state and lambda, sigma^2 after
    each cycle.

    Parameters
    ----------
    cmap : CycleMap
        The map.
    y : array-like
        Start.
    n : int
        Number of cycles.

    Returns
    -------
    y : ndarray
    history : dict
        ``lambda``, ``sigma2``: arrays (n + 1, N); ``step``: ``|Phi(y) - y|`` per cycle.
    """
    b = cmap.blocks
    y = check_finite("y", y).astype(float)
    lam, sig, steps = [y[b["lambda"]].copy()], [y[b["sigma2"]].copy()], []
    for _ in range(int(n)):
        y2 = cmap(y)
        steps.append(float(np.linalg.norm(y2 - y)))
        y = y2
        lam.append(y[b["lambda"]].copy())
        sig.append(y[b["sigma2"]].copy())
    return y, {"lambda": np.array(lam), "sigma2": np.array(sig), "step": steps}


@dataclass(frozen=True, eq=False)
class CycleSpectrum:
    """Leading spectrum of the cycle map at one slow state.

    Parameters
    ----------
    multipliers : ndarray of complex
        Eigenvalues ``mu`` of ``DPhi`` found (Floquet multipliers of the cycle).
    averaged : ndarray of complex
        ``log(mu) / T``: eigenvalues of the averaged (stroboscopic) dynamics
        ``ydot = A y`` with ``exp(A T) = DPhi`` (for ``mu`` near 1 this is the
        first-order average ``(mu - 1) / T``; the logarithm stays exact when learning is
        fast on the scale of a cycle).
    shares : ndarray
        Shares of the eigenvectors in the slow blocks.
    block_names : tuple of str
        Names of the columns of ``shares``.
    selection : str
        "LM-shifted" (largest ``|mu - 1|``: the most active modes) or "LM" (largest
        ``|mu|``: the leading multipliers).
    gating_block : dict
        Exact ``d(lambda, sigma^2)' / d(lambda, sigma^2)`` with its eigenvalues.
    closure : float
        ``|Phi(y) - y|``: how far ``y`` is from a periodic point.
    lam : list
        Responsibilities at ``y``.
    lam_after : list
        Responsibilities after one cycle.
    period : float
        Cycle duration T [s].
    converged : int
        Number of Arnoldi eigenvalues that converged (the rest are not reported).
    products : int
        Cycle-map Jacobian-vector products used (the residual checks included).
    wall_s : float
        Seconds.
    arnoldi_converged : bool
        Whether all ``k`` converged (False: ARPACK's budget ran out; see ``converged``).
    residuals : ndarray
        ``||DPhi v - mu v||`` per multiplier (unit eigenvector ``v``, same order).
    seed : int or None
        Seed of the Arnoldi start vector.
    """

    multipliers: np.ndarray
    averaged: np.ndarray
    shares: np.ndarray
    block_names: tuple
    selection: str
    gating_block: dict
    closure: float
    lam: list
    lam_after: list
    period: float
    converged: int
    products: int
    wall_s: float
    arnoldi_converged: bool = True
    residuals: np.ndarray = None
    seed: int | None = None

    @property
    def arnoldi_note(self):
        """``""`` when Arnoldi converged; otherwise a marker for every figure derived from
        it, naming how many multipliers converged and their largest residual."""
        if self.arnoldi_converged:
            return ""
        worst = (f", largest residual {max(self.residuals):.2g}"
                 if self.residuals is not None and len(self.residuals) else "")
        return (f" [Arnoldi not converged: {self.converged} multiplier(s) converged"
                f"{worst}]")

    def to_dict(self):
        """JSON-safe form."""
        pair = lambda v: [float(v.real), float(v.imag)]  # noqa: E731
        return {"multipliers": [pair(v) for v in self.multipliers],
                "averaged": [pair(v) for v in self.averaged],
                "shares": self.shares.tolist(), "blocks": list(self.block_names),
                "selection": self.selection, "gating_block": self.gating_block,
                "closure": self.closure, "lambda": self.lam, "lambda_after": self.lam_after,
                "period": self.period, "converged": self.converged,
                "products": self.products, "wall_s": self.wall_s,
                "arnoldi_converged": bool(self.arnoldi_converged),
                "arnoldi_note": self.arnoldi_note,
                "residuals": [] if self.residuals is None else
                [float(r) for r in self.residuals], "seed": self.seed}


def cycle_spectrum(cmap: CycleMap, y, k=4, selection="LM", ncv=None, tol=1e-6,
                   maxiter=300, method="fd", seed=0):
    """Leading eigenvalues of the cycle map's Jacobian at ``y`` by Arnoldi.

    ``selection="LM-shifted"`` runs Arnoldi on ``DPhi - I`` for its largest-magnitude
    eigenvalues: the modes the cycle changes most (learning and gating modes), reported as
    multipliers ``mu`` and averaged eigenvalues ``(mu - 1) / T``. ``"LM"`` runs it on
    ``DPhi``: the leading Floquet multipliers (any ``|mu| > 1`` is an instability). The
    ``(lambda, sigma^2)`` block is also formed exactly (``2N`` products).

    Parameters
    ----------
    cmap : CycleMap
        The map.
    y : array-like
        Slow state.
    k : int
        Number of eigenvalues.
    selection : {"LM-shifted", "LM"}
        See above.
    ncv : int, optional
        Arnoldi basis size (default ``max(2k + 1, 12)``, at most ``dim - 1``).
    tol : float
        ARPACK relative tolerance.
    maxiter : int, optional
        ARPACK restart limit; on no convergence the converged eigenvalues are kept
        (``converged`` in the result says how many, ``arnoldi_converged`` is False).
    method : {"fd", "ad"}
        Products of :meth:`CycleMap.jacobian_operator`.
    seed : int or None
        Seed of the Arnoldi start vector (:func:`symmotor.analysis.stability.arnoldi`):
        the same call gives the same digits.

    Returns
    -------
    CycleSpectrum
    """
    if selection not in ("LM-shifted", "LM"):
        raise ValueError(f"selection must be 'LM-shifted' or 'LM', got {selection!r}")
    t0 = time.time()
    p0 = cmap.products
    y = check_finite("y", y).astype(float)
    y1 = cmap(y)
    shift = 1.0 if selection == "LM-shifted" else 0.0
    op = cmap.jacobian_operator(y, shift=shift, method=method)
    ncv = min(cmap.dim - 1, max(2 * int(k) + 1, 12) if ncv is None else int(ncv))
    run = st.arnoldi(op, int(k), "LM", seed=seed, ncv=ncv, tol=tol, maxiter=maxiter)
    vals, vecs = run.values, run.vectors
    converged = run.n_converged
    mu = vals + shift
    order = np.argsort(-np.abs(vals))
    mu, vecs = mu[order], vecs[:, order]
    shares, names = st.eigenvector_shares(
        vecs, {b: s for b, s in cmap.blocks.items() if s.stop > s.start})
    G = cmap.block_jacobian(y, ["lambda", "sigma2"], method=method)
    g_eig = np.linalg.eigvals(G)
    gating = {"blocks": ["lambda", "sigma2"], "matrix": G.tolist(),
              "multipliers": [[float(v.real), float(v.imag)] for v in g_eig],
              "averaged": [[float(v.real), float(v.imag)]
                           for v in _exponents(g_eig, cmap.period)]}
    b = cmap.blocks
    return CycleSpectrum(mu.astype(complex), _exponents(mu, cmap.period), shares, names,
                         selection, gating, float(np.linalg.norm(y1 - y)),
                         y[b["lambda"]].tolist(), y1[b["lambda"]].tolist(), cmap.period,
                         converged, cmap.products - p0, time.time() - t0, run.converged,
                         run.residuals[order], run.seed)


@dataclass(frozen=True, eq=False)
class PeriodicCycle:
    """A periodic reaching cycle: a fixed point of the cycle map in some blocks.

    Parameters
    ----------
    y : ndarray
        The periodic slow state (the other blocks as given: e.g. frozen weights).
    blocks : tuple of str
        Blocks solved for.
    multipliers : ndarray of complex
        Floquet multipliers of the cycle in those blocks (eigenvalues of the exact block
        Jacobian); with the arm reset every reach its 4 multipliers are 0, and frozen
        blocks contribute multipliers exactly 1.
    matrix : ndarray
        The block Jacobian (monodromy restricted to ``blocks``).
    shares : ndarray
        Share of each multiplier's eigenvector per coordinate of ``blocks``.
    residual : float
        ``max |Phi(y) - y|`` over ``blocks``.
    iterations : int
        Newton iterations.
    history : dict
        ``lambda`` after each warm-up cycle (the approach to the cycle).
    """

    y: np.ndarray
    blocks: tuple
    multipliers: np.ndarray
    matrix: np.ndarray
    shares: np.ndarray
    residual: float
    iterations: int
    history: dict

    def to_dict(self, cmap=None):
        """JSON-safe form; with ``cmap`` the periodic lambda and sigma^2 are included.

        Parameters
        ----------
        cmap : CycleMap, optional
            Map whose blocks name the coordinates of ``y``.
        """
        out = {"blocks": list(self.blocks),
               "multipliers": [[float(v.real), float(v.imag)] for v in self.multipliers],
               "moduli": [float(abs(v)) for v in self.multipliers],
               "matrix": self.matrix.tolist(), "shares": self.shares.tolist(),
               "residual": self.residual, "iterations": self.iterations,
               "history": {k: np.asarray(v).tolist() for k, v in self.history.items()}}
        if cmap is not None:
            out["lambda"] = self.y[cmap.blocks["lambda"]].tolist()
            out["sigma2"] = self.y[cmap.blocks["sigma2"]].tolist()
        return out


def periodic_cycle(cmap: CycleMap, y, blocks=("lambda", "sigma2"), warm=10, max_iter=12,
                   tol=1e-10, method="fd"):
    """The periodic reaching cycle in ``blocks`` (others held as in ``y``) and its
    multipliers, by ``warm`` plain cycles then Newton on ``Phi_b(y) - y_b = 0``.

    With the weights frozen (``CycleMap(..., learn=False)``) the slow state of the gating
    alone, lambda and sigma^2 of (5.5)-(5.6)/(8.8)-(8.9), has a genuine periodic orbit
    under the repeated 8 reaches: this is the responsibility a context settles to, and its
    Floquet multipliers say whether it attracts.

    Parameters
    ----------
    cmap : CycleMap
        The map (normally with learning off).
    y : array-like
        Start.
    blocks : tuple of str
        Blocks to solve for (e.g. ``("lambda",)`` when sigma^2 is held fixed).
    warm : int
        Plain cycles before Newton.
    max_iter : int
        Newton iterations.
    tol : float
        Stop when ``max |Phi_b(y) - y_b| < tol``.
    method : {"fd", "ad"}
        Jacobian products (:meth:`CycleMap.jacobian_operator`).

    Returns
    -------
    PeriodicCycle

    Raises
    ------
    symmotor.analysis.stability.EquilibriumError
        If Newton does not reach ``1e3 tol``.

    Examples
    --------
    Two modules with the smallest grids, two short reaches per cycle, weights frozen
    (interpreted, a few seconds). ``lambda_1 + lambda_2 - 1`` shrinks by
    ``1 - dt / tau_lambda`` every 5 ms step of (5.5): a known multiplier of the cycle.

    >>> import numpy as np
    >>> from symmotor.analysis import atrest, cyclemap
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.recipes import empty_module
    >>> from symmotor.model.params import MoveParams
    >>> rng = np.random.default_rng(0)
    >>> mods = [empty_module(2, 2, name=str(i)) for i in range(2)]
    >>> for m in mods:
    ...     m.fd.W = 0.05 * rng.standard_normal(m.fd.W.shape)
    ...     m.id.W = 0.01 * rng.standard_normal(m.id.W.shape)
    >>> ctrl = atrest.continuous_form(Controller(
    ...     mods, lam=[0.5, 0.5], sig2=[0.3, 0.72],
    ...     move=MoveParams(duration=0.15, sim_time=0.15)))
    >>> goals = [[0.0, 0.55], [0.2, 0.35]]
    >>> frozen = cyclemap.CycleMap(ctrl, goals=goals, learn=False, jit=False)
    >>> pc = cyclemap.periodic_cycle(frozen, frozen.pack(), warm=2, method="ad")
    >>> known = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** (2 * ctrl.move.n_steps)
    >>> pc.residual < 1e-9, bool(np.min(np.abs(pc.multipliers - known)) < 1e-9)
    (True, True)
    """
    idx = cmap.indices(blocks)
    y = check_finite("y", y).astype(float).copy()
    lam = [y[cmap.blocks["lambda"]].copy()]
    for _ in range(int(warm)):
        y = cmap(y)
        lam.append(y[cmap.blocks["lambda"]].copy())
    it, r = 0, np.inf
    J = None
    for it in range(1, int(max_iter) + 1):
        r = cmap(y)[idx] - y[idx]
        J = cmap.block_jacobian(y, list(blocks), method=method)
        if np.abs(r).max() < tol:
            break
        step = np.linalg.lstsq(J - np.eye(idx.size), -r, rcond=None)[0]
        y[idx] += step
    rmax = float(np.abs(r).max())
    if not rmax < 1e3 * tol:
        raise st.EquilibriumError(f"periodic cycle not found: max |Phi - y| = {rmax:.3g} "
                                  f"after {it} Newton iterations")
    mu, V = np.linalg.eig(J)
    order = np.argsort(-np.abs(mu))
    mu, V = mu[order], V[:, order]
    shares, _ = st.eigenvector_shares(V, "coordinates")
    return PeriodicCycle(y, tuple(blocks), mu.astype(complex), J, shares, rmax, it,
                         {"lambda": np.array(lam)})


# --------------------------------------------------------------------------- lambda alone

class GatingTangent:
    """Forward-mode AD of the gating state through the controller's own 5 ms step with
    the weights frozen: the exact derivative of the reaches behind
    :func:`lambda_cycle_map`.

    The controller's :meth:`~symmotor.control.controller.Controller.step_function`
    (the equations the compiled kernel runs) is differentiated once by
    ``casadi.jtimes`` along ``k`` directions in ``x = [s, lambda, sigma^2, z]`` and in
    the hyper-parameters (field values, cue); a reach is its steps in turn, the values
    and their tangents carried together. With learning frozen the weights, and so the
    boundary layers of the learning rules, take no part: the map is as smooth as the
    arm, the networks and the gating, and the derivative has no step to choose.

    Parameters
    ----------
    ctrl : Controller
        Supplies the step and the frozen weights (read at each call).
    k : int
        Number of tangent directions.

    Examples
    --------
    Two identical modules, variances frozen: over one reach of ``n_steps`` steps the
    soft-max Euler step (5.5) maps a change of ``lambda_1 - lambda_2`` to
    ``(1 - dt / tau_lambda) ** n_steps`` times itself.

    >>> import numpy as np
    >>> from symmotor.analysis.cyclemap import GatingTangent
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.control.gating import Softmax
    >>> from symmotor.model.params import MoveParams
    >>> from symmotor.recipes import empty_module
    >>> mods = [empty_module(2, 2, name=str(i)) for i in range(2)]
    >>> mods[0].fd.W = 0.05 * np.random.default_rng(0).standard_normal(mods[0].fd.W.shape)
    >>> mods[1].fd.W = mods[0].fd.W.copy()
    >>> ctrl = Controller(mods, lam=[0.5, 0.5], sig2=[1.0, 1.0],
    ...                   strategy=Softmax(tau_sigma=1e300),
    ...                   move=MoveParams(duration=0.1, sim_time=0.1))
    >>> tan = GatingTangent(ctrl, k=1)
    >>> hyper = ctrl.hyper(learn=False, gate=True)
    >>> lam, sig2, z, Dlam, Dsig2, Dz = tan.reach(
    ...     [0.0, 0.35], [0.0, 0.45], [0.6, 0.4], [1.0, 1.0], [], [[1.0], [-1.0]],
    ...     [[0.0], [0.0]], np.zeros((0, 1)), hyper)
    >>> r = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** ctrl.move.n_steps
    >>> bool(np.allclose(Dlam.ravel(), [r, -r], rtol=0, atol=1e-14))
    True
    """

    def __init__(self, ctrl: Controller, k=1):
        step = ctrl.step_function()
        n = self.n = ctrl.n
        ins = [ca.MX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
        out = step(*ins)
        il = 1 + 2 * n  # lam, sig2, z follow s and the weights
        x = [ins[0], ins[il], ins[il + 1], ins[il + 2]]
        hyper = ins[-1]
        self.sizes = [v.numel() for v in x]
        self.k = int(k)
        self.n_hyper = hyper.numel()
        y = ca.vertcat(out[0], out[il], out[il + 1], out[il + 2])
        Dx = ca.MX.sym("Dx", sum(self.sizes), self.k)
        Dh = ca.MX.sym("Dh", self.n_hyper, self.k)
        dy = ca.jtimes(y, ca.vertcat(*x, hyper), ca.vertcat(Dx, Dh))
        t, target, Wk = ins[il + 3], ins[il + 4], ins[il + 5]
        self._f = ca.Function("gating_tangent_step",
                              [*x, t, target, *ins[1:il], Wk, hyper, Dx, Dh], [y, dy])
        self.ctrl = ctrl
        self._arm = Arm(ctrl.arm_params)

    def reach(self, start, goal, lam, sig2, z, Dlam, Dsig2, Dz, hyper, Dh=None):
        """One reach from rest at ``start`` (learning frozen): the gating state at its end
        and its tangents.

        Parameters
        ----------
        start, goal : array-like
            Hand start and goal [m].
        lam, sig2, z : array-like
            Gating state at the start.
        Dlam, Dsig2, Dz : array-like
            Its tangents, ``(n, k)``, ``(n, k)``, ``(n_z, k)``.
        hyper : array-like
            :meth:`~symmotor.control.controller.Controller.hyper` of the reach (learning
            off).
        Dh : array-like, optional
            Tangent of ``hyper``, ``(n_hyper, k)`` (zero by default).

        Returns
        -------
        tuple
            ``(lam, sig2, z, Dlam, Dsig2, Dz)`` at the end of the reach.
        """
        c, (ns, nl, nsig, nz) = self.ctrl, self.sizes
        W = [m.id.W for m in c.modules] + [m.fd.W for m in c.modules]
        Wk = c.ik.W if c.ik is not None else np.zeros((0, 0))
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        s = np.r_[self._arm.ik(start), 0.0, 0.0]
        target = np.r_[start, goal]
        st_ = [s, np.asarray(lam, float), np.asarray(sig2, float), np.asarray(z, float)]
        D = np.vstack([np.zeros((ns, self.k)), np.reshape(Dlam, (nl, self.k)),
                       np.reshape(Dsig2, (nsig, self.k)), np.reshape(Dz, (nz, self.k))])
        Dh = np.zeros((self.n_hyper, self.k)) if Dh is None else np.reshape(
            Dh, (self.n_hyper, self.k))
        dt = c.move.dt
        cuts = np.cumsum([0, ns, nl, nsig, nz])
        fixed = [ca.DM(target), *[ca.DM(w) for w in W], ca.DM(Wk), ca.DM(hyper)]
        Dh = ca.DM(Dh)
        for j in range(c.move.n_steps):  # the constant inputs converted once per reach
            y, D = self._f(*st_, j * dt, *fixed, D, Dh)
            y, D = np.asarray(y, float).ravel(), np.asarray(D, float).reshape(-1, self.k)
            st_ = [y[cuts[i]:cuts[i + 1]] for i in range(4)]
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(D))):
            raise FloatingPointError(f"gating tangent not finite in the reach to "
                                     f"{goal.tolist()}")
        return (st_[1], st_[2], st_[3], D[cuts[1]:cuts[2]], D[cuts[2]:cuts[3]],
                D[cuts[3]:cuts[4]])


def lambda_cycle_map(ctrl, lam, field=None, cue=0.0, targets=None, learn=False):
    """Responsibilities after one cycle of reaches (the 8 centre-out targets by default)
    started from ``lam`` (2 modules), sigma^2 held at the controller's values.

    Parameters
    ----------
    ctrl : Controller
        Left unchanged (weights, lambda, sigma^2 and z restored).
    lam : array-like
        Responsibilities at the start of the cycle.
    field : dict, optional
        Field parameter values of the context.
    cue : float
        Context cue.
    targets : TargetParams or array-like, optional
        The cycle's reaches, as in :class:`~symmotor.control.protocol.Block`.
    learn : bool
        Weight learning during the cycle (the weights start every cycle at the
        controller's, so that the map is one of lambda alone). ``False`` (default): the
        frozen models, the map of :func:`lambda_cycle_multiplier`. ``True``: the regime of
        training, in which the responsible module also learns within each reach (and,
        with the plain controller's boundary layers, the map is only piecewise smooth).

    Returns
    -------
    ndarray
        Responsibilities after the last reach.
    """
    starts, goals = reach_pairs(TargetParams() if targets is None else targets)
    saved = ctrl.state
    try:
        ctrl.lam = np.asarray(lam, float).copy()
        for a, g in zip(starts, goals):
            ctrl.run_move(a, g, field=field, learn=bool(learn), gate=True, cue=cue)
            ctrl.sig2 = saved.sig2.copy()
        return ctrl.lam.copy()
    finally:
        ctrl.state = saved


def _logit(lam):
    lam = np.clip(np.asarray(lam, float), 1e-300, None)
    return float(np.log(lam[0]) - np.log(lam[1]))


def _from_logit(ell):
    p = 1.0 / (1.0 + np.exp(-ell))
    return np.array([p, 1.0 - p])


def lambda_cycle_multiplier(ctrl, lam, field=None, cue=0.0, targets=None, tangent=None):
    """``d logit P / d logit lam`` of the lambda cycle map (learning frozen, sigma^2 held)
    by forward-mode AD through the controller's step (:class:`GatingTangent`).

    Parameters
    ----------
    ctrl : Controller
        Two modules; left unchanged.
    lam : array-like
        Responsibilities at the start of the cycle (on the simplex).
    field : dict, optional
        Field parameter values of the context.
    cue : float
        Context cue.
    targets : TargetParams or array-like, optional
        The cycle's reaches (:func:`lambda_cycle_map`).
    tangent : GatingTangent, optional
        A tangent of ``ctrl`` with one direction, to reuse.

    Returns
    -------
    dict
        ``multiplier`` (log-odds coordinates ``log(lam_1 / lam_2)``) and ``lambda_after``
        (``P(lam)``, from the same steps).

    Examples
    --------
    Two identical modules (same weights) give the same command for every lambda on the
    simplex and the same errors; with the variances frozen the soft-max target is 1/2,
    so (5.5)'s Euler step shrinks ``lambda_1 - 1/2`` by ``1 - dt / tau_lambda`` every
    step: at ``lambda = (1/2, 1/2)`` the multiplier is that factor to the power of the
    cycle's steps.

    >>> import numpy as np
    >>> from symmotor.analysis import cyclemap
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.control.gating import Softmax
    >>> from symmotor.model.params import MoveParams
    >>> from symmotor.recipes import empty_module
    >>> rng = np.random.default_rng(0)
    >>> mods = [empty_module(2, 2, name=str(i)) for i in range(2)]
    >>> mods[0].fd.W = 0.05 * rng.standard_normal(mods[0].fd.W.shape)
    >>> mods[0].id.W = 0.01 * rng.standard_normal(mods[0].id.W.shape)
    >>> mods[1].fd.W, mods[1].id.W = mods[0].fd.W.copy(), mods[0].id.W.copy()
    >>> ctrl = Controller(mods, lam=[0.5, 0.5], sig2=[1.0, 1.0],
    ...                   strategy=Softmax(tau_sigma=1e300),
    ...                   move=MoveParams(duration=0.15, sim_time=0.15))
    >>> goals = [[0.0, 0.45], [0.1, 0.35]]
    >>> m = cyclemap.lambda_cycle_multiplier(ctrl, [0.5, 0.5], targets=goals)
    >>> known = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** (2 * ctrl.move.n_steps)
    >>> abs(m["multiplier"] - known) < 1e-12
    True
    """
    if ctrl.n != 2:
        raise ValueError(f"the lambda cycle map is defined here for 2 modules, got {ctrl.n}")
    lam = check_finite("lam", lam).astype(float)
    if np.any(lam < 0) or abs(lam.sum() - 1) > 1e-9:
        raise ValueError(f"lam must lie on the simplex (>= 0, sum 1), got {lam.tolist()}")
    tan = GatingTangent(ctrl, 1) if tangent is None else tangent
    starts, goals = reach_pairs(TargetParams() if targets is None else targets)
    hyper = ctrl.hyper(field, learn=False, gate=True, cue=cue)
    z = np.asarray(ctrl.z, float)
    p = lam[0] * lam[1]
    Dlam, Dz = np.array([[p], [-p]]), np.zeros((z.size, 1))
    for a, g in zip(starts, goals):
        lam, _, z, Dlam, _, Dz = tan.reach(a, g, lam, ctrl.sig2, z, Dlam,
                                           np.zeros((2, 1)), Dz, hyper)
    mult = float(Dlam[0, 0] / lam[0] - Dlam[1, 0] / lam[1])
    return {"multiplier": mult, "lambda_after": lam.tolist()}


def step_study(fun, x, steps=(1e-2, 1e-3, 1e-4), rtol=0.1):
    """Central-difference derivative of a scalar map at several steps, with an error
    estimate and a smoothness verdict.

    ``d(h) = (f(x + h) - f(x - h)) / (2 h)`` at each step. For a smooth map the error of
    ``d(h)`` falls like ``h^2`` until rounding takes over, so neighbouring steps agree;
    the estimate is the step whose value changes least to its neighbour, its error
    estimate that change. A map that is not smooth at ``x`` (a kink, a switch, noise
    above the differences) gives values that disagree at every step.

    Parameters
    ----------
    fun : callable
        ``fun(x) -> float``.
    x : float
        Point.
    steps : sequence of float
        Difference steps (at least 2, > 0), largest first.
    rtol : float
        Relative agreement (``|d(h_i) - d(h_j)| <= rtol max(|d|, 1e-2)``) of every pair
        of steps for ``smooth``; 0.1 is the 10 % of the steps from 1e-2 to 1e-4.

    Returns
    -------
    dict
        ``steps``, ``values`` (``d(h)``), ``estimate``, ``error`` (its estimate),
        ``spread`` (largest difference between any two values) and ``smooth``.

    Examples
    --------
    >>> import numpy as np
    >>> from symmotor.analysis.cyclemap import step_study
    >>> r = step_study(np.sin, 0.3)
    >>> bool(abs(r["estimate"] - np.cos(0.3)) < 1e-8), r["smooth"]
    (True, True)
    >>> step_study(lambda x: abs(x - 1e-3), 0.0)["smooth"]   # a kink inside the steps
    False
    """
    steps = [float(h) for h in steps]
    if len(steps) < 2 or not all(np.isfinite(h) and h > 0 for h in steps):
        raise ValueError(f"steps must be two or more finite numbers > 0, got {steps}")
    x = float(x)
    vals = [float((fun(x + h) - fun(x - h)) / (2 * h)) for h in steps]
    diffs = [abs(vals[i + 1] - vals[i]) for i in range(len(vals) - 1)]
    i = int(np.argmin(diffs))
    spread = float(max(vals) - min(vals))
    scale = max(max(abs(v) for v in vals), 1e-2)
    finite = all(np.isfinite(vals))
    return {"steps": steps, "values": vals, "estimate": vals[i + 1], "error": diffs[i],
            "spread": spread, "smooth": bool(finite and spread <= rtol * scale)}


def _contraction(hist_logit, floor=1e-9):
    """Ratio of successive corrections of an iteration, from its last two corrections
    above ``floor`` (in the iterated coordinate); None with fewer than two."""
    d = np.diff(np.asarray(hist_logit, float))
    ok = [k for k in range(len(d)) if abs(d[k]) > floor]
    pairs = [(ok[j], ok[j + 1]) for j in range(len(ok) - 1) if ok[j + 1] == ok[j] + 1]
    if not pairs:
        return None
    a, b = pairs[-1]
    return float(d[b] / d[a])


def lambda_fixed_point(ctrl, field=None, cue=0.0, lam0=None, max_cycles=30, tol=1e-6,
                       eps=1e-3, targets=None, learn=False):
    """Fixed point of the lambda cycle map by iteration, and its multiplier.

    The multiplier ``d logit P / d logit lam`` of the frozen-learning map (default) is
    computed by forward-mode AD through the controller's step
    (:func:`lambda_cycle_multiplier`), and cross-checked by a step study of central
    differences at ``10 eps, eps, eps / 10`` (:func:`step_study`) and by the
    iteration's own contraction, the ratio of its last two corrections in log-odds.
    With ``learn=True`` (the regime of training: the modules learn within each cycle,
    from the same weights every cycle; the plain controller, whose boundary layers make
    the map only piecewise smooth) the multiplier is the step study's estimate. The
    result is ``reliable`` when the iteration converged, the multiplier is exact (AD)
    or the step study finds the map smooth with an error below 10 %, and the
    contraction (where there is one) agrees with it.

    Parameters
    ----------
    ctrl : Controller
        Two modules; left unchanged.
    field : dict, optional
        Field parameter values of the context.
    cue : float
        Context cue.
    lam0 : array-like, optional
        Start (the controller's lambda by default).
    max_cycles : int
        Iteration limit.
    tol : float
        Convergence tolerance on the log-odds.
    eps : float
        Middle central-difference step (log-odds) of the step study.
    targets : TargetParams or array-like, optional
        The cycle's reaches (:func:`lambda_cycle_map`).
    learn : bool
        Learning on during the cycles (:func:`lambda_cycle_map`).

    Returns
    -------
    dict
        ``lambda`` (fixed point), ``multiplier`` (d logit P / d logit lam),
        ``cycles``, ``converged``, ``history`` (lambda_1 per cycle), and
        ``multiplier_method`` (``"ad"`` or ``"differences"``), ``multiplier_error``
        (an error bound: the distance of the AD value to the step study's estimate
        plus that estimate's error, or the step study's error), ``differences`` (the
        step study), ``contraction`` (None if the iteration gave fewer than two
        corrections above 1e-9), ``contraction_agrees`` (``|contraction - multiplier| <=
        0.1 |multiplier| + 0.02``, None without a contraction), ``reliable``, ``learn``.
    """
    if ctrl.n != 2:
        raise ValueError(f"the lambda cycle map is defined here for 2 modules, got {ctrl.n}")
    lam = ctrl.lam.copy() if lam0 is None else np.asarray(lam0, float)
    hist, converged = [float(lam[0])], False
    logits = [_logit(lam)]
    for k in range(max_cycles):
        new = lambda_cycle_map(ctrl, lam, field, cue, targets, learn)
        hist.append(float(new[0]))
        logits.append(_logit(new))
        done = abs(_logit(new) - _logit(lam)) < tol or abs(new[0] - lam[0]) < tol
        lam = new
        if done:
            converged = True
            break
    ell = float(np.clip(_logit(lam), -30, 30))  # stay where differences are meaningful
    fd = step_study(lambda e: _logit(lambda_cycle_map(ctrl, _from_logit(e), field, cue,
                                                      targets, learn)),
                    ell, steps=(10 * eps, eps, eps / 10))
    if learn:
        method, mult = "differences", fd["estimate"]
        error = fd["error"]
        exact_ok = fd["smooth"] and error <= 0.1 * max(abs(mult), 1e-2)
    else:
        method = "ad"
        mult = lambda_cycle_multiplier(ctrl, _from_logit(ell), field, cue, targets)[
            "multiplier"]
        error = abs(mult - fd["estimate"]) + fd["error"]
        exact_ok = True
    contraction = _contraction(logits)
    agrees = None if contraction is None else bool(
        abs(contraction - mult) <= 0.1 * abs(mult) + 0.02)
    return {"lambda": lam.tolist(), "multiplier": float(mult), "cycles": k + 1,
            "converged": converged, "history": hist, "multiplier_method": method,
            "multiplier_error": float(error), "differences": fd,
            "contraction": contraction, "contraction_agrees": agrees,
            "reliable": bool(converged and exact_ok and agrees is not False),
            "learn": bool(learn)}
