"""Code generation, isolated in one place: C from CasADi Functions, compiled and cached.

:func:`compiled` turns a ``casadi.Function`` into a compiled ``casadi.external`` with the
same signature. The shared object is cached under ``$SYMMOTOR_CACHE`` (default
``~/.cache/symmotor``) keyed by a hash of the serialised function and the flags, so a
function is compiled once per machine. Without a C compiler, or with
``SYMMOTOR_NO_JIT=1``, the interpreted function is returned unchanged. Builds run inside
the cache folder (so the final rename is atomic whatever ``TMPDIR`` is) under a lock file
per library; ``NAME.so.json`` beside each library records its size and sha256, checked
before every load, and a library that fails the check is rebuilt (one line on stderr).

Two things make the generated code fast without changing a single result bit:

- :func:`tuned_helpers` replaces CasADi's generic dense helpers (``casadi_mtimes_dense``,
  ``casadi_copy``, ``casadi_clear``) with versions that do the same floating-point
  operations in the same order but keep accumulators in registers and copy with
  ``memcpy``: the generic triple loop stores every partial sum to memory, so a 2 x 4096
  matrix-vector product ran at one multiply-add per store-to-load round trip.
- :class:`InplaceKernel` runs a step function ``(state..., t, consts...) -> (state'...,
  records...)`` for many steps in one C loop with the network weights updated where they
  lie. It is built from the step Function itself: the step is inlined, every state output
  of the form ``W + rate * (c g^T)`` (what :func:`symmotor.networks.rbf.online_update` builds) is
  recognised, and the graph is cut in two CasADi Functions - ``pre`` (everything computed
  from the old state, including the factors ``rate, c, g``) and ``post`` (outputs that
  read the updated weights, such as the RK4 arm step) - with the updated weights
  substituted by symbols (``casadi.graph_substitute``). A generated C driver calls
  ``pre``, applies ``W += rate * (c g^T)`` in place (skipped when ``c = 0``: boundary
  layers, zero responsibility, frozen learning), calls ``post`` and commits the small
  state. No equation is written in C; only the rank-one update, the operation the step
  itself performs elementwise, is.

The kernel has two modes. ``mode="reference"`` (the above, ``-O2 -ffp-contract=off``)
is bit-identical to the interpreted step; its matrix-vector products are latency-bound,
one multiply-add per add latency, because CasADi's summation order is kept.
``mode="fast"`` is generated from the same step Function:

- a 2-row weight that ``post`` does not read and ``pre`` reads only through one product
  ``W g`` with its own update's activation (the forward nets) is updated lazily: step
  k's update is applied in the pass over ``W`` that forms step k+1's product, so ``W`` is
  read and written once per step (:meth:`InplaceKernel._deferrable`). ``pre`` is cut at
  those products: ``pre_a`` computes the activations, the driver the products, ``pre`` the
  rest, taking what ``pre_a`` computed on the way instead of computing it again;
- such an activation ``kron(a, b)`` that nothing else reads is passed as its two factors,
  and the pass forms ``g = a_p b_r`` where it needs it: the activation vector is never
  written;
- the matrix product helper sums over eight vector accumulators (``__builtin_shuffle``
  pairs each column of a 2 x n matrix with its input), Kronecker products of vectors are
  vector stores, the other 2-row rank-one updates are vector loops on ``(rate c) g^T``,
  an activation vector shared by several weight updates is copied once, and ``exp`` runs
  through glibc's vector math library when gcc links it (:func:`vector_math`), once per
  activation over all its factors' Gaussians (:func:`_batched_exp`);
- each driver loop is one C function called for every weight, so that identical modules
  stay identical (two inlined copies could be compiled with different sums);
- the library is compiled with :data:`FAST_FLAGS` (reassociation, fused multiply-adds, no
  errno, and ``-fno-semantic-interposition``, so that calls between the generated
  functions of the shared library are direct and can be inlined, not made through its
  procedure linkage table) plus ``-march`` of this machine when gcc accepts it
  (:func:`native_arch`; the portable baseline otherwise).

Results differ from the reference in the last bits; updates with ``c = 0`` are still
skipped. The mode, flags and processor are part of the cache key.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from symmotor.util.io import file_lock, write_atomic

__all__ = ["compiled", "cache_dir", "jit_available", "tuned_helpers", "InplaceKernel",
           "inplace_kernel", "kernel_flags", "native_arch", "KERNEL_MODES",
           "REFERENCE_FLAGS", "FAST_FLAGS", "FAST_PREAMBLE", "HELPERS_VERSION",
           "compiled_c", "step_work", "FoldKernel", "kernel_mode", "vector_math"]

#: Kernel modes of :class:`InplaceKernel`: ``"reference"`` (bit-identical to the
#: interpreted step) and ``"fast"`` (reassociated, vectorised sums).
KERNEL_MODES = ("reference", "fast")


def kernel_mode():
    """The kernel mode the controller's reaches use by default: ``$SYMMOTOR_KERNEL``
    (``"fast"`` or ``"reference"``), ``"fast"`` when unset.

    ``"fast"`` agrees with the reference to the reported digits (within 1e-9 m of hand
    position over the benchmark's reaches) but its low bits depend on the processor's
    vector width; ``SYMMOTOR_KERNEL=reference`` gives the interpreted step's numbers bit
    for bit on every machine.

    Raises
    ------
    ValueError
        If ``$SYMMOTOR_KERNEL`` is set to anything else (naming the value).
    """
    mode = os.environ.get("SYMMOTOR_KERNEL", "fast")
    if mode not in KERNEL_MODES:
        raise ValueError(f"SYMMOTOR_KERNEL={mode!r} must be one of {KERNEL_MODES}")
    return mode


#: gcc flags of the reference kernel: CasADi's arithmetic, operation by operation.
REFERENCE_FLAGS = ("-O2", "-ffp-contract=off", "-fvect-cost-model=dynamic")

#: gcc flags of the fast kernel (``-march=native`` is added when gcc accepts it): sums
#: may be reassociated and multiply-adds fused; no ``-ffinite-math-only``, so NaN and
#: infinity still propagate to the divergence checks.
FAST_FLAGS = ("-O3", "-fno-math-errno", "-fassociative-math", "-fno-signed-zeros",
              "-fno-trapping-math", "-ffp-contract=fast", "-fno-semantic-interposition",
              "-Wno-psabi")

_NATIVE = {}


def cache_dir():
    """Folder of compiled objects."""
    return Path(os.environ.get("SYMMOTOR_CACHE", Path.home() / ".cache" / "symmotor"))


def jit_available():
    """True when a C compiler is on PATH and JIT is not disabled."""
    return os.environ.get("SYMMOTOR_NO_JIT") != "1" and shutil.which("gcc") is not None


def compiled(f: ca.Function, flags=("-O2",), verbose=False, tuned=True):
    """Compiled twin of ``f`` (cached), or ``f`` itself when no compiler is available.

    Parameters
    ----------
    f : casadi.Function
        Function to compile (SX or MX; must be code-generatable).
    flags : tuple of str
        Extra gcc flags.
    verbose : bool
        Report compilation time on stderr.
    tuned : bool
        Rewrite CasADi's dense helpers with :func:`tuned_helpers` (same results, bit for
        bit; faster).
    """
    if not jit_available():
        return f
    tag = (HELPERS_VERSION if tuned else "").encode()
    so, _ = _generated_library(
        f.name(), [f], f.serialize().encode() + " ".join(flags).encode()
        + ca.__version__.encode() + tag, tuned_helpers if tuned else (lambda text: text),
        flags, f.name(), verbose)
    return ca.external(f.name(), str(so))


def native_arch():
    """The processor ``gcc -march=native`` resolves to on this machine (for example
    ``"skylake-avx512"``), or ``None`` when gcc refuses the flag (the fast kernel then
    builds for the portable baseline). Part of the fast kernel's cache key, so a cache
    folder shared between different machines never loads a library built for another
    processor."""
    if "arch" not in _NATIVE:
        arch = None
        try:
            res = subprocess.run(["gcc", "-march=native", "-Q", "--help=target"],
                                 capture_output=True, text=True, timeout=60)
            if res.returncode == 0:
                m = re.search(r"^\s*-march=\s*(\S+)", res.stdout, flags=re.M)
                arch = m.group(1) if m else "native"
        except (OSError, subprocess.SubprocessError):
            arch = None
        _NATIVE["arch"] = arch
    return _NATIVE["arch"]


#: Declaration that lets gcc call glibc's vector ``exp`` (libmvec) in the fast kernel's
#: loops over activation vectors (``SYMMOTOR_MVEC`` is defined by :func:`kernel_flags`
#: when :func:`vector_math` finds libmvec).
_MVEC_DECL = r"""#include <math.h>
extern double exp(double) __attribute__((simd("notinbranch")));
"""


def vector_math():
    """True when gcc links a loop of ``exp`` against glibc's vector math library
    (``-lmvec``, x86-64 glibc 2.22 or later): the fast kernel then evaluates the Gaussians
    of its activation vectors several at a time (results within a few units in the last
    place of the scalar ``exp``). Probed once per process by compiling and linking a
    small library."""
    if "mvec" not in _NATIVE:
        ok = False
        try:
            with tempfile.TemporaryDirectory() as tmp:
                src = Path(tmp) / "probe.c"
                src.write_text(_MVEC_DECL + "void probe(double* x, int n) { int i; "
                               "for (i = 0; i < n; ++i) x[i] = exp(x[i]); }\n")
                res = subprocess.run(["gcc", "-shared", "-fPIC", *FAST_FLAGS,
                                      *(("-march=" + native_arch(),) if native_arch() else ()),
                                      "-o", str(Path(tmp) / "probe.so"), str(src), "-lmvec",
                                      "-lm"], capture_output=True, text=True, timeout=60)
                ok = res.returncode == 0
        except (OSError, subprocess.SubprocessError):
            ok = False
        _NATIVE["mvec"] = ok
    return _NATIVE["mvec"]


def kernel_flags(mode):
    """gcc flags of an :class:`InplaceKernel` in ``mode`` (one of :data:`KERNEL_MODES`).

    Parameters
    ----------
    mode : str
        ``"reference"`` or ``"fast"``.

    Examples
    --------
    >>> kernel_flags("reference")
    ('-O2', '-ffp-contract=off', '-fvect-cost-model=dynamic')
    """
    if mode == "reference":
        return REFERENCE_FLAGS
    if mode == "fast":
        arch = native_arch() if jit_available() else None
        mvec = jit_available() and vector_math()
        return (FAST_FLAGS + ((f"-march={arch}",) if arch else ())
                + (("-DSYMMOTOR_MVEC", "-lmvec") if mvec else ()))
    raise ValueError(f"kernel mode must be one of {KERNEL_MODES}, not {mode!r}")


def compiled_c(name, source, flags=None, verbose=False):
    """A C ``source`` compiled (cached like :func:`compiled`) and loaded with ctypes.

    Parameters
    ----------
    name : str
        Library name (the cache key adds a hash of ``source`` and ``flags``).
    source : str
        C source; :data:`FAST_PREAMBLE`'s vector types are available when it is included.
    flags : tuple of str, optional
        gcc flags; default those of the fast kernel (:func:`kernel_flags`).
    verbose : bool
        Report the build on stderr.
    """
    if not jit_available():
        raise RuntimeError("compiled_c needs a C compiler (see jit_available)")
    flags = tuple(kernel_flags("fast") if flags is None else flags)
    key = hashlib.sha256(source.encode() + " ".join(flags).encode()).hexdigest()[:20]
    so = cache_dir() / f"{name}_{key}.so"

    def write(tmp):
        path = Path(tmp) / f"{name}_{key}.c"
        path.write_text(source)
        return path
    _build(so, write, flags, name, verbose)
    return ctypes.CDLL(str(so))


def _digest(path):
    """``(size, sha256)`` of the file at ``path``."""
    h, size = hashlib.sha256(), 0
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
            size += len(block)
    return size, h.hexdigest()


def _sidecar(so):
    """Path of the checksum file written beside ``so`` after a successful build."""
    return so.with_name(so.name + ".json")


def _damage(so):
    """``None`` when ``so`` matches its checksum file, else why not (``"missing"`` when
    there is no library at all)."""
    if not so.exists():
        return "missing"
    try:
        rec = json.loads(_sidecar(so).read_text())
        size, digest = int(rec["size"]), str(rec["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        return "unverified (no valid checksum file)"
    actual = so.stat().st_size
    if actual != size:
        return f"damaged (size {actual}, expected {size})"
    if _digest(so)[1] != digest:
        return "damaged (sha256 mismatch)"
    return None


def _build(so, source, flags, label, verbose):
    """Make sure ``so`` is a verified build: C written by ``source(folder) -> path`` and
    compiled inside the cache folder, then renamed into place (atomic, same filesystem).

    A library that fails its checksum is rebuilt with a one-line message on stderr. The
    check and the build run under a lock file per library, so concurrent processes build it
    once and never load a part.
    """
    if _damage(so) is None:  # fast path, no lock
        return
    so.parent.mkdir(parents=True, exist_ok=True)
    with file_lock(so.with_name(so.name + ".lock")):
        why = _damage(so)
        if why is None:  # built by another process while we waited
            return
        if why != "missing":
            print(f"symmotor: cached library {so} is {why}; rebuilding", file=sys.stderr)
        tmp = tempfile.mkdtemp(dir=so.parent, prefix=f".build-{so.stem}-")
        try:
            src = source(tmp)
            tmp_so = Path(tmp) / so.name
            libs = [f for f in flags if f.startswith("-l")]  # after the source
            cmd = ["gcc", "-shared", "-fPIC", *[f for f in flags if f not in libs], "-o",
                   str(tmp_so), str(src), *libs, "-lm"]
            t0 = time.time()
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                raise RuntimeError(f"compiling {label} failed: {res.stderr[:2000]}")
            if verbose:
                print(f"compiled {label} in {time.time() - t0:.1f} s", file=sys.stderr)
            size, digest = _digest(tmp_so)
            os.replace(tmp_so, so)
            write_atomic(_sidecar(so), json.dumps({"size": size, "sha256": digest}) + "\n")
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


def _generated_library(stem, functions, key_bytes, finish, flags, label, verbose):
    """``(so, key)``: the cached library ``cache_dir()/<stem>_<key>.so`` of CasADi's C for
    ``functions`` (one generated file, its text passed through ``finish`` before it is
    compiled), ``key`` the first 20 hex digits of the sha256 of ``key_bytes``; built by
    :func:`_build` when missing or damaged."""
    key = hashlib.sha256(key_bytes).hexdigest()[:20]
    so = cache_dir() / f"{stem}_{key}.so"

    def source(tmp):
        cname = f"{stem}_{key}.c"
        cg = ca.CodeGenerator(cname, {"with_header": False})
        for f in functions:
            cg.add(f)
        cg.generate(tmp + os.sep)
        path = Path(tmp) / cname
        path.write_text(finish(path.read_text()))
        return path
    _build(so, source, flags, label, verbose)
    return so, key


# -- helpers with the same arithmetic, in registers ------------------------------------
_MTIMES_DENSE = r"""void casadi_mtimes_dense(const casadi_real* x, casadi_int nrow_x, casadi_int ncol_x,
    const casadi_real* y, casadi_int ncol_y, casadi_real* z, casadi_int tr) {
  /* symmotor: CasADi's loop order and summation order, accumulators in registers. */
  casadi_int i, j, k;
  casadi_real a0, a1;
  const casadi_real* yy;
  if (tr) {
    for (i=0; i<ncol_y; ++i) {
      for (j=0; j<ncol_x; ++j) {
        a0 = z[j + i*ncol_x];
        for (k=0; k<nrow_x; ++k) a0 += x[k + j*nrow_x] * y[k + i*nrow_x];
        z[j + i*ncol_x] = a0;
      }
    }
  } else if (nrow_x == 2) {
    for (i=0; i<ncol_y; ++i) {
      a0 = z[i*2];
      a1 = z[1 + i*2];
      yy = y + i*ncol_x;
      for (k=0; k<ncol_x; ++k) {
        a0 += x[2*k] * yy[k];
        a1 += x[1 + 2*k] * yy[k];
      }
      z[i*2] = a0;
      z[1 + i*2] = a1;
    }
  } else {
    for (i=0; i<ncol_y; ++i) {
      for (j=0; j<nrow_x; ++j) {
        a0 = z[j + i*nrow_x];
        for (k=0; k<ncol_x; ++k) a0 += x[j + k*nrow_x] * y[k + i*ncol_x];
        z[j + i*nrow_x] = a0;
      }
    }
  }
}"""

#: Vector types of the fast kernel's helpers (``symmotor_vd``: ``SYMMOTOR_LANES`` doubles,
#: 8 with AVX-512, else 4) and an unaligned load ``SYMMOTOR_LD``.
FAST_PREAMBLE = r"""#define SYMMOTOR_LD(v, p) memcpy(&(v), (p), sizeof(v))
#ifdef SYMMOTOR_MVEC
""" + _MVEC_DECL + r"""#endif
#if defined(__AVX512F__)
#define SYMMOTOR_LANES 8
typedef double symmotor_vd __attribute__((vector_size(64)));
typedef long long symmotor_vi __attribute__((vector_size(64)));
#define SYMMOTOR_LO {0, 0, 1, 1, 2, 2, 3, 3}
#define SYMMOTOR_HI {4, 4, 5, 5, 6, 6, 7, 7}
#else
#define SYMMOTOR_LANES 4
typedef double symmotor_vd __attribute__((vector_size(32)));
typedef long long symmotor_vi __attribute__((vector_size(32)));
#define SYMMOTOR_LO {0, 0, 1, 1}
#define SYMMOTOR_HI {2, 2, 3, 3}
#endif
"""

_MTIMES_DENSE_FAST = r"""void casadi_mtimes_dense(const casadi_real* x, casadi_int nrow_x, casadi_int ncol_x,
    const casadi_real* y, casadi_int ncol_y, casadi_real* z, casadi_int tr) {
  /* symmotor fast: the same products, sums reassociated over several vector
     accumulators (not bit-identical to CasADi's order). */
  const casadi_int L = SYMMOTOR_LANES;
  casadi_int i, j, k, l;
  casadi_real a0, a1;
  const casadi_real *yy, *xx;
  if (tr) {
    for (i=0; i<ncol_y; ++i) {
      yy = y + i*nrow_x;
      for (j=0; j<ncol_x; ++j) {
        symmotor_vd s0 = {0}, s1 = {0}, u, v;
        xx = x + j*nrow_x;
        for (k=0; k+2*L<=nrow_x; k+=2*L) {
          SYMMOTOR_LD(u, xx + k); SYMMOTOR_LD(v, yy + k); s0 += u * v;
          SYMMOTOR_LD(u, xx + k + L); SYMMOTOR_LD(v, yy + k + L); s1 += u * v;
        }
        s0 += s1;
        a0 = z[j + i*ncol_x];
        for (; k<nrow_x; ++k) a0 += xx[k] * yy[k];
        for (l=0; l<L; ++l) a0 += s0[l];
        z[j + i*ncol_x] = a0;
      }
    }
  } else if (nrow_x == 2 && ncol_x < 2*L) {  /* short rows: scalar sums */
    for (i=0; i<ncol_y; ++i) {
      yy = y + i*ncol_x;
      a0 = z[i*2];
      a1 = z[1 + i*2];
      for (k=0; k<ncol_x; ++k) {
        a0 += x[2*k] * yy[k];
        a1 += x[1 + 2*k] * yy[k];
      }
      z[i*2] = a0;
      z[1 + i*2] = a1;
    }
  } else if (nrow_x == 2) {
    const symmotor_vi lo = SYMMOTOR_LO, hi = SYMMOTOR_HI;
    for (i=0; i<ncol_y; ++i) {
      /* lanes alternate rows 0 and 1 of consecutive columns: x[2k..] times (y_k, y_k,
         y_k+1, y_k+1, ...); eight independent accumulators over 4 L columns */
      symmotor_vd s0 = {0}, s1 = {0}, s2 = {0}, s3 = {0}, s4 = {0}, s5 = {0}, s6 = {0},
                  s7 = {0}, ya, yb, u;
      yy = y + i*ncol_x;
      for (k=0; k+4*L<=ncol_x; k+=4*L) {
        xx = x + 2*k;
        SYMMOTOR_LD(ya, yy + k); SYMMOTOR_LD(yb, yy + k + L);
        SYMMOTOR_LD(u, xx); s0 += u * __builtin_shuffle(ya, lo);
        SYMMOTOR_LD(u, xx + L); s1 += u * __builtin_shuffle(ya, hi);
        SYMMOTOR_LD(u, xx + 2*L); s2 += u * __builtin_shuffle(yb, lo);
        SYMMOTOR_LD(u, xx + 3*L); s3 += u * __builtin_shuffle(yb, hi);
        SYMMOTOR_LD(ya, yy + k + 2*L); SYMMOTOR_LD(yb, yy + k + 3*L);
        SYMMOTOR_LD(u, xx + 4*L); s4 += u * __builtin_shuffle(ya, lo);
        SYMMOTOR_LD(u, xx + 5*L); s5 += u * __builtin_shuffle(ya, hi);
        SYMMOTOR_LD(u, xx + 6*L); s6 += u * __builtin_shuffle(yb, lo);
        SYMMOTOR_LD(u, xx + 7*L); s7 += u * __builtin_shuffle(yb, hi);
      }
      for (; k+L<=ncol_x; k+=L) {  /* L columns at a time */
        xx = x + 2*k;
        SYMMOTOR_LD(ya, yy + k);
        SYMMOTOR_LD(u, xx); s0 += u * __builtin_shuffle(ya, lo);
        SYMMOTOR_LD(u, xx + L); s1 += u * __builtin_shuffle(ya, hi);
      }
      s0 = ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7));
      a0 = z[i*2];
      a1 = z[1 + i*2];
      for (; k<ncol_x; ++k) {
        a0 += x[2*k] * yy[k];
        a1 += x[1 + 2*k] * yy[k];
      }
      for (l=0; l<L; l+=2) {
        a0 += s0[l];
        a1 += s0[l + 1];
      }
      z[i*2] = a0;
      z[1 + i*2] = a1;
    }
  } else {
    for (i=0; i<ncol_y; ++i) {  /* column by column: z += x[:, k] y_k, vectorises over j */
      yy = y + i*ncol_x;
      for (k=0; k<ncol_x; ++k) {
        a0 = yy[k];
        xx = x + k*nrow_x;
        for (j=0; j<nrow_x; ++j) z[j + i*nrow_x] += xx[j] * a0;
      }
    }
  }
}"""

#: The end of both Kronecker helpers: CasADi's loop for matrices, in its order.
_KRON_GENERAL = r"""  k = 0;
  for (j=0; j<nA; ++j) {
    for (s=0; s<nB; ++s) {
      for (i=0; i<mA; ++i) {
        a_val = a[j*mA + i];
        for (rr=0; rr<mB; ++rr) {
          r[k++] = a_val * b[s*mB + rr];
        }
      }
    }
  }
}"""

_KRON_DENSE = r"""void casadi_kron_dense(const casadi_real* a, casadi_int mA, casadi_int nA,
                       const casadi_real* b, casadi_int mB, casadi_int nB,
                       casadi_real* r) {
  /* symmotor: CasADi's products in CasADi's order; vectors with 2-4 rows unrolled. */
  casadi_int j, s, i, rr, k;
  casadi_real a_val, b0, b1, b2, b3;
  if (nA == 1 && nB == 1 && mB >= 2 && mB <= 4) {
    b0 = b[0]; b1 = b[1]; b2 = mB > 2 ? b[2] : 0; b3 = mB > 3 ? b[3] : 0;
    if (mB == 2) {
      for (i=0; i<mA; ++i) { a_val = a[i]; r[0] = a_val * b0; r[1] = a_val * b1; r += 2; }
    } else if (mB == 3) {
      for (i=0; i<mA; ++i) {
        a_val = a[i]; r[0] = a_val * b0; r[1] = a_val * b1; r[2] = a_val * b2; r += 3;
      }
    } else {
      for (i=0; i<mA; ++i) {
        a_val = a[i]; r[0] = a_val * b0; r[1] = a_val * b1; r[2] = a_val * b2;
        r[3] = a_val * b3; r += 4;
      }
    }
    return;
  }
""" + _KRON_GENERAL

_KRON_DENSE_FAST = r"""void casadi_kron_dense(const casadi_real* a, casadi_int mA, casadi_int nA,
                       const casadi_real* b, casadi_int mB, casadi_int nB,
                       casadi_real* r) {
  /* symmotor fast: CasADi's products (a Kronecker product has no sums, so the values
     are CasADi's), written as 4-double vector stores when both factors are vectors. */
  typedef double v4 __attribute__((vector_size(32)));
  typedef long long i4 __attribute__((vector_size(32)));
  casadi_int j, s, i, rr, k;
  casadi_real a_val;
  v4 av, bv;
  if (nA == 1 && nB == 1 && mB == 4) {
    SYMMOTOR_LD(bv, b);
    for (i=0; i<mA; ++i) { av = a[i] * bv; memcpy(r + 4*i, &av, sizeof(av)); }
    return;
  }
  if (nA == 1 && nB == 1 && mB == 3) {  /* four rows of a: three vectors */
    const v4 b0 = {b[0], b[1], b[2], b[0]}, b1 = {b[1], b[2], b[0], b[1]},
             b2 = {b[2], b[0], b[1], b[2]};
    const i4 p0 = {0, 0, 0, 1}, p1 = {1, 1, 2, 2}, p2 = {2, 3, 3, 3};
    for (i=0; i+4<=mA; i+=4) {
      SYMMOTOR_LD(av, a + i);
      bv = __builtin_shuffle(av, p0) * b0; memcpy(r + 3*i, &bv, sizeof(bv));
      bv = __builtin_shuffle(av, p1) * b1; memcpy(r + 3*i + 4, &bv, sizeof(bv));
      bv = __builtin_shuffle(av, p2) * b2; memcpy(r + 3*i + 8, &bv, sizeof(bv));
    }
    for (; i<mA; ++i) { r[3*i] = a[i] * b[0]; r[3*i+1] = a[i] * b[1]; r[3*i+2] = a[i] * b[2]; }
    return;
  }
  if (nA == 1 && nB == 1 && mB == 2) {  /* four rows of a: two vectors */
    const v4 b01 = {b[0], b[1], b[0], b[1]};
    const i4 p0 = {0, 0, 1, 1}, p1 = {2, 2, 3, 3};
    for (i=0; i+4<=mA; i+=4) {
      SYMMOTOR_LD(av, a + i);
      bv = __builtin_shuffle(av, p0) * b01; memcpy(r + 2*i, &bv, sizeof(bv));
      bv = __builtin_shuffle(av, p1) * b01; memcpy(r + 2*i + 4, &bv, sizeof(bv));
    }
    for (; i<mA; ++i) { r[2*i] = a[i] * b[0]; r[2*i+1] = a[i] * b[1]; }
    return;
  }
  if (nA == 1 && nB == 1) {  /* rows of mB: vectors of four, then the rest */
    for (i=0; i<mA; ++i) {
      a_val = a[i];
      for (rr=0; rr+4<=mB; rr+=4) {
        SYMMOTOR_LD(bv, b + rr); av = a_val * bv; memcpy(r + rr, &av, sizeof(av));
      }
      for (; rr<mB; ++rr) r[rr] = a_val * b[rr];
      r += mB;
    }
    return;
  }
""" + _KRON_GENERAL

_COPY = r"""void casadi_copy(const casadi_real* x, casadi_int n, casadi_real* y) {
  /* symmotor: memmove/memset, same values. */
  if (y && n > 0) {
    if (x) {
      if (x != y) memmove(y, x, (size_t) n * sizeof(casadi_real));
    } else {
      memset(y, 0, (size_t) n * sizeof(casadi_real));
    }
  }
}"""

_CLEAR = r"""void casadi_clear(casadi_real* x, casadi_int n) {
  /* symmotor: memset, same values. */
  if (x && n > 0) memset(x, 0, (size_t) n * sizeof(casadi_real));
}"""


#: Loops of the fast kernel's driver over a 2-row weight ``W`` (``n`` columns). Each is
#: one function called for every weight, never a copy inlined per weight: with
#: ``-fassociative-math`` two copies of one loop may be compiled with different sums, and
#: identical modules must stay identical.
_FAST_DRIVER_HELPERS = r"""static __attribute__((noinline)) void symmotor_rank1_2(
    casadi_real* __restrict W, const casadi_real* __restrict g, casadi_int n,
    casadi_real rc0, casadi_real rc1) {
  /* W += (rc0, rc1)^T g^T, two rows per vector lane pair */
  const symmotor_vi lo = SYMMOTOR_LO, hi = SYMMOTOR_HI;
  symmotor_vd rc, gv, u;
  casadi_int i;
  for (i = 0; i < SYMMOTOR_LANES; ++i) rc[i] = i % 2 ? rc1 : rc0;
  for (i = 0; i + SYMMOTOR_LANES <= n; i += SYMMOTOR_LANES) {
    SYMMOTOR_LD(gv, g + i);
    SYMMOTOR_LD(u, W + 2 * i);
    u += rc * __builtin_shuffle(gv, lo);
    memcpy(W + 2 * i, &u, sizeof(u));
    SYMMOTOR_LD(u, W + 2 * i + SYMMOTOR_LANES);
    u += rc * __builtin_shuffle(gv, hi);
    memcpy(W + 2 * i + SYMMOTOR_LANES, &u, sizeof(u));
  }
  for (; i < n; ++i) {
    W[2 * i] += rc0 * g[i];
    W[1 + 2 * i] += rc1 * g[i];
  }
}

static __attribute__((noinline)) void symmotor_fused_2(
    casadi_real* __restrict W, const casadi_real* __restrict gp,
    const casadi_real* __restrict gc, casadi_int n, int pend, casadi_real rc0,
    casadi_real rc1, casadi_real* __restrict y) {
  /* y = W gc after W += (rc0, rc1)^T gp^T when pend: one pass over W, four accumulators */
  const symmotor_vi lo = SYMMOTOR_LO, hi = SYMMOTOR_HI;
  const casadi_int L = SYMMOTOR_LANES;
  symmotor_vd s0 = {0}, s1 = {0}, s2 = {0}, s3 = {0}, rc, u, ga, gb;
  casadi_real y0 = 0, y1 = 0;
  casadi_int i;
  for (i = 0; i < L; ++i) rc[i] = i % 2 ? rc1 : rc0;
  if (pend) {
    for (i = 0; i + 2 * L <= n; i += 2 * L) {
      SYMMOTOR_LD(ga, gp + i); SYMMOTOR_LD(gb, gc + i);
      SYMMOTOR_LD(u, W + 2 * i); u += rc * __builtin_shuffle(ga, lo);
      memcpy(W + 2 * i, &u, sizeof(u)); s0 += u * __builtin_shuffle(gb, lo);
      SYMMOTOR_LD(u, W + 2 * i + L); u += rc * __builtin_shuffle(ga, hi);
      memcpy(W + 2 * i + L, &u, sizeof(u)); s1 += u * __builtin_shuffle(gb, hi);
      SYMMOTOR_LD(ga, gp + i + L); SYMMOTOR_LD(gb, gc + i + L);
      SYMMOTOR_LD(u, W + 2 * i + 2 * L); u += rc * __builtin_shuffle(ga, lo);
      memcpy(W + 2 * i + 2 * L, &u, sizeof(u)); s2 += u * __builtin_shuffle(gb, lo);
      SYMMOTOR_LD(u, W + 2 * i + 3 * L); u += rc * __builtin_shuffle(ga, hi);
      memcpy(W + 2 * i + 3 * L, &u, sizeof(u)); s3 += u * __builtin_shuffle(gb, hi);
    }
    for (; i < n; ++i) {
      W[2 * i] += rc0 * gp[i];
      W[1 + 2 * i] += rc1 * gp[i];
      y0 += W[2 * i] * gc[i];
      y1 += W[1 + 2 * i] * gc[i];
    }
  } else {
    for (i = 0; i + 2 * L <= n; i += 2 * L) {
      SYMMOTOR_LD(gb, gc + i);
      SYMMOTOR_LD(u, W + 2 * i); s0 += u * __builtin_shuffle(gb, lo);
      SYMMOTOR_LD(u, W + 2 * i + L); s1 += u * __builtin_shuffle(gb, hi);
      SYMMOTOR_LD(gb, gc + i + L);
      SYMMOTOR_LD(u, W + 2 * i + 2 * L); s2 += u * __builtin_shuffle(gb, lo);
      SYMMOTOR_LD(u, W + 2 * i + 3 * L); s3 += u * __builtin_shuffle(gb, hi);
    }
    for (; i < n; ++i) {
      y0 += W[2 * i] * gc[i];
      y1 += W[1 + 2 * i] * gc[i];
    }
  }
  s0 = (s0 + s1) + (s2 + s3);
  for (i = 0; i < L; i += 2) { y0 += s0[i]; y1 += s0[i + 1]; }
  y[0] = y0;
  y[1] = y1;
}
"""


#: The same passes over a 2-row ``W`` whose activation is ``kron(a, b)`` with ``b`` of
#: ``@M@`` rows, given as its factors: column ``p M + r`` has ``g = a_p b_r``. The update
#: adds ``a_p (rc b_r)``; the product sums ``b_r (sum_p a_p W[:, p M + r])``, so the
#: activation vector is never written.
_FAST_KRON_HELPERS = r"""static __attribute__((noinline)) void symmotor_rank1_kron2_@M@(
    casadi_real* __restrict W, const casadi_real* __restrict a,
    const casadi_real* __restrict b, casadi_int na, casadi_real rc0, casadi_real rc1) {
  enum { T = 2 * @M@ };
  casadi_real rcb[T];
  casadi_int p, t;
  for (t = 0; t < T; ++t) rcb[t] = (t % 2 ? rc1 : rc0) * b[t / 2];
  for (p = 0; p < na; ++p) {
    const casadi_real ap = a[p];
    casadi_real* __restrict w = W + T * p;
    for (t = 0; t < T; ++t) w[t] += ap * rcb[t];
  }
}

#if (2 * @M@) % SYMMOTOR_LANES == 0
#define SYMMOTOR_VW_@M@ SYMMOTOR_LANES
#elif (2 * @M@) % 4 == 0
#define SYMMOTOR_VW_@M@ 4
#else
#define SYMMOTOR_VW_@M@ 2
#endif
typedef double symmotor_v@M@ __attribute__((vector_size(8 * SYMMOTOR_VW_@M@)));

static __attribute__((noinline)) void symmotor_fused_kron2_@M@(
    casadi_real* __restrict W, const casadi_real* __restrict ap,
    const casadi_real* __restrict bp, const casadi_real* __restrict ac,
    const casadi_real* __restrict bc, casadi_int na, int pend, casadi_real rc0,
    casadi_real rc1, casadi_real* __restrict y) {
  /* y = W g(ac, bc) after W += (rc0, rc1)^T g(ap, bp)^T when pend: per a_p, its T
     numbers of W as NV vectors, four a_p at a time into four sets of accumulators */
  enum { T = 2 * @M@, L = SYMMOTOR_VW_@M@, NV = T / L };
  casadi_real rcb[T], sum[T], y0 = 0, y1 = 0;
  casadi_int p, t, v;
  symmotor_v@M@ r[NV], s[4][NV], u;
  for (t = 0; t < T; ++t) rcb[t] = (t % 2 ? rc1 : rc0) * bp[t / 2];
  for (v = 0; v < NV; ++v) {
    SYMMOTOR_LD(r[v], rcb + v * L);
    s[0][v] = s[1][v] = s[2][v] = s[3][v] = (symmotor_v@M@) {0};
  }
  for (p = 0; p < (na & ~(casadi_int) 3); p += 4) {
    for (t = 0; t < 4; ++t) {
      casadi_real* w = W + T * (p + t);
      const casadi_real a1 = ap[p + t], a2 = ac[p + t];
      for (v = 0; v < NV; ++v) {
        SYMMOTOR_LD(u, w + v * L);
        if (pend) { u += a1 * r[v]; memcpy(w + v * L, &u, sizeof(u)); }
        s[t][v] += a2 * u;
      }
    }
  }
  for (; p < na; ++p) {
    casadi_real* w = W + T * p;
    for (v = 0; v < NV; ++v) {
      SYMMOTOR_LD(u, w + v * L);
      if (pend) { u += ap[p] * r[v]; memcpy(w + v * L, &u, sizeof(u)); }
      s[0][v] += ac[p] * u;
    }
  }
  for (v = 0; v < NV; ++v) {
    u = (s[0][v] + s[1][v]) + (s[2][v] + s[3][v]);
    memcpy(sum + v * L, &u, sizeof(u));
  }
  for (t = 0; t < T; t += 2) {
    y0 += bc[t / 2] * sum[t];
    y1 += bc[t / 2] * sum[t + 1];
  }
  y[0] = y0;
  y[1] = y1;
}
"""


def _replace_c_function(src, name, body):
    """``src`` with the definition ``void name(...) {...}`` replaced by ``body``."""
    m = re.search(r"^void " + re.escape(name) + r"\(", src, flags=re.M)
    if m is None:
        return src
    i, depth = src.index("{", m.start()), 0
    while True:
        depth += {"{": 1, "}": -1}.get(src[i], 0)
        if depth == 0:
            break
        i += 1
    return src[:m.start()] + body + src[i + 1:]


#: Version tag of the helper rewrite (part of every cache key): a digest of the helpers'
#: C text, so that an edited helper is never served from an old build.
HELPERS_VERSION = "helpers-" + hashlib.sha1("".join((
    _MVEC_DECL, FAST_PREAMBLE, _MTIMES_DENSE, _MTIMES_DENSE_FAST, _KRON_DENSE,
    _KRON_DENSE_FAST, _COPY, _CLEAR, _FAST_DRIVER_HELPERS, _FAST_KRON_HELPERS)).encode()
    ).hexdigest()[:12]


def tuned_helpers(src, fast=False):
    """CasADi-generated C ``src`` with its dense helpers replaced by faster ones that
    perform the same floating-point operations in the same order (identical results).

    Parameters
    ----------
    src : str
        C source written by ``casadi.CodeGenerator``.
    fast : bool
        Use a matrix product that reassociates its sums over several vector
        accumulators instead (the same products, summed in another order: results
        differ in the last bits). Needs gcc's vector extensions.

    Examples
    --------
    >>> src = "void casadi_clear(casadi_real* x, casadi_int n) {}"
    >>> "memset" in tuned_helpers(src)
    True
    """
    out = src
    mtimes = _MTIMES_DENSE_FAST if fast else _MTIMES_DENSE
    kron = _KRON_DENSE_FAST if fast else _KRON_DENSE
    for name, body in (("casadi_mtimes_dense", mtimes), ("casadi_copy", _COPY),
                       ("casadi_clear", _CLEAR), ("casadi_kron_dense", kron)):
        out = _replace_c_function(out, name, body)
    if fast:
        out = "#include <string.h>\n" + FAST_PREAMBLE + out
    elif out != src:
        out = "#include <string.h>\n" + out
    return out


# -- in-place kernel ------------------------------------------------------------------
def _rank_one(expr, W):
    """``(rate, c, gT)`` when ``expr`` is ``W + rate * mac(0, c, gT)`` (the graph of
    :func:`symmotor.networks.rbf.online_update`, ``W + rate * (c g^T)``), else ``None``."""
    if not expr.is_op(ca.OP_ADD):
        return None
    a, b = expr.dep(0), expr.dep(1)
    if ca.is_equal(b, W, 0):
        a, b = b, a
    if not ca.is_equal(a, W, 0):
        return None
    rate, m = ca.MX(1.0), b
    if b.is_op(ca.OP_MUL):
        p, q = b.dep(0), b.dep(1)
        if p.numel() == 1 and q.is_op(ca.OP_MTIMES):
            rate, m = p, q
        elif q.numel() == 1 and p.is_op(ca.OP_MTIMES):
            rate, m = q, p
        else:
            return None
    if not m.is_op(ca.OP_MTIMES) or not m.dep(0).is_zero():
        return None
    c, gT = m.dep(1), m.dep(2)
    if (c.shape != (W.size1(), 1) or gT.shape != (1, W.size2()) or not c.is_dense()
            or not gT.is_dense() or not W.is_dense() or not rate.is_dense()):
        return None
    return rate, c, gT


_LEAF_OPS = (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER)


def _shared_nodes(a_in, a_out, b_in, b_out):
    """The nodes of ``Function(a_in, a_out)`` that ``Function(b_in, b_out)`` reads: those
    used by one of its own operations or returned by it (constants and multi-output calls
    aside). Passed from the first Function to the second, they are computed once."""
    fa = ca.Function("a", a_in, a_out)
    mine = {}
    for q in range(fa.n_instructions()):
        if fa.instruction_id(q) not in _LEAF_OPS:
            e = fa.instruction_MX(q)
            mine[e.__hash__()] = e
    fb = ca.Function("b", b_in, b_out)
    found = {}
    for q in range(fb.n_instructions()):
        if fb.instruction_id(q) in _LEAF_OPS:
            continue
        e = fb.instruction_MX(q)
        if e.__hash__() in mine:
            continue
        for j in range(e.n_dep()):
            d = e.dep(j)
            if d.__hash__() in mine and d.n_primitives() == 1 and not d.is_constant():
                found[d.__hash__()] = d
    for e in b_out:
        if e.__hash__() in mine:
            found[e.__hash__()] = e
    return list(found.values())


def _kron_factors(e):
    """True when ``e`` is ``kron(a, b)`` of two dense columns with 2 to 8 rows in ``b``
    (the last factor of an RBF net's activation, :meth:`symmotor.networks.rbf.Grid`)."""
    if not e.is_op(ca.OP_KRON):
        return False
    a, b = e.dep(0), e.dep(1)
    return (a.size2() == 1 and b.size2() == 1 and a.is_dense() and b.is_dense()
            and 2 <= b.size1() <= 8)


def _exp_groups(f):
    """The ``exp`` nodes of ``f`` that are factors of one Kronecker product, grouped by
    product (in factor order): the 1-D Gaussians of one RBF activation
    (:meth:`symmotor.networks.rbf.Grid.activations`)."""
    groups = {}  # outermost product so far -> its exp factors
    for q in range(f.n_instructions()):
        if f.instruction_id(q) != ca.OP_KRON:
            continue
        e = f.instruction_MX(q)
        mine = []
        for j in range(2):
            d = e.dep(j)
            if d.is_op(ca.OP_KRON):  # an inner product: its factors become this one's
                mine += groups.pop(d.__hash__(), [])
            elif d.is_op(ca.OP_EXP) and d.size2() == 1:
                mine.append(d)
        groups[e.__hash__()] = mine
    return [g for g in groups.values() if len(g) > 1]


def _batched_exp(f):
    """``f`` with the ``exp`` of the factors of each Kronecker product evaluated as one
    vector ``exp`` (one vectorised loop instead of one short loop per factor; the same
    values, each ``exp`` of one number). Products are rewritten one at a time, earliest
    first, so that a later product's factors are read from the rewritten graph."""
    ins = f.mx_in()
    outs = f.call(ins, True, False)
    n_groups = len(_exp_groups(f))
    for _ in range(n_groups):  # each pass rewrites one product; never more passes
        groups = _exp_groups(ca.Function("probe", ins, outs))
        if not groups:
            break
        group = groups[0]
        sizes = np.cumsum([0] + [e.numel() for e in group]).tolist()
        parts = ca.vertsplit(ca.exp(ca.vertcat(*[e.dep(0) for e in group])), sizes)
        outs = ca.graph_substitute(outs, group, parts)
    if not n_groups:
        return f
    return ca.Function(f.name(), ins, outs, f.name_in(), f.name_out())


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
        gcc flags; default :func:`kernel_flags` of ``mode`` (the reference mode's
        ``-ffp-contract=off`` keeps the arithmetic of the interpreted step).
    verbose : bool
        Report the build on stderr.
    mode : {"reference", "fast"}
        ``"reference"``: CasADi's operations in CasADi's order, bit-identical to the
        interpreted step. ``"fast"``: the same generated code with matrix products that
        sum over several vector accumulators (:func:`tuned_helpers` with ``fast=True``),
        compiled with reassociation and fused multiply-adds allowed
        (:data:`FAST_FLAGS`, ``-march`` of this machine when gcc accepts it); results
        differ from the reference in the last bits. Updates with ``c = 0`` are skipped
        in both modes.

    Notes
    -----
    Call it like the unrolled move Function: ``kernel(*inputs_except_t)`` returns a list
    of numpy arrays in the step's output order. :attr:`applied` holds, after a call, how
    many rank-one updates of each in-place weight were applied (the rest were skipped
    because ``c = 0``). :attr:`pre` and :attr:`post` are the two CasADi Functions the
    step was cut into.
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
        self._split(names_in, names_out)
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
        self.applied = np.zeros(len(self.weights), dtype=np.int64)

    # -- analysis ---------------------------------------------------------------------
    def _split(self, names_in, names_out):
        step = self.step
        ins = step.mx_in()
        outs = step.call(ins, True, False)
        rank1 = {}
        for i, k in self.state:
            r = _rank_one(outs[k], ins[i])
            if r is not None:
                rank1[k] = (i, r)
        news = {k: ca.MX.sym(names_out[k], outs[k].sparsity()) for _, k in self.state}
        r_keys = list(rank1)

        def cut(expr, keys):
            return ca.graph_substitute(expr, [outs[j] for j in keys], [news[j] for j in keys])

        post = [k for k in range(step.n_out()) if k not in rank1
                and any(ca.depends_on(cut(outs[k], r_keys), news[j]) for j in r_keys)]
        small = [k for _, k in self.state if k not in rank1 and k not in post]
        cut_keys = r_keys + small
        post_exprs = [cut(outs[k], cut_keys) for k in post]
        for k, e in zip(post, post_exprs):
            for j in r_keys:
                if ca.depends_on(e, ins[rank1[j][0]]):
                    raise ValueError(
                        f"{step.name()}: output {names_out[k]} reads the old value of "
                        f"{names_in[rank1[j][0]]}, which the kernel updates in place")
        self.weights = [(rank1[k][0], k) for k in r_keys]   # (input index, output index)
        self.small, self.post_out = small, post
        pre_rec = [k for k in self.records if k not in post]
        others = [outs[k] for k in small + pre_rec]
        self.deferred = (self._deferrable(ins, news, rank1, post_exprs, others)
                         if self.mode == "fast" else {})
        pre_outs, pre_names = [], []
        self.pre_parts, self.g_alias = [], {}  # (part, output index) of pre's first outputs
        for k in r_keys:
            rate, c, gT = rank1[k][1]
            parts = [("rate", rate), ("c", c), ("g", gT)]
            if k in self.deferred:  # its activation comes from pre_a
                parts = parts[:2]
            elif self.mode == "fast":  # one copy of an activation vector shared by weights
                same = [j for j in self.pre_parts if j[0] == "g"
                        and ca.is_equal(rank1[j[1]][1][2], gT, 1)]
                if same:
                    self.g_alias[k] = same[0][1]
                    parts = parts[:2]
            for part, e in parts:
                pre_outs.append(e)
                pre_names.append(f"{names_out[k]}_{part}")
                self.pre_parts.append((part, k))
        pre_outs += others
        pre_names += [names_out[k] for k in small + pre_rec]
        self.pre_rec = pre_rec
        base = step.name()
        self.pre_a, self.act_parts, self.act_needed, self.act_of = None, [], [], {}
        self.n_shared = []
        if self.deferred:  # pre cut at the deferred products: pre_a -> products -> pre
            acts = []  # (activation, symbol)
            y_syms = {}
            for k, (prod, rhs) in self.deferred.items():
                if not any(ca.is_equal(rhs, e, 0) for e, _ in acts):
                    acts.append((rhs, ca.MX.sym(f"g{len(acts)}", rhs.sparsity())))
                y_syms[k] = ca.MX.sym(f"{names_out[k]}_Wg", prod.sparsity())
            pre_outs = ca.graph_substitute(
                pre_outs, [self.deferred[k][0] for k in y_syms] + [e for e, _ in acts],
                list(y_syms.values()) + [v for _, v in acts])
            self.act_of = {k: next(q for q, (e, _) in enumerate(acts)
                                   if ca.is_equal(rhs, e, 0))
                           for k, (_, rhs) in self.deferred.items()}
            # an activation kron(a, b) that pre does not read itself is passed as its two
            # factors: the driver's pass forms each g_j = a_p b_r where it needs it
            self.act_needed = [any(ca.depends_on(e, v) for e in pre_outs) for _, v in acts]
            self.act_parts = [[e.dep(0), e.dep(1)] if _kron_factors(e) and not needed
                              else [e] for (e, _), needed in zip(acts, self.act_needed)]
            a_outs = [e for parts in self.act_parts for e in parts]
            a_names = [f"g{q}_{j}" for q, parts in enumerate(self.act_parts)
                       for j in range(len(parts))]
            g_in = [(q, v) for q, (_, v) in enumerate(acts) if self.act_needed[q]]
            extra = list(y_syms.values()) + [v for _, v in g_in]
            # what pre_a computes on the way to the activations is passed on, not redone
            shared = _shared_nodes(ins, a_outs, ins + extra, pre_outs)
            self.n_shared = [e.nnz() for e in shared]
            shared_syms = [ca.MX.sym(f"h{j}", e.sparsity()) for j, e in enumerate(shared)]
            pre_outs = ca.graph_substitute(pre_outs, shared, shared_syms)
            self.pre_a = ca.Function(f"{base}_pre_a", ins, a_outs + shared, names_in,
                                     a_names + [f"h{j}" for j in range(len(shared))])
            self.pre = ca.Function(
                f"{base}_pre", ins + extra + shared_syms, pre_outs,
                names_in + [f"{names_out[k]}_Wg" for k in y_syms]
                + [f"g{q}" for q, _ in g_in] + [f"h{j}" for j in range(len(shared))],
                pre_names)
        else:
            self.pre = ca.Function(f"{base}_pre", ins, pre_outs, names_in, pre_names)
        self.post = ca.Function(f"{base}_post", ins + [news[k] for k in cut_keys],
                                post_exprs, names_in + [names_out[k] + "_new" for k in cut_keys],
                                [names_out[k] for k in post])
        self.cut_keys = cut_keys
        if self.mode == "fast":  # one vector exp per activation
            self.pre, self.post = _batched_exp(self.pre), _batched_exp(self.post)
            if self.pre_a is not None:
                self.pre_a = _batched_exp(self.pre_a)

    @staticmethod
    def _deferrable(ins, news, rank1, post_exprs, others):
        """The rank-one updates of the fast mode that can wait for the next step's product:
        ``{output index: (product W g, activation g)}``.

        A 2-row weight ``W`` qualifies when ``post`` does not read its new value and its only
        use in ``pre`` is one product ``W g`` with the activation of its own update
        (``W + rate c g^T``), an activation that reads no deferred weight. The driver then
        applies step k's update in the pass over ``W`` that forms step k+1's product (and
        once more after the last step): ``W`` is read and written once per step instead of
        being read for the product and again for the update. The updates and the product
        are the same up to rounding (another order of sums and products).
        """
        cands = {k for k, (i, _) in rank1.items() if ins[i].size1() == 2
                 and not any(ca.depends_on(e, news[k]) for e in post_exprs)}
        while cands:
            exprs = [e for k, (_, parts) in rank1.items()
                     for e in (parts[:2] if k in cands else parts)] + others
            probe = ca.Function("probe", ins, exprs)
            found, seen = {}, {}
            for q in range(probe.n_instructions()):
                if probe.instruction_id(q) != ca.OP_MTIMES:
                    continue
                e = probe.instruction_MX(q)
                for k in cands:
                    if ca.is_equal(e.dep(1), ins[rank1[k][0]], 0):
                        seen[k] = seen.get(k, 0) + 1
                        found[k] = (e, e.dep(2))
            ok = {k for k in cands if seen.get(k) == 1 and found[k][0].dep(0).is_zero()
                  and ca.is_equal(rank1[k][1][2], found[k][1].T, 2)
                  and not any(ca.depends_on(found[k][1], ins[rank1[j][0]]) for j in cands)}
            if ok:
                nodes = [found[k][0] for k in ok]
                syms = [ca.MX.sym("y", e.sparsity()) for e in nodes]
                sub = ca.graph_substitute(exprs, nodes, syms)
                ok = {k for k in ok
                      if not any(ca.depends_on(e, ins[rank1[k][0]]) for e in sub)}
            if ok == cands:
                return {k: found[k] for k in sorted(cands)}
            cands = ok
        return {}

    # -- C driver ---------------------------------------------------------------------
    def _driver(self, name):
        step = self.step
        n_in = step.n_in()
        slot = {}  # state input index -> position in x[]
        for pos, (i, _) in enumerate(self.state):
            slot[i] = pos
        cslot = {i: pos for pos, i in enumerate(self.consts)}
        out_state = {k: i for i, k in self.state}
        # temporary buffer layout
        off, tmp = 0, {}
        for i, k in self.weights:
            m, n = step.size1_out(k), step.size2_out(k)
            tmp[("rate", k)], tmp[("c", k)] = off, off + 1
            off += 1 + m
            if k in self.g_alias:
                tmp[("g", k)] = tmp[("g", self.g_alias[k])]
            else:
                tmp[("g", k)] = off
                off += n
        for k in self.small + [k for k in self.post_out if k in out_state]:
            tmp[("s", k)] = off
            off += step.nnz_out(k)
        for k in self.deferred:  # the product W g and the pending (rate c)
            tmp[("y", k)], tmp[("rc", k)] = off, off + 2
            off += 4
        acts = self.act_parts
        for q, parts in enumerate(acts):  # this step's and the last step's activation
            size = sum(e.numel() for e in parts)
            tmp[("ga", q)], tmp[("gb", q)] = off, off + size
            off += 2 * size
        for j, nnz in enumerate(self.n_shared):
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
            a(_FAST_DRIVER_HELPERS)
            for mb in sorted({p[1].numel() for p in acts if len(p) == 2}):
                a(_FAST_KRON_HELPERS.replace("@M@", str(mb)))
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
        if self.deferred:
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
        if self.deferred:
            nd, na = len(self.deferred), len(acts)
            a(f"  casadi_real *gcur[{na}], *gprev[{na}], *gsw; int pend[{nd}] = {{0}};")
            for q in range(na):
                a(f"  if (tmp) {{ gcur[{q}] = tmp + {tmp[('ga', q)]}; "
                  f"gprev[{q}] = tmp + {tmp[('gb', q)]}; }}")
        a("  for (k = 0; k < n_steps && !flag; ++k) {")
        a("    t = t0 + k * h;")
        for i in range(n_in):
            a(f"    arg[{i}] = {in_ptr(i)};")
        if self.deferred:
            r = 0
            for q, parts in enumerate(acts):
                at = 0
                for e in parts:
                    a(f"    res[{r}] = gcur[{q}] + {at};")
                    r, at = r + 1, at + e.numel()
            for j in range(len(self.n_shared)):
                a(f"    res[{r + j}] = tmp + {tmp[('h', j)]};")
            a(f"    if ({name}_pre_a(arg, res, iw, w, 0)) {{ flag = 1; break; }}")
            for d, (k, j) in enumerate(self._deferred_slots()):
                i, q, rc = self.weights[j][0], self.act_of[k], tmp[("rc", k)]
                a(f"    {self._pass_call(q, 'fused', f'x[{slot[i]}]')}, pend[{d}], "
                  f"tmp[{rc}], tmp[{rc + 1}], tmp + {tmp[('y', k)]});")
                a(f"    arg[{n_in + d}] = tmp + {tmp[('y', k)]};")
            needed = [q for q in range(na) if self.act_needed[q]]
            for r, q in enumerate(needed):
                a(f"    arg[{n_in + nd + r}] = gcur[{q}];")
            for j in range(len(self.n_shared)):
                a(f"    arg[{n_in + nd + len(needed) + j}] = tmp + {tmp[('h', j)]};")
        ro = 0
        for part, k in self.pre_parts:
            a(f"    res[{ro}] = tmp + {tmp[(part, k)]};")
            ro += 1
        for k in self.small:
            a(f"    res[{ro}] = tmp + {tmp[('s', k)]};")
            ro += 1
        for k in self.pre_rec:
            a(f"    res[{ro}] = rec ? rec + k * {n_rec} + {rec_off[k]} : 0;")
            ro += 1
        a(f"    if ({name}_pre(arg, res, iw, w, 0)) {{ flag = 1; break; }}")
        deferred = dict(self._deferred_slots())
        for j, (i, k) in enumerate(self.weights):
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
            if m == 2 and self.mode == "fast":  # (rate c) g^T, two rows per vector lane pair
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
        in_place = {k for _, k in self.weights}
        for q, k in enumerate(self.cut_keys):
            ptr = f"x[{slot[out_state[k]]}]" if k in in_place else f"tmp + {tmp[('s', k)]}"
            a(f"    arg[{n_in + q}] = {ptr};")
        for q, k in enumerate(self.post_out):
            if k in out_state:
                a(f"    res[{q}] = tmp + {tmp[('s', k)]};")
            else:
                a(f"    res[{q}] = rec ? rec + k * {n_rec} + {rec_off[k]} : 0;")
        a(f"    if ({name}_post(arg, res, iw, w, 0)) {{ flag = 1; break; }}")
        for k in self.small + [k for k in self.post_out if k in out_state]:
            nnz = step.nnz_out(k)
            if nnz:
                a(f"    memcpy(x[{slot[out_state[k]]}], tmp + {tmp[('s', k)]}, "
                  f"{nnz} * sizeof(casadi_real));")
        if self.deferred:
            for q in range(na):
                a(f"    gsw = gcur[{q}]; gcur[{q}] = gprev[{q}]; gprev[{q}] = gsw;")
        a("  }")
        for d, (k, j) in enumerate(self._deferred_slots()):  # the last step's updates
            i, q, rc = self.weights[j][0], self.act_of[k], tmp[("rc", k)]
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
          f"applied + b * {max(len(self.weights), 1)});")
        a("}")
        self.n_rec = n_rec
        return "\n".join(lines) + "\n"

    def _pass_call(self, q, kind, W):
        """The start of a call of the driver's ``kind`` ("fused" or "rank1") pass over the
        2-row weight ``W`` with activation ``q``: its pointer arguments (open parenthesis;
        the caller adds the rest)."""
        parts = self.act_parts[q]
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
        pos = {k: j for j, (_, k) in enumerate(self.weights)}
        return [(k, pos[k]) for k in self.deferred]

    def _compile(self, flags, verbose):
        if not jit_available():
            raise RuntimeError("InplaceKernel needs a C compiler (see jit_available)")
        base = self.step.name()
        driver = self._driver(base)
        fast = self.mode == "fast"
        fns = [self.pre, self.post] + ([self.pre_a] if self.pre_a is not None else [])
        so, self.cache_key = _generated_library(
            f"{base}_kernel{'_fast' if fast else ''}", fns,
            b"".join(f.serialize().encode() for f in fns) + driver.encode()
            + " ".join(flags).encode() + ca.__version__.encode() + HELPERS_VERSION.encode()
            + (b" mode=fast" if fast else b""),
            lambda text: ("#include <stdlib.h>\n" + tuned_helpers(text, fast=fast) + "\n"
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
        applied = np.zeros(max(len(self.weights), 1), dtype=np.int64)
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
        self.applied = applied[:len(self.weights)]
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
        self.applied = applied[:, :len(self.weights)]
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


class FoldKernel:
    """A step Function folded over the samples of an online pass in one C loop.

    The step has signature ``(state.., sample.., param..) -> (state_next.., out..)`` (the
    leading ``n_state`` inputs and outputs are the accumulated weights, of equal shape).
    CasADi's generated C of the step itself is called once per sample by a small driver
    that alternates two state buffers, points the sample inputs and per-sample outputs at
    row ``k`` of their arrays, and checks the state for non-finite numbers every
    ``check_every`` samples. The step's arithmetic is CasADi's, compiled with the flags of
    :func:`compiled` (results identical to the step called sample by sample); only the
    loop is written in C.

    Parameters
    ----------
    step : casadi.Function
        Per-sample update (SX or MX; code-generatable; dense inputs and outputs).
    n_state : int
        Number of accumulated inputs/outputs (leading).
    n_sample : int
        Number of per-sample inputs after the state; the rest are params.
    flags : tuple of str
        gcc flags (default those of :func:`compiled`).
    verbose : bool
        Report the build on stderr.

    Raises
    ------
    RuntimeError
        Without a C compiler (see :func:`jit_available`).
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
        so, _ = _generated_library(
            f"{name}_fold", [step], step.serialize().encode() + driver.encode()
            + " ".join(self.flags).encode() + ca.__version__.encode()
            + HELPERS_VERSION.encode(),
            lambda text: ("#include <stdlib.h>\n#include <math.h>\n" + tuned_helpers(text)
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
