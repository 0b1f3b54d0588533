"""The machine a benchmark runs on: its multiply-add throughput and bandwidths measured by a
small C loop, its processor, memory, software and load, and the process's peak memory."""
from __future__ import annotations

import ctypes
import os
import platform
import resource
import subprocess
import time

import casadi as ca
import numpy as np

from symmotor.kernel.build import compiled_c, jit_available, kernel_flags
from symmotor.kernel.helpers import helpers

__all__ = ["machine_probe", "machine_info"]


#: The probe loops, after the fast kernel's ``vector.h`` (:func:`machine_probe`).
_PROBE_C = r"""
#include <string.h>
double symmotor_fma_probe(long long reps) {
  /* 12 independent chains of vector multiply-adds */
  symmotor_vd a[12], m, b;
  long long r;
  int i, l;
  double out = 0;
  for (l = 0; l < SYMMOTOR_LANES; ++l) { m[l] = 0.999999; b[l] = 1e-9; }
  for (i = 0; i < 12; ++i) for (l = 0; l < SYMMOTOR_LANES; ++l) a[i][l] = 1e-3 * (i + l);
  for (r = 0; r < reps; ++r) {
    for (i = 0; i < 12; ++i) a[i] = a[i] * m + b;
  }
  for (i = 0; i < 12; ++i) for (l = 0; l < SYMMOTOR_LANES; ++l) out += a[i][l];
  return out;
}
int symmotor_lanes(void) { return SYMMOTOR_LANES; }
double symmotor_rw_probe(double* x, long long n, long long reps) {
  /* read and write every number of x once per pass (one multiply-add each) */
  long long r, i;
  for (r = 0; r < reps; ++r) for (i = 0; i < n; ++i) x[i] = x[i] * 0.999999 + 1e-9;
  return x[n / 2];
}
"""


def _best_cpu(fn, repeats=5):
    """Smallest CPU time of ``fn()`` over ``repeats`` calls (the least disturbed)."""
    best = np.inf
    for _ in range(repeats):
        c0 = time.process_time()
        fn()
        best = min(best, time.process_time() - c0)
    return max(best, 1e-9)


def machine_probe(working_set_bytes=160_000, memory_bytes=64 * 2 ** 20):
    """This machine's multiply-add throughput and bandwidths, measured by a small C loop
    compiled with the fast kernel's flags (CPU time, best of 5).

    Parameters
    ----------
    working_set_bytes : int
        Size of the array read and written at ``working_set_bandwidth`` (the step's
        weights: it decides which cache level is measured).
    memory_bytes : int
        Size of the array of ``memory_bandwidth`` (larger than the caches).

    Returns
    -------
    dict
        ``fma_per_s`` (double multiply-adds per second, vectorised, 12 independent
        chains), ``working_set_bandwidth`` and ``memory_bandwidth`` (bytes read plus
        bytes written per second), the sizes, the vector lanes and the flags.
    """
    lib = compiled_c("symmotor_probe", helpers().source("vector.h") + _PROBE_C)
    lib.symmotor_fma_probe.argtypes = [ctypes.c_longlong]
    lib.symmotor_fma_probe.restype = ctypes.c_double
    lib.symmotor_rw_probe.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.c_longlong,
                                      ctypes.c_longlong]
    lib.symmotor_rw_probe.restype = ctypes.c_double
    lanes = int(lib.symmotor_lanes())
    reps = 2_000_000
    t = _best_cpu(lambda: lib.symmotor_fma_probe(reps))
    out = {"fma_per_s": reps * 12 * lanes / t, "lanes": lanes}
    for key, size, total in (("working_set_bandwidth", working_set_bytes, 400e6),
                             ("memory_bandwidth", memory_bytes, 1e9)):
        n = max(int(size) // 8, 64)
        x = np.full(n, 0.5)
        passes = max(int(total // (16 * n)), 1)
        ptr = x.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        t = _best_cpu(lambda: lib.symmotor_rw_probe(ptr, n, passes), repeats=3)
        out[key] = 16.0 * n * passes / t
        out[key.replace("bandwidth", "bytes")] = 8 * n
    out["flags"] = list(kernel_flags("fast"))
    return out


def machine_info():
    """Processor, cores, memory, software versions and load average of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        gcc = subprocess.run(["gcc", "--version"], capture_output=True,
                             text=True).stdout.splitlines()[0]
    except (OSError, IndexError):
        gcc = None
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30
    except (ValueError, OSError):
        mem = None
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gb": mem,
            "platform": platform.platform(), "python": platform.python_version(),
            "numpy": np.__version__, "casadi": ca.__version__, "gcc": gcc,
            "jit": jit_available(), "load_average": list(os.getloadavg())}


def _peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

