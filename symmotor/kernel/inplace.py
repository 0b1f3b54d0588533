"""The in-place kernel: many steps of a step Function in one C loop, the network weights
updated where they lie.

:class:`InplaceKernel` runs a step ``(state..., t, consts...) -> (state'..., records...)``
for many steps. The step is cut by :func:`symmotor.kernel.rewrite.cut_step` into ``pre``
and ``post``; the C driver of :func:`symmotor.kernel.driver.driver_source` calls ``pre``,
applies ``W += rate * (c g^T)`` in place (skipped when ``c = 0``: boundary layers, zero
responsibility, frozen learning), calls ``post`` and commits the small state. No equation
is written in C; only the rank-one update, the operation the step itself performs
elementwise, is. This module builds the library and calls it: buffers, arguments,
outputs.

Guarantees
----------
- ``mode="reference"`` (:data:`~symmotor.kernel.build.REFERENCE_FLAGS`, the reference
  helpers) is bit-identical to the interpreted step: CasADi's operations in CasADi's
  order. Its matrix-vector products are latency-bound, one multiply-add per add latency.
- ``mode="fast"`` may reorder sums: the rewrites of :mod:`symmotor.kernel.rewrite`
  (deferred updates fused into the next product, Kronecker factors, batched ``exp``), the
  fast helpers (``mtimes_dense_fast.c``, ``fast_passes.c``, ``fast_kron_passes.c.in``:
  vector accumulators, vector loops on ``(rate c) g^T``) and
  :data:`~symmotor.kernel.build.FAST_FLAGS` with ``-march`` of this machine. Results
  differ from the reference in the last bits; updates with ``c = 0`` are still skipped.
  Each driver loop is one C function called for every weight, so identical modules stay
  identical. The mode, flags and processor are part of the cache key.
"""
from __future__ import annotations

import ctypes

import casadi as ca
import numpy as np

from symmotor.kernel.build import (KERNEL_MODES, generated_library, jit_available,
                                   kernel_flags)
from symmotor.kernel.driver import driver_source
from symmotor.kernel.helpers import helpers
from symmotor.kernel.rewrite import cut_step

__all__ = ["InplaceKernel", "inplace_kernel", "step_work"]


class InplaceKernel:
    """Many steps of a step Function in one C loop, weights updated in place.

    ``step`` maps ``(inputs...) -> (outputs...)`` where an input named ``X`` whose output
    ``X_next`` exists is state, the scalar input ``t_name`` is the time (``t0 + k h`` at
    step ``k``), the other inputs are constants, and the other outputs (columns) are
    per-step records. The kernel reproduces ``n_steps`` chained calls of ``step``: state
    outputs end as the final state, records are stacked as columns, exactly as an
    unrolled MX loop over ``step`` would return them (same operations, same results).

    Parameters
    ----------
    step : casadi.Function
        The step (dense inputs and outputs).
    h : float
        Time increment per step.
    n_steps : int
        Default number of steps of :meth:`__call__`.
    t_name : str
        Name of the time input.
    flags : tuple of str, optional
        gcc flags; default :func:`~symmotor.kernel.build.kernel_flags` of ``mode`` (the
        reference mode's ``-ffp-contract=off`` keeps the arithmetic of the interpreted
        step).
    verbose : bool
        Report the build on stderr.
    mode : {"reference", "fast"}
        ``"reference"``: CasADi's operations in CasADi's order, bit-identical to the
        interpreted step. ``"fast"``: the rewrites of :mod:`symmotor.kernel.rewrite`, matrix
        products that sum over several vector accumulators
        (:func:`~symmotor.kernel.helpers.tuned_helpers` with ``fast=True``), compiled with
        reassociation and fused multiply-adds allowed
        (:data:`~symmotor.kernel.build.FAST_FLAGS`, ``-march`` of this machine when gcc
        accepts it); results differ from the reference in the last bits. Updates with
        ``c = 0`` are skipped in both modes.

    Notes
    -----
    Call it like the unrolled move Function: ``kernel(*inputs_except_t)`` returns a list
    of numpy arrays in the step's output order. :attr:`applied` holds, after a call, how
    many rank-one updates of each in-place weight were applied (the rest were skipped
    because ``c = 0``). :attr:`cut` is the step's :class:`~symmotor.kernel.rewrite.StepCut`;
    :attr:`pre` and :attr:`post` are the two CasADi Functions the step was cut into.
    """

    def __init__(self, step: ca.Function, h, n_steps, t_name="t", flags=None, verbose=False,
                 mode="reference"):
        if mode not in KERNEL_MODES:
            raise ValueError(f"kernel mode must be one of {KERNEL_MODES}, not {mode!r}")
        self.mode = mode
        flags = tuple(kernel_flags(mode) if flags is None else flags)
        self.flags = flags
        self.step, self.h, self.n_steps = step, float(h), int(n_steps)
        self._shapes = [step.size_in(i) for i in range(step.n_in())]
        names_in, names_out = step.name_in(), step.name_out()
        if t_name not in names_in or step.numel_in(names_in.index(t_name)) != 1:
            raise ValueError(f"{step.name()}: needs a scalar input {t_name!r}")
        for i in range(step.n_in()):
            if not step.sparsity_in(i).is_dense():
                raise ValueError(f"{step.name()}: input {names_in[i]} is not dense")
        self.i_t = names_in.index(t_name)
        self.state = [(i, names_out.index(n + "_next")) for i, n in enumerate(names_in)
                      if n + "_next" in names_out]
        st_out = {k for _, k in self.state}
        self.records = [k for k in range(step.n_out()) if k not in st_out]
        for k in self.records:
            if step.size2_out(k) != 1:
                raise ValueError(f"{step.name()}: record {names_out[k]} is not a column")
        self.consts = [i for i in range(step.n_in())
                       if i != self.i_t and i not in {i for i, _ in self.state}]
        self.args = [i for i in range(step.n_in()) if i != self.i_t]  # call order
        self.cut = cut_step(step, self.state, self.records, mode)
        offsets, end = {}, 0  # each input's place in a call's buffer, on a cache line
        for i in self.args:
            offsets[i] = end
            end += -(-self._shapes[i][0] * self._shapes[i][1] // 8) * 8
        self._offsets = (offsets, end)
        # what a call's outputs need, read once (a query of the Function costs microseconds)
        self._n_out = step.n_out()
        cols = np.cumsum([0] + [step.nnz_out(k) for k in self.records]).tolist()
        self._rec_cols = [(k, (cols[j], cols[j + 1])) for j, k in enumerate(self.records)]
        self._lib = self._compile(flags, verbose)
        self.applied = np.zeros(len(self.cut.weights), dtype=np.int64)

    @property
    def pre(self):
        """The first CasADi Function of the step's cut (:attr:`StepCut.pre
        <symmotor.kernel.rewrite.StepCut>`)."""
        return self.cut.pre

    @property
    def post(self):
        """The CasADi Function of the outputs that read the updated weights."""
        return self.cut.post

    @property
    def pre_a(self):
        """The activations of the deferred updates (fast mode), or ``None``."""
        return self.cut.pre_a

    @property
    def weights(self):
        """``(input index, output index)`` of every weight updated in place."""
        return self.cut.weights

    @property
    def deferred(self):
        """Output index -> ``(product W g, activation g)`` of the updates the fast mode
        applies in the next step's product."""
        return self.cut.deferred

    # -- build --------------------------------------------------------------------------
    def _compile(self, flags, verbose):
        """Build (or find in the cache) the library of ``pre``, ``post``, ``pre_a`` and the
        driver; sets :attr:`cache_key`."""
        if not jit_available():
            raise RuntimeError("InplaceKernel needs a C compiler (see jit_available)")
        base = self.step.name()
        h = helpers()
        driver, self.n_rec = driver_source(base, self.step, self.cut, self.state,
                                           self.consts, self.records, self.i_t,
                                           self.mode, h)
        fast = self.mode == "fast"
        cut = self.cut
        fns = [cut.pre, cut.post] + ([cut.pre_a] if cut.pre_a is not None else [])
        so, self.cache_key = generated_library(
            f"{base}_kernel{'_fast' if fast else ''}", fns,
            b"".join(f.serialize().encode() for f in fns) + driver.encode()
            + " ".join(flags).encode() + ca.__version__.encode()
            + ("helpers-" + h.digest).encode() + (b" mode=fast" if fast else b""),
            lambda text: ("#include <stdlib.h>\n" + h.tuned(text, fast) + "\n"
                          + driver), flags, f"{base} kernel", verbose)
        lib = ctypes.CDLL(str(so))
        fn = getattr(lib, f"{base}_run")
        V = ctypes.c_void_p  # pointers passed as addresses (numpy's .ctypes.data)
        fn.argtypes = [ctypes.c_longlong, ctypes.c_double, ctypes.c_double,
                       ctypes.POINTER(V), ctypes.POINTER(V), V, V]
        fn.restype = ctypes.c_int
        self._run = fn
        fb = getattr(lib, f"{base}_run_batch")
        fb.argtypes = [ctypes.c_longlong] * 4 + [ctypes.c_double] * 2 + [
            ctypes.POINTER(V), ctypes.POINTER(V), ctypes.POINTER(V), V, V]
        fb.restype = None
        self._run_batch = fb
        return lib

    # -- numeric ----------------------------------------------------------------------
    def _fill(self, i, b, value):
        """Copy ``value``, checked against the shape of input ``i``, into its buffer
        ``b`` (column-major)."""
        shape = self._shapes[i]
        a = np.asarray(value, dtype=float)
        if a.size != shape[0] * shape[1]:
            raise ValueError(f"{self.step.name()}: input {self.step.name_in(i)} must have "
                             f"shape {shape}, got {a.shape}")
        if a.shape != shape:
            if a.ndim == 2 and a.shape == shape[::-1] and 1 not in shape:
                raise ValueError(f"{self.step.name()}: input {self.step.name_in(i)} must "
                                 f"have shape {shape}, got {a.shape}")
            a = a.reshape(shape)
        if a.ndim == 2 and 1 < shape[0] <= 8 and not a.flags.f_contiguous:
            for r in range(shape[0]):  # row by row: numpy's transposing copy of a wide
                b[r] = a[r]            # matrix with few rows is several times slower
        else:
            b[...] = a

    def _prepare(self, args, n_steps):
        """Buffers of one call: copies of the inputs (the kernel updates its state in
        place), their addresses in the driver's order, the record and counter arrays.

        The inputs and the records share one array, each part starting on a 64-byte
        boundary (the fast helpers' vector loads and stores then never straddle two cache
        lines), so that one address is looked up per call (``ndarray.ctypes`` costs
        microseconds)."""
        if len(args) != len(self.args):
            raise ValueError(f"{self.step.name()} kernel takes {len(self.args)} inputs, "
                             f"got {len(args)}")
        offsets, end = self._offsets
        arena = np.empty(end + n_steps * self.n_rec + 8)
        base = arena.ctypes.data
        first = (-base % 64) // 8
        bufs, addr = {}, {}
        for i, v in zip(self.args, args):
            shape, at = self._shapes[i], first + offsets[i]
            b = arena[at:at + shape[0] * shape[1]].reshape(shape[::-1]).T
            self._fill(i, b, v)
            bufs[i], addr[i] = b, (base + 8 * at if b.size else None)
        x = [addr[i] for i, _ in self.state] or [None]
        p = [addr[i] for i in self.consts] or [None]
        rec = arena[first + end:first + end + n_steps * self.n_rec].reshape(n_steps,
                                                                            self.n_rec)
        rec[...] = 0.0
        rec_addr = base + 8 * (first + end) if rec.size else None
        applied = np.zeros(max(len(self.cut.weights), 1), dtype=np.int64)
        return bufs, x, p, (rec, rec_addr), applied  # the records: array and address

    def _outputs(self, bufs, rec):
        """The step's outputs from the buffers of a call: copies (C order), so that no
        output holds the call's buffers."""
        out = [None] * self._n_out
        for i, k in self.state:
            out[k] = np.array(bufs[i], order="C")
        records, _ = rec  # the array and its address
        for k, (r0, r1) in self._rec_cols:
            out[k] = np.array(records[:, r0:r1].T, order="C")
        return out

    def __call__(self, *args, n_steps=None, t0=0.0):
        """Run ``n_steps`` steps from time ``t0``; ``args`` are the step's inputs without
        the time, in order. Returns the step's outputs: final state, stacked records.

        Parameters
        ----------
        *args : array-like
            Step inputs except the time input.
        n_steps : int, optional
            Number of steps (default: the constructor's).
        t0 : float
            Time of the first step.
        """
        n_steps = self.n_steps if n_steps is None else int(n_steps)
        bufs, x, p, rec, applied = self._prepare(args, n_steps)
        V = ctypes.c_void_p
        flag = self._run(n_steps, float(t0), self.h, (V * len(x))(*x), (V * len(p))(*p),
                         rec[1], applied.ctypes.data)
        if flag:
            raise RuntimeError(f"{self.step.name()} kernel failed (code {flag})")
        self.applied = applied[:len(self.cut.weights)]
        return self._outputs(bufs, rec)

    def batch(self, args_list, n_steps=None, t0=0.0):
        """Run ``n_steps`` steps of several independent step chains in one C call, one
        chain after the other (each chain exactly as :meth:`__call__` would run it).

        Parameters
        ----------
        args_list : sequence of sequences
            The inputs (without the time) of each chain.
        n_steps : int, optional
            Number of steps (default: the constructor's).
        t0 : float
            Time of the first step.

        Returns
        -------
        list
            The outputs of each chain, as :meth:`__call__` returns them. :attr:`applied`
            holds the updates applied per chain, shape (chains, weights).
        """
        n_steps = self.n_steps if n_steps is None else int(n_steps)
        parts = [self._prepare(args, n_steps) for args in args_list]
        B = len(parts)
        if B == 0:
            return []
        V = ctypes.c_void_p
        xs = (V * sum(len(q[1]) for q in parts))(*[a for q in parts for a in q[1]])
        ps = (V * sum(len(q[2]) for q in parts))(*[a for q in parts for a in q[2]])
        recs = (V * B)(*[q[3][1] for q in parts])
        applied = np.zeros((B, len(parts[0][4])), dtype=np.int64)
        flags = np.zeros(B, dtype=np.intc)
        self._run_batch(B, len(parts[0][1]), len(parts[0][2]), n_steps, float(t0), self.h,
                        xs, ps, recs, applied.ctypes.data, flags.ctypes.data)
        bad = np.flatnonzero(flags)
        if bad.size:
            raise RuntimeError(f"{self.step.name()} kernel failed in chain {bad[0]} of {B} "
                               f"(code {flags[bad[0]]})")
        self.applied = applied[:, :len(self.cut.weights)]
        return [self._outputs(q[0], q[3]) for q in parts]


def _mtimes_work(f, acc):
    """Add the multiply-adds and matrix-operand bytes of every matrix product of ``f``
    (called Functions included, once per call) to ``acc``."""
    for i in range(f.n_instructions()):
        op = f.instruction_id(i)
        if op == ca.OP_MTIMES:
            e = f.instruction_MX(i)
            x, y = e.dep(1), e.dep(2)
            acc["mtimes_madds"] += x.size1() * x.size2() * y.size2()
            acc["mtimes_matrix_bytes"] += 8 * x.nnz()
        elif op == ca.OP_CALL:
            _mtimes_work(f.instruction_MX(i).which_function(), acc)
    return acc


def step_work(kernel, applied=None):
    """Multiply-adds and bytes of weight traffic of one step of an :class:`InplaceKernel`,
    counted from its ``pre`` and ``post`` Functions.

    Every matrix product contributes ``rows x cols x rhs columns`` multiply-adds and reads
    its matrix (8 bytes a number); every rank-one update ``W += rate c g^T`` contributes
    ``m n`` multiply-adds and reads and writes ``W`` (16 ``m n`` bytes), weighted by the
    fraction of steps at which it was applied (``applied / n_steps``; all when ``applied``
    is None). A deferred update (fast mode) and its product share one pass over ``W``: the
    product reads it, the update only adds the writes.

    Parameters
    ----------
    kernel : InplaceKernel
        The kernel.
    applied : sequence of int, optional
        Updates applied per weight over one call of ``kernel.n_steps`` steps (its
        :attr:`~InplaceKernel.applied` after a call).

    Returns
    -------
    dict
        ``madds``, ``bytes`` and their parts (``mtimes_madds``, ``mtimes_matrix_bytes``,
        ``update_madds``, ``update_bytes``).
    """
    acc = {"mtimes_madds": 0, "mtimes_matrix_bytes": 0}
    for f in (kernel.pre, kernel.post) + ((kernel.pre_a,) if kernel.pre_a else ()):
        _mtimes_work(f, acc)
    upd_madds = upd_bytes = 0.0
    for j, (_, k) in enumerate(kernel.weights):
        mn = kernel.step.numel_out(k)
        frac = 1.0 if applied is None else float(applied[j]) / kernel.n_steps
        upd_madds += frac * mn
        if k in kernel.deferred:  # the driver's pass: the product reads W, the update
            acc["mtimes_madds"] += mn  # writes it back
            acc["mtimes_matrix_bytes"] += 8 * mn
            upd_bytes += frac * 8 * mn
        else:
            upd_bytes += frac * 16 * mn
    acc.update(update_madds=upd_madds, update_bytes=upd_bytes,
               madds=acc["mtimes_madds"] + upd_madds,
               bytes=acc["mtimes_matrix_bytes"] + upd_bytes)
    return acc


def inplace_kernel(step, h, n_steps, **kw):
    """An :class:`InplaceKernel` of ``step``, or ``None`` without a C compiler.

    Parameters
    ----------
    step : casadi.Function
        Step function (see :class:`InplaceKernel`).
    h : float
        Time increment per step.
    n_steps : int
        Default number of steps per call.
    **kw
        Passed to :class:`InplaceKernel`.
    """
    if not jit_available():
        return None
    return InplaceKernel(step, h, n_steps, **kw)
