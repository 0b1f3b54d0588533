"""Named points of the work, where a test can watch, slow down or stop a run.

The work announces its events: a section started, a figure or a section's result written,
a training set trained (and checkpointed), a step of a progress loop. An event costs one
lookup of the environment; three variables, read at every event, make the events
observable. They exist for fault-injection tests, which must interrupt a run inside the work
they mean to interrupt whatever the machine's speed, so they act on events, never on
delays:

``SYMMOTOR_EVENTS=1``
    print ``symmotor-event: NAME`` on stderr at every event (a test lists a run's events
    from an uninterrupted run and draws the one to stop at);
``SYMMOTOR_PAUSE_AT=NAME[|NAME...]``
    at the first event whose name is one of these, print ``symmotor-event: NAME (paused)``
    on stderr and wait until a signal ends the process (SIGKILL, or SIGINT, which raises
    ``KeyboardInterrupt`` as a Ctrl-C does); a process that nobody stops exits with status 3
    after ``SYMMOTOR_PAUSE_MAX`` seconds (600 by default), a guard against a hung test;
``SYMMOTOR_SLOW=SECONDS``
    sleep that long at every event: the whole work slowed down, to show that a fault test
    gives the same verdict on a slow machine.

An event's name is ``SECTION: WHAT`` inside a section of ``symmotor reproduce`` (the scope
set by :func:`scope`) and ``WHAT`` elsewhere, for example ``task1: set 3 of task1
written``. Forked worker processes inherit the scope and the variables.

Examples
--------
>>> import os
>>> os.environ["SYMMOTOR_EVENTS"] = "1"
>>> with scope("demo"):
...     event("figure a written")          # stderr: symmotor-event: demo: figure a written
>>> del os.environ["SYMMOTOR_EVENTS"]
"""
from __future__ import annotations

import contextlib
import math
import os
import sys
import time

__all__ = ["event", "scope"]

_scope: list[str] = []
_paused_once: list[str] = []


def _seconds(var, default):
    text = os.environ.get(var, "")
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{var}={text!r}: expected a number of seconds >= 0")
    return value


@contextlib.contextmanager
def scope(name: str):
    """Prefix ``name: `` to the events announced inside the block.

    Parameters
    ----------
    name : str
        Usually the name of a ``symmotor reproduce`` section.
    """
    _scope.append(str(name))
    try:
        yield
    finally:
        _scope.pop()


def event(what: str) -> None:
    """Announce that the work reached the point ``what`` (see the module docstring).

    Parameters
    ----------
    what : str
        What has just happened, in words (``"set 3 of task1 written"``).

    Raises
    ------
    ValueError
        ``SYMMOTOR_SLOW`` or ``SYMMOTOR_PAUSE_MAX`` is not a number of seconds >= 0.
    """
    env = os.environ
    if not ("SYMMOTOR_EVENTS" in env or "SYMMOTOR_PAUSE_AT" in env or "SYMMOTOR_SLOW" in env):
        return
    name = f"{_scope[-1]}: {what}" if _scope else str(what)
    slow = _seconds("SYMMOTOR_SLOW", 0.0)
    if slow:
        time.sleep(slow)
    pause = [p for p in env.get("SYMMOTOR_PAUSE_AT", "").split("|") if p]
    if name in pause and not _paused_once:
        _paused_once.append(name)
        print(f"symmotor-event: {name} (paused)", file=sys.stderr, flush=True)
        limit = _seconds("SYMMOTOR_PAUSE_MAX", 600.0)
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:     # a signal ends the wait (and the process)
            time.sleep(min(1.0, max(deadline - time.monotonic(), 0.0)))
        print(f"symmotor: paused at {name!r} for {limit:g} s and not stopped; exiting",
              file=sys.stderr, flush=True)
        os._exit(3)
    if env.get("SYMMOTOR_EVENTS"):
        print(f"symmotor-event: {name}", file=sys.stderr, flush=True)
