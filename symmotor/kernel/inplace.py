"""The in-place kernel: many steps of a step Function in one C loop, the network weights
updated where they lie.

:class:`InplaceKernel` runs a step ``(state..., t, consts...) -> (state'..., records...)``
for many steps. The step is cut by :func:`symmotor.kernel.rewrite.cut_step` into ``pre``
and ``post``; a generated C driver calls ``pre``, applies ``W += rate * (c g^T)`` in place
(skipped when ``c = 0``: boundary layers, zero responsibility, frozen learning), calls
``post`` and commits the small state. No equation is written in C; only the rank-one
update, the operation the step itself performs elementwise, is.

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

    # -- C driver ---------------------------------------------------------------------
    def _driver(self, name, h):
        """The C driver ``<name>_run`` and ``<name>_run_batch``, its fast passes taken from
        the helper snapshot ``h``."""
        step = self.step
        n_in = step.n_in()
        slot = {}  # state input index -> position in x[]
        for pos, (i, _) in enumerate(self.state):
            slot[i] = pos
        cslot = {i: pos for pos, i in enumerate(self.consts)}
        out_state = {k: i for i, k in self.state}
        # temporary buffer layout
        off, tmp = 0, {}
        for i, k in self.cut.weights:
            m, n = step.size1_out(k), step.size2_out(k)
            tmp[("rate", k)], tmp[("c", k)] = off, off + 1
            off += 1 + m
            if k in self.cut.g_alias:
                tmp[("g", k)] = tmp[("g", self.cut.g_alias[k])]
            else:
                tmp[("g", k)] = off
                off += n
        for k in self.cut.small + [k for k in self.cut.post_out if k in out_state]:
            tmp[("s", k)] = off
            off += step.nnz_out(k)
        for k in self.cut.deferred:  # the product W g and the pending (rate c)
            tmp[("y", k)], tmp[("rc", k)] = off, off + 2
            off += 4
        acts = self.cut.act_parts
        for q, parts in enumerate(acts):  # this step's and the last step's activation
            size = sum(e.numel() for e in parts)
            tmp[("ga", q)], tmp[("gb", q)] = off, off + size
            off += 2 * size
        for j, nnz in enumerate(self.cut.n_shared):
            tmp[("h", j)] = off
            off += nnz
        n_tmp = off
        rec_off, r = {}, 0
        for k in self.records:
            rec_off[k] = r
            r += step.nnz_out(k)
        n_rec = r

        def in_ptr(i):
            if i == self.i_t:
                return "&t"
            if i in slot:
                return f"x[{slot[i]}]"
            return f"p[{cslot[i]}]"

        lines = []
        a = lines.append
        if self.mode == "fast":
            a(h.source("fast_passes.c"))
            for mb in sorted({p[1].numel() for p in acts if len(p) == 2}):
                a(h.source("fast_kron_passes.c.in").replace("@M@", str(mb)))
        a(f"CASADI_SYMBOL_EXPORT int {name}_run(casadi_int n_steps, casadi_real t0, "
          "casadi_real h, casadi_real** x, const casadi_real** p, casadi_real* rec, "
          "casadi_int* applied) {")
        a("  casadi_int sz_arg, sz_res, sz_iw, sz_w, a2, r2, i2, w2, k, i, r;")
        a("  const casadi_real** arg; casadi_real** res; casadi_int* iw;")
        a("  casadi_real *w, *tmp, *W; const casadi_real *c, *g; casadi_real t, rate;")
        a("  int flag = 0;")
        a(f"  {name}_pre_work(&sz_arg, &sz_res, &sz_iw, &sz_w);")
        a(f"  {name}_post_work(&a2, &r2, &i2, &w2);")
        a("  if (a2 > sz_arg) sz_arg = a2;")
        a("  if (r2 > sz_res) sz_res = r2;")
        a("  if (i2 > sz_iw) sz_iw = i2;")
        a("  if (w2 > sz_w) sz_w = w2;")
        if self.cut.deferred:
            a(f"  {name}_pre_a_work(&a2, &r2, &i2, &w2);")
            a("  if (a2 > sz_arg) sz_arg = a2;")
            a("  if (r2 > sz_res) sz_res = r2;")
            a("  if (i2 > sz_iw) sz_iw = i2;")
            a("  if (w2 > sz_w) sz_w = w2;")
        a("  arg = (const casadi_real**) malloc(sizeof(casadi_real*) * (sz_arg + 1));")
        a("  res = (casadi_real**) malloc(sizeof(casadi_real*) * (sz_res + 1));")
        a("  iw = (casadi_int*) malloc(sizeof(casadi_int) * (sz_iw + 1));")
        a("  w = (casadi_real*) malloc(sizeof(casadi_real) * (sz_w + 1));")
        a(f"  tmp = (casadi_real*) malloc(sizeof(casadi_real) * {n_tmp + 1});")
        a("  if (!arg || !res || !iw || !w || !tmp) flag = 2;")
        if self.cut.deferred:
            nd, na = len(self.cut.deferred), len(acts)
            a(f"  casadi_real *gcur[{na}], *gprev[{na}], *gsw; int pend[{nd}] = {{0}};")
            for q in range(na):
                a(f"  if (tmp) {{ gcur[{q}] = tmp + {tmp[('ga', q)]}; "
                  f"gprev[{q}] = tmp + {tmp[('gb', q)]}; }}")
        a("  for (k = 0; k < n_steps && !flag; ++k) {")
        a("    t = t0 + k * h;")
        for i in range(n_in):
            a(f"    arg[{i}] = {in_ptr(i)};")
        if self.cut.deferred:
            r = 0
            for q, parts in enumerate(acts):
                at = 0
                for e in parts:
                    a(f"    res[{r}] = gcur[{q}] + {at};")
                    r, at = r + 1, at + e.numel()
            for j in range(len(self.cut.n_shared)):
                a(f"    res[{r + j}] = tmp + {tmp[('h', j)]};")
            a(f"    if ({name}_pre_a(arg, res, iw, w, 0)) {{ flag = 1; break; }}")
            for d, (k, j) in enumerate(self._deferred_slots()):
                i, q, rc = self.cut.weights[j][0], self.cut.act_of[k], tmp[("rc", k)]
                a(f"    {self._pass_call(q, 'fused', f'x[{slot[i]}]')}, pend[{d}], "
                  f"tmp[{rc}], tmp[{rc + 1}], tmp + {tmp[('y', k)]});")
                a(f"    arg[{n_in + d}] = tmp + {tmp[('y', k)]};")
            needed = [q for q in range(na) if self.cut.act_needed[q]]
            for r, q in enumerate(needed):
                a(f"    arg[{n_in + nd + r}] = gcur[{q}];")
            for j in range(len(self.cut.n_shared)):
                a(f"    arg[{n_in + nd + len(needed) + j}] = tmp + {tmp[('h', j)]};")
        ro = 0
        for part, k in self.cut.pre_parts:
            a(f"    res[{ro}] = tmp + {tmp[(part, k)]};")
            ro += 1
        for k in self.cut.small:
            a(f"    res[{ro}] = tmp + {tmp[('s', k)]};")
            ro += 1
        for k in self.cut.pre_rec:
            a(f"    res[{ro}] = rec ? rec + k * {n_rec} + {rec_off[k]} : 0;")
            ro += 1
        a(f"    if ({name}_pre(arg, res, iw, w, 0)) {{ flag = 1; break; }}")
        deferred = dict(self._deferred_slots())
        for j, (i, k) in enumerate(self.cut.weights):
            m, n = step.size1_out(k), step.size2_out(k)
            if k in deferred:  # applied in the next product's pass (or after the loop)
                d, rc = list(deferred).index(k), tmp[("rc", k)]
                a(f"    rate = tmp[{tmp[('rate', k)]}]; c = tmp + {tmp[('c', k)]};")
                a(f"    tmp[{rc}] = rate * c[0]; tmp[{rc + 1}] = rate * c[1];")
                a(f"    pend[{d}] = c[0] != 0 || c[1] != 0;")
                a(f"    if (pend[{d}]) ++applied[{j}];")
                continue
            a(f"    rate = tmp[{tmp[('rate', k)]}]; c = tmp + {tmp[('c', k)]}; "
              f"g = tmp + {tmp[('g', k)]}; W = x[{slot[i]}];")
            if m == 2 and self.mode == "fast":  # (rate c) g^T, two rows per lane pair
                a("    if (c[0] != 0 || c[1] != 0) {")
                a(f"      symmotor_rank1_2(W, g, {n}, rate * c[0], rate * c[1]);")
                a(f"      ++applied[{j}];")
                a("    }")
            elif m <= 4:  # factors in registers: W cannot alias them, the loop vectorises
                cs = [f"c{r}" for r in range(m)]
                a("    {")
                a("      const casadi_real " + ", ".join(f"{v} = c[{r}]" for r, v in
                                                      enumerate(cs)) + ";")
                a("      if (" + " || ".join(f"{v} != 0" for v in cs) + ") {")
                a("        casadi_real* __restrict Wr = W;")
                a("        const casadi_real* __restrict gr = g;")
                a(f"        for (i = 0; i < {n}; ++i) {{")
                for r, v in enumerate(cs):
                    a(f"          Wr[{r} + i * {m}] += rate * ({v} * gr[i]);")
                a("        }")
                a(f"        ++applied[{j}];")
                a("      }")
                a("    }")
            else:
                a(f"    for (r = 0; r < {m} && c[r] == 0; ++r) {{}}")
                a(f"    if (r < {m}) {{")
                a(f"      for (i = 0; i < {n}; ++i) for (r = 0; r < {m}; ++r) "
                  f"W[r + i * {m}] += rate * (c[r] * g[i]);")
                a(f"      ++applied[{j}];")
                a("    }")
        for i in range(n_in):
            a(f"    arg[{i}] = {in_ptr(i)};")
        in_place = {k for _, k in self.cut.weights}
        for q, k in enumerate(self.cut.cut_keys):
            ptr = f"x[{slot[out_state[k]]}]" if k in in_place else f"tmp + {tmp[('s', k)]}"
            a(f"    arg[{n_in + q}] = {ptr};")
        for q, k in enumerate(self.cut.post_out):
            if k in out_state:
                a(f"    res[{q}] = tmp + {tmp[('s', k)]};")
            else:
                a(f"    res[{q}] = rec ? rec + k * {n_rec} + {rec_off[k]} : 0;")
        a(f"    if ({name}_post(arg, res, iw, w, 0)) {{ flag = 1; break; }}")
        for k in self.cut.small + [k for k in self.cut.post_out if k in out_state]:
            nnz = step.nnz_out(k)
            if nnz:
                a(f"    memcpy(x[{slot[out_state[k]]}], tmp + {tmp[('s', k)]}, "
                  f"{nnz} * sizeof(casadi_real));")
        if self.cut.deferred:
            for q in range(na):
                a(f"    gsw = gcur[{q}]; gcur[{q}] = gprev[{q}]; gprev[{q}] = gsw;")
        a("  }")
        for d, (k, j) in enumerate(self._deferred_slots()):  # the last step's updates
            i, q, rc = self.cut.weights[j][0], self.cut.act_of[k], tmp[("rc", k)]
            a(f"  if (!flag && pend[{d}]) {self._pass_call(q, 'rank1', f'x[{slot[i]}]')}, "
              f"tmp[{rc}], tmp[{rc + 1}]);")
        a("  free(arg); free(res); free(iw); free(w); free(tmp);")
        a("  return flag;")
        a("}")
        a(f"CASADI_SYMBOL_EXPORT void {name}_run_batch(casadi_int B, casadi_int nx, "
          "casadi_int np, casadi_int n_steps, casadi_real t0, casadi_real h, casadi_real** x, "
          "const casadi_real** p, casadi_real** rec, casadi_int* applied, int* flags) {")
        a("  casadi_int b;  /* independent chains, one after the other */")
        a("  for (b = 0; b < B; ++b)")
        a(f"    flags[b] = {name}_run(n_steps, t0, h, x + b * nx, p + b * np, rec[b], "
          f"applied + b * {max(len(self.cut.weights), 1)});")
        a("}")
        self.n_rec = n_rec
        return "\n".join(lines) + "\n"

    def _pass_call(self, q, kind, W):
        """The start of a call of the driver's ``kind`` ("fused" or "rank1") pass over the
        2-row weight ``W`` with activation ``q``: its pointer arguments (open parenthesis;
        the caller adds the rest)."""
        parts = self.cut.act_parts[q]
        if len(parts) == 1:
            n = parts[0].numel()
            g = f"gprev[{q}]" + (f", gcur[{q}]" if kind == "fused" else "")
            return f"symmotor_{kind}_2({W}, {g}, {n}"
        ma, mb = parts[0].numel(), parts[1].numel()
        g = f"gprev[{q}], gprev[{q}] + {ma}" + (
            f", gcur[{q}], gcur[{q}] + {ma}" if kind == "fused" else "")
        return f"symmotor_{kind}_kron2_{mb}({W}, {g}, {ma}"

    def _deferred_slots(self):
        """``[(output index, position in weights)]`` of the deferred updates."""
        pos = {k: j for j, (_, k) in enumerate(self.cut.weights)}
        return [(k, pos[k]) for k in self.cut.deferred]

    def _compile(self, flags, verbose):
        """Build (or find in the cache) the library of ``pre``, ``post``, ``pre_a`` and the
        driver; sets :attr:`cache_key`."""
        if not jit_available():
            raise RuntimeError("InplaceKernel needs a C compiler (see jit_available)")
        base = self.step.name()
        h = helpers()
        driver = self._driver(base, h)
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
