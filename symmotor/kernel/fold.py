"""The fold kernel: a step Function folded over the samples of an online pass in one C
loop.

Guarantees
----------
:class:`FoldKernel` calls CasADi's generated C of the step itself once per sample, with
the reference helpers and the flags of :func:`symmotor.kernel.build.compiled`: its results
are bit-identical to the step called sample by sample. Only the loop (two alternating
state buffers, row ``k`` of the sample and output arrays, a check for non-finite state
every ``check_every`` samples) is written in C.
"""
from __future__ import annotations

import ctypes

import casadi as ca
import numpy as np

from symmotor.kernel.build import generated_library, jit_available
from symmotor.kernel.helpers import helpers

__all__ = ["FoldKernel"]


class FoldKernel:
    """A step Function folded over the samples of an online pass in one C loop.

    The step has signature ``(state.., sample.., param..) -> (state_next.., out..)`` (the
    leading ``n_state`` inputs and outputs are the accumulated weights, of equal shape).
    CasADi's generated C of the step itself is called once per sample by a small driver
    that alternates two state buffers, points the sample inputs and per-sample outputs at
    row ``k`` of their arrays, and checks the state for non-finite numbers every
    ``check_every`` samples. The step's arithmetic is CasADi's, compiled with the flags of
    :func:`~symmotor.kernel.build.compiled` (results identical to the step called sample
    by sample); only the loop is written in C.

    Parameters
    ----------
    step : casadi.Function
        Per-sample update (SX or MX; code-generatable; dense inputs and outputs).
    n_state : int
        Number of accumulated inputs/outputs (leading).
    n_sample : int
        Number of per-sample inputs after the state; the rest are params.
    flags : tuple of str
        gcc flags (default those of :func:`~symmotor.kernel.build.compiled`).
    verbose : bool
        Report the build on stderr.

    Raises
    ------
    RuntimeError
        Without a C compiler (see :func:`~symmotor.kernel.build.jit_available`).
    ValueError
        If an input or output is not dense, or a state output's shape differs from its
        input's.

    Examples
    --------
    >>> import casadi as ca, numpy as np
    >>> w, x = ca.SX.sym("w"), ca.SX.sym("x")
    >>> f = ca.Function("acc", [w, x], [w + x, 2 * w])
    >>> (w_end,), (y,), bad = FoldKernel(f, 1, 1)([0.0], [np.arange(4.0)], [])
    >>> float(w_end[0, 0]), y.ravel().tolist(), bad
    (6.0, [0.0, 0.0, 2.0, 6.0], None)
    """

    def __init__(self, step: ca.Function, n_state, n_sample, flags=("-O2",), verbose=False):
        if not jit_available():
            raise RuntimeError("FoldKernel needs a C compiler (see jit_available)")
        self.step, self.n_state, self.n_sample = step, int(n_state), int(n_sample)
        name = step.name()
        for i in range(step.n_in()):
            if not step.sparsity_in(i).is_dense():
                raise ValueError(f"{name}: input {step.name_in(i)} is not dense")
        for k in range(step.n_out()):
            if not step.sparsity_out(k).is_dense():
                raise ValueError(f"{name}: output {step.name_out(k)} is not dense")
        for i in range(self.n_state):
            if step.size_in(i) != step.size_out(i):
                raise ValueError(f"{name}: state input {i} has shape {step.size_in(i)} but "
                                 f"output {i} {step.size_out(i)}")
        self.flags = tuple(flags)
        driver = self._driver(name)
        h = helpers()
        so, _ = generated_library(
            f"{name}_fold", [step], step.serialize().encode() + driver.encode()
            + " ".join(self.flags).encode() + ca.__version__.encode()
            + ("helpers-" + h.digest).encode(),
            lambda text: ("#include <stdlib.h>\n#include <math.h>\n" + h.tuned(text)
                          + "\n" + driver), self.flags, f"{name} fold", verbose)
        self._lib = ctypes.CDLL(str(so))
        fn = getattr(self._lib, f"{name}_fold")
        P = ctypes.POINTER(ctypes.c_double)
        fn.argtypes = [ctypes.c_longlong, ctypes.c_longlong, ctypes.POINTER(P),
                       ctypes.POINTER(P), ctypes.POINTER(P), ctypes.POINTER(P),
                       ctypes.POINTER(P)]
        fn.restype = ctypes.c_longlong
        self._run = fn

    def _driver(self, name):
        f, ns, nx = self.step, self.n_state, self.n_sample
        sizes = [f.numel_in(i) for i in range(ns)]
        offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        lines = []
        a = lines.append
        a(f"CASADI_SYMBOL_EXPORT long long {name}_fold(long long n, long long check_every, "
          "casadi_real** s_in, const casadi_real** x, const casadi_real** p, "
          "casadi_real** s_out, casadi_real** y) {")
        a("  casadi_int sz_arg, sz_res, sz_iw, sz_w, i;")
        a("  long long k, bad = 0;")
        a("  const casadi_real** arg; casadi_real** res; casadi_int* iw;")
        a("  casadi_real *w, *buf, *cur, *nxt, *sw;")
        a(f"  {name}_work(&sz_arg, &sz_res, &sz_iw, &sz_w);")
        a("  arg = (const casadi_real**) malloc(sizeof(casadi_real*) * (sz_arg + 1));")
        a("  res = (casadi_real**) malloc(sizeof(casadi_real*) * (sz_res + 1));")
        a("  iw = (casadi_int*) malloc(sizeof(casadi_int) * (sz_iw + 1));")
        a("  w = (casadi_real*) malloc(sizeof(casadi_real) * (sz_w + 1));")
        a(f"  buf = (casadi_real*) malloc(sizeof(casadi_real) * {2 * offs[-1] + 1});")
        a("  if (!arg || !res || !iw || !w || !buf) { bad = -1; goto done; }")
        a(f"  cur = buf; nxt = buf + {offs[-1]};")
        for i in range(ns):
            a(f"  memcpy(cur + {offs[i]}, s_in[{i}], {sizes[i]} * sizeof(casadi_real));")
        a("  for (k = 0; k < n; ++k) {")
        for i in range(ns):
            a(f"    arg[{i}] = cur + {offs[i]}; res[{i}] = nxt + {offs[i]};")
        for j in range(nx):
            a(f"    arg[{ns + j}] = x[{j}] + k * {f.numel_in(ns + j)};")
        for j in range(f.n_in() - ns - nx):
            a(f"    arg[{ns + nx + j}] = p[{j}];")
        for j in range(f.n_out() - ns):
            a(f"    res[{ns + j}] = y[{j}] + k * {f.numel_out(ns + j)};")
        a(f"    if ({name}(arg, res, iw, w, 0)) {{ bad = -2; goto done; }}")
        a("    sw = cur; cur = nxt; nxt = sw;")
        a("    if ((k + 1) % check_every == 0 || k + 1 == n) {")
        a(f"      for (i = 0; i < {offs[-1]}; ++i) if (!isfinite(cur[i])) break;")
        a(f"      if (i < {offs[-1]}) {{ bad = 1 + k / check_every; goto done; }}")
        a("    }")
        a("  }")
        for i in range(ns):
            a(f"  memcpy(s_out[{i}], cur + {offs[i]}, {sizes[i]} * sizeof(casadi_real));")
        a("done:")
        a("  free(arg); free(res); free(iw); free(w); free(buf);")
        a("  return bad;")
        a("}")
        return "\n".join(lines) + "\n"

    def __call__(self, state, samples, params, check_every=1024):
        """Fold the step over the samples.

        Parameters
        ----------
        state : sequence of ndarray
            Initial state, each of the step's input shape.
        samples : sequence of ndarray
            Per-sample inputs, (N, numel) each, row ``k`` the column-major data of
            sample ``k``.
        params : sequence of ndarray
            Inputs shared by every sample, each of the step's input shape.
        check_every : int
            Samples between checks of the state for non-finite numbers.

        Returns
        -------
        state : list of ndarray
            Final state, each of its input's shape (``None`` entries if the check
            failed).
        outs : list of ndarray
            Per-sample outputs, (N, numel) each (filled up to the failing block).
        bad : int or None
            ``None``, or the index of the first block of ``check_every`` samples after
            which the state was non-finite.
        """
        f, ns, nx = self.step, self.n_state, self.n_sample
        n = len(samples[0]) if samples else 0
        P = ctypes.POINTER(ctypes.c_double)

        s_in = [np.asarray(s, float).reshape(f.size_in(i)).ravel(order="F")
                for i, s in enumerate(state)]
        xs = [np.ascontiguousarray(np.asarray(x, float).reshape(n, f.numel_in(ns + j)))
              for j, x in enumerate(samples)]
        ps = [np.asarray(p, float).ravel(order="F") for p in params]
        s_out = [np.empty_like(s) for s in s_in]
        ys = [np.zeros((n, f.numel_out(ns + j))) for j in range(f.n_out() - ns)]

        def arr(lst):
            return (P * max(len(lst), 1))(*[a.ctypes.data_as(P) for a in lst])
        bad = self._run(n, max(1, int(check_every)), arr(s_in), arr(xs), arr(ps),
                        arr(s_out), arr(ys))
        if bad < 0:
            raise RuntimeError(f"{f.name()} fold failed (code {bad})")
        if bad:
            return [None] * ns, ys, int(bad) - 1
        return ([np.ascontiguousarray(s.reshape(f.size_in(i), order="F"))
                 for i, s in enumerate(s_out)], ys, None)
