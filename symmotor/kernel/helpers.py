"""The kernels' C helper code: the files of ``symmotor/kernel/c``, and their patching into
CasADi's generated C.

The helpers are package data, read with :mod:`importlib.resources` (or from the folder
named by ``$SYMMOTOR_KERNEL_C``, for working on them without reinstalling). A snapshot of
the folder (:func:`helpers`) carries the sha256 of every file's name and bytes
(:attr:`Helpers.digest`), which is part of the cache key of every library built with the
helpers: an edited helper, even a comment, is never served from an old build.

A line ``#include "NAME"`` naming another file of the folder is replaced by that file
(so the files are also valid C for a compiler given ``-I`` of the folder).

Guarantees
----------
- Reference helpers (``mtimes_dense.c``, ``kron_dense.c``, ``copy.c``, ``clear.c``)
  perform CasADi's floating-point operations in CasADi's order: code patched with
  :func:`tuned_helpers` gives results bit-identical to CasADi's own generated code. They
  keep accumulators in registers and copy with ``memcpy``/``memset`` (CasADi's generic
  triple loop stores every partial sum to memory).
- Fast helpers (``tuned_helpers(src, fast=True)``: ``mtimes_dense_fast.c``,
  ``kron_dense_fast.c``, and ``vector.h`` in front) compute the same products but sum
  them over several vector accumulators: the sums are reassociated, and results differ
  from the reference in the last bits. Kronecker products have no sums, so theirs are
  CasADi's values.
"""
from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import MappingProxyType

__all__ = ["HELPERS_ENV", "Helpers", "helpers", "tuned_helpers"]

#: Environment variable naming a folder to read the C helpers from instead of the
#: package's ``symmotor/kernel/c`` (it must hold every file of that folder).
HELPERS_ENV = "SYMMOTOR_KERNEL_C"

_INCLUDE = re.compile(r'^#include "([^"]+)"\n', flags=re.M)

#: CasADi helper functions replaced by :func:`tuned_helpers`: ``(name, reference file,
#: fast file)``.
_REPLACED = (("casadi_mtimes_dense", "mtimes_dense.c", "mtimes_dense_fast.c"),
             ("casadi_copy", "copy.c", "copy.c"),
             ("casadi_clear", "clear.c", "clear.c"),
             ("casadi_kron_dense", "kron_dense.c", "kron_dense_fast.c"))


def _function_span(src, name):
    """``(start, end)`` of the definition ``void name(...) {...}`` in ``src`` (from the
    start of its line to after its closing brace), or ``None``."""
    m = re.search(r"^void " + re.escape(name) + r"\(", src, flags=re.M)
    if m is None:
        return None
    i, depth = src.index("{", m.start()), 0
    while True:
        depth += {"{": 1, "}": -1}.get(src[i], 0)
        if depth == 0:
            return m.start(), i + 1
        i += 1


@dataclass(frozen=True)
class Helpers:
    """One snapshot of the C helper folder.

    Parameters
    ----------
    files : Mapping[str, bytes]
        File name -> bytes.
    """

    files: MappingProxyType

    @property
    def digest(self):
        """sha256 (hex) of every file's name and bytes, in name order: the helpers' part
        of the cache key."""
        h = hashlib.sha256()
        for name in sorted(self.files):
            data = self.files[name]
            h.update(f"{name}\0{len(data)}\0".encode())
            h.update(data)
        return h.hexdigest()

    def source(self, name):
        """The text of file ``name`` with its ``#include "..."`` lines of folder files
        replaced by those files.

        Parameters
        ----------
        name : str
            File name in the folder (for example ``"vector.h"``).

        Raises
        ------
        KeyError
            If ``name`` is not a file of the folder (naming it and the folder's files).
        ValueError
            If the file includes itself.
        """
        return self._expand(name, ())

    def _expand(self, name, seen):
        """:meth:`source` of ``name``, included from the files ``seen`` (outermost first)."""
        if name not in self.files:
            raise KeyError(f"no C helper {name!r}; the folder has {sorted(self.files)}")
        if name in seen:
            raise ValueError(f"C helper {name!r} includes itself ({' -> '.join(seen)})")
        text = self.files[name].decode()
        return _INCLUDE.sub(lambda m: (self._expand(m.group(1), seen + (name,))
                                       if m.group(1) in self.files else m.group(0)), text)

    def function(self, file, name):
        """The definition of the C function ``name`` in helper ``file`` (without the
        file's other text)."""
        text = self.source(file)
        span = _function_span(text, name)
        if span is None:
            raise KeyError(f"C helper {file!r} defines no function {name!r}")
        return text[span[0]:span[1]]

    def tuned(self, src, fast=False):
        """``src`` patched as :func:`tuned_helpers` describes, with these files."""
        out = src
        for name, ref_file, fast_file in _REPLACED:
            span = _function_span(out, name)
            if span is not None:
                body = self.function(fast_file if fast else ref_file, name)
                out = out[:span[0]] + body + out[span[1]:]
        if fast:
            out = "#include <string.h>\n" + self.source("vector.h") + out
        elif out != src:
            out = "#include <string.h>\n" + out
        return out


def _folder():
    """The helper folder: ``$SYMMOTOR_KERNEL_C`` or the package's ``c`` folder."""
    env = os.environ.get(HELPERS_ENV)
    if env:
        path = Path(env)
        if not path.is_dir():
            raise FileNotFoundError(f"{HELPERS_ENV}={env!r} is not a folder")
        return path
    return resources.files("symmotor.kernel") / "c"


def helpers():
    """A snapshot of the C helper files (read now; see :data:`HELPERS_ENV`).

    Examples
    --------
    >>> h = helpers()
    >>> "SYMMOTOR_LANES" in h.source("vector.h") and len(h.digest) == 64
    True
    """
    folder = _folder()
    files = {p.name: p.read_bytes() for p in folder.iterdir()
             if p.is_file() and not p.name.startswith(".")}
    return Helpers(MappingProxyType(files))


def tuned_helpers(src, fast=False):
    """CasADi-generated C ``src`` with its dense helpers (``casadi_mtimes_dense``,
    ``casadi_copy``, ``casadi_clear``, ``casadi_kron_dense``) replaced by the helper
    files', which perform the same floating-point operations in the same order
    (identical results), faster.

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
    return helpers().tuned(src, fast)
