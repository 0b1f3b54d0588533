"""Fault injection: ``symmotor reproduce`` killed (SIGKILL) at a random event of its second
section keeps the first section's results, and a rerun ends with the results of an
uninterrupted run; with sections side by side (``--jobs 2``) the killed run's workers die
with it and a rerun ends the same. The kill points are events of the work
(:mod:`symmotor.util.events`), drawn from an uninterrupted run's list, never delays."""
import json
import os
import random
import signal
import subprocess
import sys

import pytest
from tests.fault_points import events_of, start_paused, symmotor, wait_gone
from symmotor.reproduce.compare import numeric_leaves

SECTIONS = "openloop,ideal_responsibility"
SEED = int(os.environ.get("SYMMOTOR_FAULT_SEED", "20240611"))


def reproduce_cmd(out, jobs=1):
    return symmotor("reproduce", "--quick", "--only", SECTIONS, "--out", out, "--jobs", jobs)


def reproduce(out, jobs=1):
    return subprocess.Popen(reproduce_cmd(out, jobs), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def inside(events, name):
    """The events of section ``name`` from its start to before its result is written."""
    return [e for e in events if e.startswith(f"{name}: ") and e != f"{name}: result written"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run: its events and results."""
    out = tmp_path_factory.mktemp("reference")
    events = events_of(reproduce_cmd(out))
    return events, json.loads((out / "results.json").read_text())


@pytest.fixture(params=["full speed", "slowed down"])
def speed(request, monkeypatch):
    """The run at full speed, and with every event of it slowed down (``SYMMOTOR_SLOW``):
    the same verdicts."""
    if request.param == "slowed down":
        monkeypatch.setenv("SYMMOTOR_SLOW", "0.2")
    return request.param


@pytest.mark.slow
def test_sigkill_during_second_section_then_rerun(tmp_path, reference, speed):
    events, expected = reference
    point = random.Random(SEED).choice(inside(events, "ideal_responsibility"))
    out = tmp_path / "out"
    victim, _ = start_paused(reproduce_cmd(out), point)
    victim.send_signal(signal.SIGKILL)
    assert victim.wait(timeout=60) == -signal.SIGKILL
    survived = json.loads((out / "results.json").read_text())  # never half-written
    assert list(survived) == ["openloop"], point
    assert numeric_leaves(survived["openloop"]) == numeric_leaves(expected["openloop"])

    rerun = reproduce(out)
    assert rerun.wait(timeout=120) == 0, rerun.stderr.read()
    final = json.loads((out / "results.json").read_text())
    assert list(final) == list(expected)
    assert numeric_leaves(final) == numeric_leaves(expected)
    assert numeric_leaves(final)  # the comparison compared something
    parts = json.loads((out / "report_parts.json").read_text())
    assert list(parts) == list(final)
    md = (out / "report.md").read_text()
    assert md.count("\n## ") == 3 and "\n## Wall time per section" in md  # 2 sections


def _processes_writing(out):
    """Pids of processes whose command line names ``out`` (forked workers share it)."""
    pids = []
    for proc in os.listdir("/proc"):
        try:
            with open(f"/proc/{proc}/cmdline", "rb") as f:
                if str(out).encode() in f.read():
                    pids.append(int(proc))
        except (OSError, ValueError):
            continue
    return pids


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workers die with the "
                    "parent on Linux only")
def test_sigkill_during_side_by_side_sections_then_rerun(tmp_path, reference):
    events, expected = reference
    rng = random.Random(SEED + 1)
    points = [rng.choice(inside(events, name)) for name in SECTIONS.split(",")]
    out = tmp_path / "out"
    victim, _ = start_paused(reproduce_cmd(out, jobs=2), points)  # both workers paused
    victim.send_signal(signal.SIGKILL)
    assert victim.wait(timeout=60) == -signal.SIGKILL
    wait_gone(_processes_writing(out))   # the workers die with it
    assert _processes_writing(out) == []  # no worker outlives the killed run
    assert not (out / "results.json").exists(), points  # both were stopped inside

    rerun = reproduce(out, jobs=2)
    assert rerun.wait(timeout=120) == 0, rerun.stderr.read()
    final = json.loads((out / "results.json").read_text())
    assert list(final) == list(expected)
    assert numeric_leaves(final) == numeric_leaves(expected) and numeric_leaves(final)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux only")
def test_a_worker_dies_with_its_parent(tmp_path):
    """The worker set-up of ``run_sections(jobs=N)``: a process that called it is killed
    when its parent is."""
    code = (
        "import os, sys, time\n"
        "from symmotor.reproduce.report import _die_with_parent\n"
        "pid = os.fork()\n"
        "if pid == 0:\n"
        "    _die_with_parent()\n"
        "    print('armed', os.getpid(), flush=True)\n"
        "    time.sleep(600)\n"
        "    os._exit(0)\n"
        "time.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    word, child = parent.stdout.readline().split()  # the child has set its death signal
    child = int(child)
    assert word == "armed" and _running(child)
    parent.kill()
    parent.wait()
    wait_gone([child])   # the kernel kills it with its parent
    assert not _running(child)


def _running(pid):
    """Whether ``pid`` exists and is not a zombie waiting to be reaped."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
