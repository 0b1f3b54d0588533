"""Compiling and caching: C from CasADi Functions (or given C) built into shared libraries
once per machine, verified before every load.

:func:`compiled` turns a ``casadi.Function`` into a compiled ``casadi.external`` with the
same signature. Libraries are cached under ``$SYMMOTOR_CACHE`` (default
``~/.cache/symmotor``), keyed by a hash of everything the build reads: the serialised
functions, the C the kernels add, the flags, CasADi's version and the bytes of the C
helper files (:attr:`symmotor.kernel.helpers.Helpers.digest`). Without a C compiler, or
with ``SYMMOTOR_NO_JIT=1``, :func:`compiled` returns the interpreted function unchanged.

Guarantees
----------
- A build runs inside the cache folder (so the final rename is atomic whatever ``TMPDIR``
  is) under a lock file per library: concurrent processes build a library once and never
  load a part of one.
- ``NAME.so.json`` beside each library records its size and sha256, checked before every
  load; a library that fails the check is rebuilt (one line on stderr).
- :func:`compiled` (default ``-O2``, the reference helpers) gives the numbers of CasADi's
  own generated code, bit for bit; :data:`REFERENCE_FLAGS` (``-ffp-contract=off``) keep
  the reference kernel's arithmetic that of the interpreted step, operation by
  operation.
- Fast flags (:data:`FAST_FLAGS`) allow reassociated sums and fused multiply-adds, never
  ``-ffinite-math-only``: NaN and infinity still propagate. The processor
  (:func:`native_arch`) is part of the cache key through ``-march``.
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

from symmotor.kernel.helpers import helpers
from symmotor.util.io import file_lock, write_atomic

__all__ = ["compiled", "compiled_c", "jit_available", "kernel_mode", "kernel_flags",
           "KERNEL_MODES", "REFERENCE_FLAGS", "FAST_FLAGS"]

#: Kernel modes of :class:`symmotor.kernel.inplace.InplaceKernel`: ``"reference"``
#: (bit-identical to the interpreted step) and ``"fast"`` (reassociated, vectorised sums).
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
        Rewrite CasADi's dense helpers with
        :func:`~symmotor.kernel.helpers.tuned_helpers` (same results, bit for bit;
        faster).
    """
    if not jit_available():
        return f
    h = helpers() if tuned else None
    tag = ("helpers-" + h.digest).encode() if tuned else b""
    so, _ = generated_library(
        f.name(), [f], f.serialize().encode() + " ".join(flags).encode()
        + ca.__version__.encode() + tag, h.tuned if tuned else (lambda text: text),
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
                src.write_text(helpers().source("mvec.h") + "void probe(double* x, int n) { "
                               "int i; for (i = 0; i < n; ++i) x[i] = exp(x[i]); }\n")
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
    """gcc flags of an :class:`~symmotor.kernel.inplace.InplaceKernel` in ``mode`` (one of
    :data:`KERNEL_MODES`).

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
        C source (the helper ``vector.h``'s vector types are available when its text,
        ``helpers().source("vector.h")``, is included).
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


def generated_library(stem, functions, key_bytes, finish, flags, label, verbose):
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


