"""Independent computations on this machine's cores, in threads.

The compiled loops (:class:`symmotor.kernel.fold.FoldKernel`,
:class:`symmotor.kernel.inplace.InplaceKernel`) are called through ``ctypes``, which
releases the interpreter lock for the call, so independent runs of them (the kinematic
nets of several presentation orders, the two cycles of a central difference) run side by
side in threads. Each run computes exactly what it computes alone: the results are the
same numbers whatever the thread count.

The thread count is :func:`threads`: ``$SYMMOTOR_THREADS`` if set, else the cores this
process may run on. A sweep worker sets it to 1 (its worker processes already fill the
cores).
"""
from __future__ import annotations

import concurrent.futures
import os

__all__ = ["threads", "thread_map"]


def threads():
    """Threads for independent compiled runs: ``$SYMMOTOR_THREADS`` (an integer >= 1) or
    the number of cores this process may use.

    Raises
    ------
    ValueError
        If ``$SYMMOTOR_THREADS`` is not an integer >= 1 (naming the value).
    """
    text = os.environ.get("SYMMOTOR_THREADS")
    if text is not None:
        try:
            n = int(text)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"SYMMOTOR_THREADS={text!r} must be an integer >= 1")
        return n
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def thread_map(fn, items):
    """``[fn(x) for x in items]``, in up to :func:`threads` threads; results in order.

    Parameters
    ----------
    fn : callable
        Run once per item; it should spend its time in compiled code that releases the
        interpreter lock (otherwise threads gain nothing) and share no mutable state
        with the other calls.
    items : iterable
        Arguments.

    Returns
    -------
    list
        The results in the order of ``items``. The first exception raised by a call is
        raised again (after every call has finished).

    Examples
    --------
    >>> thread_map(lambda x: x * x, range(5))
    [0, 1, 4, 9, 16]
    """
    items = list(items)
    n = min(threads(), len(items))
    if n <= 1:
        return [fn(x) for x in items]
    with concurrent.futures.ThreadPoolExecutor(n, "symmotor") as pool:
        futures = [pool.submit(fn, x) for x in items]
        concurrent.futures.wait(futures)
    return [f.result() for f in futures]
