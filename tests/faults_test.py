"""Fault injection: ``symmotor reproduce`` killed (SIGKILL) at a random point of its second
section keeps the first section's results, and a rerun ends with the results of an
uninterrupted run; with sections side by side (``--jobs 2``) the killed run's workers die
with it and a rerun ends the same."""
import json
import pytest
import os
import random
import signal
import subprocess
import sys
import time
from leaves import numeric_leaves

SECTIONS = "openloop,ideal_responsibility"
SEED = int(os.environ.get("SYMMOTOR_FAULT_SEED", "20240611"))


def reproduce(out, jobs=1, **kw):
    return subprocess.Popen([sys.executable, "-m", "symmotor", "reproduce", "--quick",
                             "--only", SECTIONS, "--out", str(out), "--jobs", str(jobs)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            **kw)


@pytest.mark.slow
def test_sigkill_during_second_section_then_rerun(tmp_path):
    reference = reproduce(tmp_path / "reference")
    assert reference.wait(timeout=120) == 0, reference.stderr.read()
    expected = json.loads((tmp_path / "reference" / "results.json").read_text())

    out = tmp_path / "out"
    delay = random.Random(SEED).uniform(0.0, 1.2)  # the section takes ~2 s
    victim = reproduce(out)
    for line in victim.stderr:
        if "[ideal_responsibility] start" in line:
            break
    time.sleep(delay)
    victim.send_signal(signal.SIGKILL)
    assert victim.wait(timeout=60) == -signal.SIGKILL, f"finished before the kill ({delay} s)"
    survived = json.loads((out / "results.json").read_text())  # never half-written
    assert "openloop" in survived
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
def test_sigkill_during_side_by_side_sections_then_rerun(tmp_path):
    reference = reproduce(tmp_path / "reference")
    assert reference.wait(timeout=120) == 0, reference.stderr.read()
    expected = json.loads((tmp_path / "reference" / "results.json").read_text())

    out = tmp_path / "out"
    delay = random.Random(SEED + 1).uniform(0.0, 1.2)
    victim = reproduce(out, jobs=2)
    started = set()
    for line in victim.stderr:
        started |= {name for name in SECTIONS.split(",") if f"[{name}] start" in line}
        if len(started) == 2:
            break
    time.sleep(delay)
    victim.send_signal(signal.SIGKILL)
    assert victim.wait(timeout=60) == -signal.SIGKILL
    deadline = time.time() + 2  # the sections alone take longer
    while _processes_writing(out) and time.time() < deadline:
        time.sleep(0.1)
    assert _processes_writing(out) == []  # no worker outlives the killed run
    survived = json.loads((out / "results.json").read_text()) if (
        out / "results.json").exists() else {}
    for name, res in survived.items():  # whatever finished is complete
        assert numeric_leaves(res) == numeric_leaves(expected[name])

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
        "    time.sleep(60)\n"
        "    os._exit(0)\n"
        "print(pid, flush=True)\n"
        "time.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    time.sleep(0.5)  # the child has set its death signal
    assert _running(child)
    parent.kill()
    parent.wait()
    deadline = time.time() + 5
    while _running(child) and time.time() < deadline:
        time.sleep(0.05)
    assert not _running(child)


def _running(pid):
    """Whether ``pid`` exists and is not a zombie waiting to be reaped."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
