"""Fault injection: ``symmotor reproduce`` killed (SIGKILL) at a random point of its second
section keeps the first section's results, and a rerun ends with the results of an
uninterrupted run."""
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


def reproduce(out, **kw):
    return subprocess.Popen([sys.executable, "-m", "symmotor", "reproduce", "--quick",
                             "--only", SECTIONS, "--out", str(out)],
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
