"""Code generation, isolated in one place: C from CasADi Functions, compiled and cached.

:func:`compiled` turns a ``casadi.Function`` into a compiled ``casadi.external`` with the
same signature. The shared object is cached under ``$SYMMOTOR_CACHE`` (default
``~/.cache/symmotor``) keyed by a hash of the serialised function and the flags, so a
function is compiled once per machine. Without a C compiler, or with
``SYMMOTOR_NO_JIT=1``, the interpreted function is returned unchanged.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

__all__ = ["compiled", "cache_dir", "jit_available"]


def cache_dir():
    """Folder of compiled objects."""
    return Path(os.environ.get("SYMMOTOR_CACHE", Path.home() / ".cache" / "symmotor"))


def jit_available():
    """True when a C compiler is on PATH and JIT is not disabled."""
    return os.environ.get("SYMMOTOR_NO_JIT") != "1" and shutil.which("gcc") is not None


def compiled(f: ca.Function, flags=("-O2",), verbose=False):
    """Compiled twin of ``f`` (cached), or ``f`` itself when no compiler is available.

    Parameters
    ----------
    f : casadi.Function
        Function to compile (SX or MX; must be code-generatable).
    flags : tuple of str
        Extra gcc flags.
    verbose : bool
        Report compilation time on stderr.
    """
    if not jit_available():
        return f
    key = hashlib.sha256(f.serialize().encode() + " ".join(flags).encode()
                         + ca.__version__.encode()).hexdigest()[:20]
    so = cache_dir() / f"{f.name()}_{key}.so"
    if not so.exists():
        so.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            cname = f"{f.name()}_{key}.c"
            cg = ca.CodeGenerator(cname, {"with_header": False})
            cg.add(f)
            cg.generate(tmp + os.sep)
            tmp_so = Path(tmp) / (so.name + ".part")
            cmd = ["gcc", "-shared", "-fPIC", *flags, "-o", str(tmp_so),
                   str(Path(tmp) / cname), "-lm"]
            import time
            t0 = time.time()
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                raise RuntimeError(f"compiling {f.name()} failed: {res.stderr[:2000]}")
            if verbose:
                print(f"compiled {f.name()} in {time.time() - t0:.1f} s", file=sys.stderr)
            os.replace(tmp_so, so)  # atomic: concurrent builders never see a partial file
    return ca.external(f.name(), str(so))
