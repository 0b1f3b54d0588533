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
:meth:`CycleMap.gating`
    With the weights frozen, the gating state ``(lambda, sigma^2, z)`` over the cycle in
    any context (field values as arguments): the map whose fixed points are the periodic
    regimes of the gating (:class:`symmotor.analysis.regimes.GatingCycle`, continued in a
    field parameter by :func:`symmotor.analysis.regimes.gating_regimes`). The
    responsibilities alone, sigma^2 held, are mapped by
    :func:`symmotor.analysis.lambdamap.lambda_cycle_map`.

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

5. Or the lambda map alone and its fixed point
   (:func:`symmotor.analysis.lambdamap.lambda_fixed_point`, any number of modules)::

       from symmotor.analysis import lambdamap
       fp = lambdamap.lambda_fixed_point(ctrl, field={"b_c": 40.0}, cue=1.0)
       fp["multiplier"], fp["reliable"], fp["differences"], fp["contraction"]
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse.linalg as spla

from symmotor.analysis import stability as st
from symmotor.analysis.fixedpoint import newton_fixed_point
from symmotor.control.controller import Controller
from symmotor.control.coupled import StateLayout
from symmotor.model.arm import Arm
from symmotor.model.params import TargetParams, check_finite
from symmotor.model.trajectory import targets as centre_out_targets
from symmotor.kernel.build import compiled, jit_available
from symmotor.util.parallel import thread_map

__all__ = ["CycleMap", "iterate_cycles", "CycleSpectrum", "cycle_spectrum",
           "PeriodicCycle", "periodic_cycle"]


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
    cue : float
        Context cue of the reaches (cued strategies only).
    """

    def __init__(self, ctrl: Controller, field=None, goals=None, start=None, learn=True,
                 gate=True, jit=True, log=None, cue=0.0):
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
        self.hyper = ctrl.hyper(field, learn=learn, gate=gate, cue=cue)
        self.field = dict(field or {})
        self.cue = float(cue)
        self._jit = bool(jit)
        self._kernel = (ctrl.move_function(jit=ctrl.kernel_jit()) if jit and jit_available()
                        else None)
        self.move = self._functions("move") if self._kernel is None else self._kernel_reach
        self._tangent = None
        self._frozen = [m.id.W.copy() for m in ctrl.modules] + [m.fd.W.copy()
                                                                for m in ctrl.modules]
        self._gating_move, self._gating_lock = None, threading.Lock()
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

    def gating(self, lam, sig2, z, field=None):
        """The gating state after one cycle with the weights frozen at the controller's
        (learning off, gating on; safe to call from several threads at once).

        Each reach runs the controller's whole 5 ms move (the in-place kernel of
        ``move_function(jit=ctrl.kernel_jit())``, or the interpreted move without a
        compiler or with ``jit=False``), so only (5.4)-(5.6), or the strategy's own
        update, act.

        Parameters
        ----------
        lam, sig2, z : array-like
            Gating state at the start of the cycle.
        field : dict, optional
            Field parameter values of this cycle (the map's own by default).

        Returns
        -------
        tuple of ndarray
            ``(lam, sig2, z)`` after the last reach.

        Raises
        ------
        FloatingPointError
            If the gating state is not finite after the cycle.
        """
        c, n = self.ctrl, self.ctrl.n
        with self._gating_lock:
            if self._gating_move is None:
                self._gating_move = (self._kernel if self._kernel is not None
                                     else c.move_function(jit=c.kernel_jit() if self._jit
                                                          else False))
        hy = c.hyper(self.field if field is None else field, learn=False, gate=True,
                     cue=self.cue)
        lam, sig2, z = (np.asarray(v, float) for v in (lam, sig2, z))
        for g in self.goals:
            out = self._gating_move(self.s0, *self._frozen, lam, sig2, z,
                                    np.r_[self.start, g], self.Wk, hy)
            lam, sig2, z = (np.asarray(o, float).ravel() for o in out[1 + 2 * n:4 + 2 * n])
        if not (np.all(np.isfinite(lam)) and np.all(np.isfinite(sig2))):
            raise FloatingPointError(f"gating state not finite after a cycle in the field "
                                     f"{self.field if field is None else field}")
        return lam, sig2, z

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
    >>> from symmotor.recipes import random_modules
    >>> from symmotor.model.params import MoveParams
    >>> mods = random_modules(2)   # seeded small random weights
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
    def value(yb):
        full = y.copy()
        full[idx] = yb
        return cmap(full)[idx]

    def jacobian(yb, _):
        full = y.copy()
        full[idx] = yb
        return cmap.block_jacobian(full, list(blocks), method=method)

    sol = newton_fixed_point(value, jacobian, y[idx], max_iter=max_iter, tol=tol,
                             jacobian_at_solution=True)
    y[idx] = sol.y
    J, rmax, it = sol.jacobian, sol.residual, sol.iterations
    if not rmax < 1e3 * tol:
        raise st.EquilibriumError(f"periodic cycle not found: max |Phi - y| = {rmax:.3g} "
                                  f"after {it} Newton iterations")
    mu, V = np.linalg.eig(J)
    order = np.argsort(-np.abs(mu))
    mu, V = mu[order], V[:, order]
    shares, _ = st.eigenvector_shares(V, "coordinates")
    return PeriodicCycle(y, tuple(blocks), mu.astype(complex), J, shares, rmax, it,
                         {"lambda": np.array(lam)})
