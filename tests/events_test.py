"""The events of the work (:mod:`symmotor.util.events`): announced, paused at, slowed
down, only when the environment asks; bad values named."""
import os
import signal
import subprocess
import sys

import pytest

from tests.fault_points import sigint_default, start_paused
from symmotor.util import events

SCRIPT = ("from symmotor.util.events import event, scope\n"
          "with scope('sec'):\n"
          "    event('one')\n"
          "    event('two')\n"
          "print('finished', flush=True)\n")


@pytest.fixture(autouse=True)
def quiet(monkeypatch):
    for var in ("SYMMOTOR_EVENTS", "SYMMOTOR_PAUSE_AT", "SYMMOTOR_SLOW", "SYMMOTOR_PAUSE_MAX"):
        monkeypatch.delenv(var, raising=False)


def test_nothing_is_printed_unless_asked(capsys, monkeypatch):
    events.event("quiet")
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("SYMMOTOR_EVENTS", "1")
    with events.scope("task1"):
        events.event("set 3 of task1 written")
    events.event("outside")
    assert capsys.readouterr().err.splitlines() == [
        "symmotor-event: task1: set 3 of task1 written", "symmotor-event: outside"]


def test_slow_sleeps_at_every_event(monkeypatch):
    slept = []
    monkeypatch.setattr(events.time, "sleep", slept.append)
    monkeypatch.setenv("SYMMOTOR_SLOW", "0.25")
    events.event("a")
    events.event("b")
    assert slept == [0.25, 0.25]


@pytest.mark.parametrize("bad", ["x", "-1", "nan", "inf"])
def test_bad_seconds_are_named(monkeypatch, bad):
    monkeypatch.setenv("SYMMOTOR_SLOW", bad)
    with pytest.raises(ValueError, match=rf"SYMMOTOR_SLOW='{bad}': expected a number"):
        events.event("a")


def test_a_pause_lasts_until_a_signal():
    proc, lines = start_paused([sys.executable, "-c", SCRIPT], "sec: two",
                               preexec_fn=sigint_default)
    assert lines[-1] == "symmotor-event: sec: two (paused)\n"
    proc.send_signal(signal.SIGINT)      # as a Ctrl-C
    err = proc.stderr.read()
    assert proc.wait(timeout=60) != 0 and "KeyboardInterrupt" in err


def test_an_unstopped_pause_ends_the_process_and_other_names_run_through(monkeypatch):
    monkeypatch.setenv("SYMMOTOR_PAUSE_MAX", "0")
    run = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "SYMMOTOR_PAUSE_AT": "sec: one"})
    assert run.returncode == 3 and run.stdout == ""
    assert "paused at 'sec: one' for 0 s and not stopped" in run.stderr
    run = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "SYMMOTOR_PAUSE_AT": "one"})  # whole
    assert run.returncode == 0 and run.stdout == "finished\n"
