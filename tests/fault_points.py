"""Faults injected at events of the work (``symmotor.util.events``), never after a delay.

:func:`events_of` runs a command once, uninterrupted, and lists its events; a test draws
the point to stop at from that list; :func:`start_paused` starts the command again, waits
until it has paused at that point (or at several points, one per worker process), and
hands the paused process to the test, which kills or interrupts it. Whatever the
machine's speed, the fault lands inside the work that it is meant to interrupt.
``SYMMOTOR_SLOW`` in the tests' environment slows every event of these runs down.
"""
import os
import select
import signal
import subprocess
import sys
import time

PREFIX = "symmotor-event: "
PAUSED = " (paused)"


def symmotor(*args):
    """The command line ``python -m symmotor ARGS``."""
    return [sys.executable, "-m", "symmotor", *map(str, args)]


def sigint_default():
    """``preexec_fn`` for a child that must see Ctrl-C as in a terminal even when the tests
    run as a background job (which starts with SIGINT ignored, and a child inherits that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _env(**extra):
    env = {k: v for k, v in os.environ.items()
           if k not in ("SYMMOTOR_EVENTS", "SYMMOTOR_PAUSE_AT")}
    return {**env, **extra}


def events_of(cmd, timeout=600):
    """Run ``cmd`` to the end with ``SYMMOTOR_EVENTS=1``; its event names, in order."""
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          env=_env(SYMMOTOR_EVENTS="1"), timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    names = [line[len(PREFIX):].rstrip("\n") for line in proc.stderr.splitlines(True)
             if line.startswith(PREFIX)]
    assert names, f"no event announced by {cmd}"
    return names


def start_paused(cmd, at, **popen):
    """Start ``cmd`` with ``SYMMOTOR_PAUSE_AT`` set to the names ``at``; return the process
    (stderr a text pipe) once every name has been paused at, and the stderr lines read.

    A process pauses once; with forked workers each pauses at the first of ``at`` that it
    reaches. Fails if the process ends before every point was reached.
    """
    at = [at] if isinstance(at, str) else list(at)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=_env(SYMMOTOR_PAUSE_AT="|".join(at)), **popen)
    waiting, lines = set(at), []
    for line in proc.stderr:
        lines.append(line)
        if line.startswith(PREFIX) and line.rstrip("\n").endswith(PAUSED):
            waiting.discard(line[len(PREFIX):].rstrip("\n")[:-len(PAUSED)])
            if not waiting:
                return proc, lines
    proc.wait(timeout=60)
    raise AssertionError(f"{cmd} ended (exit {proc.returncode}) before pausing at "
                         f"{sorted(waiting)}:\n{''.join(lines)}")


def wait_gone(pids, timeout=60):
    """Return once every process of ``pids`` has ended: each one's pidfd becomes readable
    when it ends (an event of the kernel, not a polling delay); ``timeout`` [s] is a guard
    against a hang, and the caller then checks what it expects (Linux only)."""
    fds = []
    for pid in pids:
        try:
            fds.append(os.pidfd_open(pid))
        except ProcessLookupError:   # already gone
            continue
    try:
        deadline, pending = time.monotonic() + timeout, list(fds)
        while pending:
            ready, _, _ = select.select(pending, [], [], max(deadline - time.monotonic(), 0))
            if not ready:
                return
            pending = [fd for fd in pending if fd not in ready]
    finally:
        for fd in fds:
            os.close(fd)
