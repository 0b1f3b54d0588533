"""Tests of the reproduce results layer: merged, atomic, locked; failures recorded; options
declared and validated; output files honour the umask."""
import json
import multiprocessing
import os
import subprocess
import sys
import textwrap

import pytest

from symmotor.reproduce import report
from symmotor.reproduce.report import (PlanError, Section, SectionFailed, SectionInterrupted,
                                       check_plan, run_sections)
from symmotor.util.io import write_atomic


def _ok(value):
    def run(ctx):
        ctx.row(f"value of {ctx.current}", 1.0, value)
        ctx.note(f"note of {ctx.current}")
        return {"value": value, "options": dict(ctx.options)}
    return run


def _raise(exc):
    def run(ctx):
        ctx.note("recorded before the failure")
        raise exc
    return run


def registry(**funcs):
    """Sections named after the keywords, run in keyword order, accepting strategy,
    gating.* and cycle_proof options."""
    return {name: Section(name, f, f"Title {name}", i, ("strategy", "gating.*", "cycle_proof"))
            for i, (name, f) in enumerate(funcs.items())}


def load(out):
    return (json.loads((out / "results.json").read_text()),
            json.loads((out / "report_parts.json").read_text()),
            (out / "report.md").read_text())


def test_only_keeps_other_sections_and_report_is_merged(tmp_path):
    reg = registry(a=_ok(1.5), b=_ok(2.5))
    run_sections(["b"], tmp_path, registry=reg)
    results, text = run_sections(["a"], tmp_path, registry=reg)
    on_disk, parts, md = load(tmp_path)
    assert list(results) == list(on_disk) == list(parts) == ["a", "b"]  # run order
    assert json.loads(text) == on_disk
    assert on_disk["a"]["value"] == 1.5 and on_disk["b"]["value"] == 2.5
    assert "## Title a" in md and "## Title b" in md
    assert "| a | value of a | 1 | 1.5 |" in md and "| b | value of b | 1 | 2.5 |" in md
    assert md.index("## Title a") < md.index("## Title b")


class Clocks:
    """Wall and CPU clocks that advance only when a section says so: the times a report
    states are checked exactly, whatever the machine's speed."""

    def __init__(self):
        self.wall, self.cpu = 1000.0, 50.0

    def spend(self, wall, cpu):
        self.wall += wall
        self.cpu += cpu


def test_report_ends_with_the_wall_and_cpu_time_of_each_section(tmp_path, monkeypatch):
    import time
    from types import SimpleNamespace
    clocks = Clocks()
    monkeypatch.setattr(report, "time", SimpleNamespace(time=lambda: clocks.wall,
                                                        strftime=time.strftime))
    monkeypatch.setattr(report, "_cpu_time", lambda: clocks.cpu)

    def waits(ctx):      # 2 s waiting
        clocks.spend(wall=2.0, cpu=0.25)
        return {}

    def busy(ctx):       # 3 s on 1.5 cores
        clocks.spend(wall=3.0, cpu=4.5)
        return {}
    reg = registry(a=waits, b=busy)
    run_sections(["a", "b"], tmp_path, registry=reg)
    _, parts, md = load(tmp_path)
    assert (parts["a"]["wall_s"], parts["a"]["cpu_s"]) == (2.0, 0.25)
    assert (parts["b"]["wall_s"], parts["b"]["cpu_s"]) == (3.0, 4.5)
    table = md[md.index("## Wall time per section"):]
    rows = [line.split("|")[1:5] for line in table.splitlines() if line.startswith("| ")]
    assert [[c.strip() for c in r] for r in rows] == [
        ["section", "wall time [s]", "CPU time [s]", "CPU / wall"],
        ["a", "2.0", "0.2", "0.12"], ["b", "3.0", "4.5", "1.50"],
        ["all of the above", "5.0", "4.8", "0.95"]]


def test_the_cpu_clock_counts_this_process_and_its_waited_children():
    """``_cpu_time`` is the clock of the report's CPU column: it grows by the CPU a child
    used once the child has been waited for."""
    before = report._cpu_time()
    subprocess.run([sys.executable, "-c", "sum(i * i for i in range(3_000_000))"],
                   check=True)
    assert report._cpu_time() > before


def test_failure_is_recorded_and_the_rest_still_runs(tmp_path):
    reg = registry(a=_ok(1.0), boom=_raise(RuntimeError("kaput\nsecond line")), c=_ok(3.0))
    run_sections(["boom"], tmp_path, registry=registry(boom=_ok(9.0)))  # an older success
    with pytest.raises(SectionFailed) as info:
        run_sections(["a", "boom", "c"], tmp_path, registry=reg)
    results, parts, md = load(tmp_path)
    assert results["boom"] == {"error": "kaput\nsecond line", "type": "RuntimeError"}
    assert results["a"]["value"] == 1.0 and results["c"]["value"] == 3.0
    assert info.value.results == results and json.loads(info.value.text) == results
    assert "boom (RuntimeError: kaput second line)" in str(info.value)
    assert "\n" not in str(info.value)
    assert "RuntimeError: kaput" in parts["boom"]["traceback"]
    assert parts["boom"]["notes"] == ["recorded before the failure"]
    assert "This section failed" in md


def test_interrupt_names_the_section_and_keeps_what_finished(tmp_path):
    reg = registry(a=_ok(1.0), b=_raise(KeyboardInterrupt()), c=_ok(3.0))
    with pytest.raises(SectionInterrupted) as info:
        run_sections(["a", "b", "c"], tmp_path, registry=reg)
    assert isinstance(info.value, KeyboardInterrupt) and info.value.section == "b"
    assert list(load(tmp_path)[0]) == ["a"]


def test_unserialisable_result_is_a_section_failure(tmp_path):
    reg = registry(a=lambda ctx: {"x": object()}, b=lambda ctx: [1])
    with pytest.raises(SectionFailed):
        run_sections(["a", "b"], tmp_path, registry=reg)
    results = load(tmp_path)[0]
    assert results["a"]["type"] == "TypeError" and results["b"]["type"] == "TypeError"


def test_options_reach_the_section_and_are_recorded(tmp_path):
    from symmotor.control.gating import STRATEGIES
    name = sorted(STRATEGIES)[0]
    opts = {"strategy": name, "gating.usage_scale": "50"}
    results, _ = run_sections(["a"], tmp_path, options=opts, registry=registry(a=_ok(1.0)))
    assert results["a"]["options"] == opts
    assert load(tmp_path)[1]["a"]["options"] == opts


@pytest.mark.parametrize("options, words", [
    ({"bogus": "1"}, ["'bogus'", "strategy", "gating.*"]),
    ({"gating.usage_scale": "abc"}, ["gating.usage_scale", "'abc'", "number"]),
    ({"gating.usage_scale": "-1"}, ["gating.usage_scale", "'-1'", "> 0"]),
    ({"gating.usage_scale": "inf"}, ["gating.usage_scale", "'inf'", "finite"]),
    ({"gating.nosuch": "1"}, ["gating.nosuch", "no field 'nosuch'", "usage_scale"]),
    ({"strategy": "nosuch"}, ["strategy", "'nosuch'", "softmax"]),
    ({"cycle_proof": "no"}, ["cycle_proof", "'no'", "on or off"]),
])
def test_bad_option_is_rejected_before_running(tmp_path, options, words):
    ran = []
    reg = registry(a=lambda ctx: ran.append(1) or {})
    with pytest.raises(PlanError) as info:
        run_sections(["a"], tmp_path, options=options, registry=reg)
    for w in words:
        assert w in str(info.value)
    assert not ran and not (tmp_path / "results.json").exists()


def test_sections_accept_no_keys_unless_declared():
    reg = {"plain": Section("plain", None, "Plain", 1)}
    with pytest.raises(PlanError, match=r"'strategy'.*keys accepted: none"):
        check_plan(["plain"], {"strategy": "bayes"}, reg)
    with pytest.raises(PlanError, match="no section named 'nosuch'; known: plain"):
        check_plan(["plain", "nosuch"], {}, reg)


def test_declaring_an_unregistered_option_is_an_error():
    with pytest.raises(ValueError, match="no validator"):
        report.section("never_registered", options=("no_such_key",))
    assert "never_registered" not in report.SECTIONS


def test_output_folder_naming_a_file_is_rejected(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(PlanError, match="existing file"):
        run_sections(["a"], tmp_path / "f", registry=registry(a=_ok(1.0)))


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_write_atomic_honours_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        write_atomic(tmp_path / "x.json", "{}")
    finally:
        os.umask(old)
    assert (tmp_path / "x.json").stat().st_mode & 0o777 == mode
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]  # no temporary left


WRITER = textwrap.dedent("""
    import sys
    from pathlib import Path
    from symmotor.reproduce.report import Section, run_sections
    out, tag, n = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    print("ready", flush=True)
    assert sys.stdin.readline() == "go\\n"   # both writers start together
    reg = {f"{tag}{i}": Section(f"{tag}{i}", lambda ctx: {"who": ctx.current}, "t", i)
           for i in range(n)}
    run_sections(list(reg), out, registry=reg)
""")


@pytest.mark.slow
def test_concurrent_runs_on_one_folder_lose_nothing(tmp_path):
    out, n = tmp_path / "out", 25
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(out), tag, str(n)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for tag in "xy"]
    for p in procs:
        assert p.stdout.readline() == "ready\n", p.stderr.read()
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    for p in procs:
        assert p.wait(timeout=60) == 0, p.stderr.read()
    results, parts, md = load(out)
    names = {f"{t}{i}" for t in "xy" for i in range(n)}
    assert set(results) == set(parts) == names
    assert all(results[k]["who"] == k for k in names)
    assert md.count("\n## t\n") == 2 * n
    assert sorted(p.name for p in out.iterdir()) == [".results.lock", "report.md",
                                                     "report_parts.json", "results.json"]


# -- sections side by side (jobs > 1) ------------------------------------------------------
def _together(value, barrier=None):
    """A section that, given a ``barrier`` (of the fork context, so that forked workers
    share it), returns only once every party has reached it: the sections ran side by
    side. Its timeout is a guard: a section that runs alone fails with
    ``BrokenBarrierError``."""
    def run(ctx):
        if barrier is not None:
            barrier.wait()
        ctx.note(f"pid {os.getpid()}")
        return {"value": value, "pid": os.getpid()}
    return run


def _die(ctx):
    os.kill(os.getpid(), 9)


def test_jobs_run_sections_side_by_side_with_the_serial_results(tmp_path):
    met = multiprocessing.get_context("fork").Barrier(3, timeout=120)
    reg = registry(a=_together(1.0, met), b=_together(2.0, met), c=_together(3.0, met),
                   d=_ok(4.0))
    both, text = run_sections(list(reg), tmp_path / "par", registry=reg, jobs=3)
    assert list(both) == ["a", "b", "c", "d"] and json.loads(text) == both  # a, b, c met
    serial, _ = run_sections(list(reg), tmp_path / "serial", registry=registry(
        a=_together(1.0), b=_together(2.0), c=_together(3.0), d=_ok(4.0)))
    assert [both[n]["value"] for n in reg] == [serial[n]["value"] for n in reg]
    assert len({both[n]["pid"] for n in "abc"}) == 3 and os.getpid() not in \
        {both[n]["pid"] for n in "abc"}
    _, parts, md = load(tmp_path / "par")
    assert [parts[n]["jobs"] for n in reg] == [3] * 4
    assert "Sections ran up to 3 at a time" in md
    assert "Sections ran up to" not in load(tmp_path / "serial")[2]


def test_jobs_side_by_side_is_not_serial(tmp_path):
    """The check above could fail: a section that needs another running beside it fails
    when the sections run one at a time."""
    folder = tmp_path / "running"
    folder.mkdir()

    def alone(ctx):
        (folder / ctx.current).touch()
        if len(list(folder.iterdir())) < 2:
            raise RuntimeError("ran alone")
        return {}
    with pytest.raises(SectionFailed):
        run_sections(["a", "b"], tmp_path / "out", registry=registry(a=alone, b=alone))
    assert load(tmp_path / "out")[0]["a"]["error"] == "ran alone"


def test_jobs_record_failures_and_dead_workers_and_run_the_rest(tmp_path):
    reg = registry(a=_ok(1.0), boom=_raise(RuntimeError("kaput")), dead=_die, c=_ok(3.0))
    with pytest.raises(SectionFailed) as info:
        run_sections(list(reg), tmp_path, registry=reg, jobs=2)
    results, parts, md = load(tmp_path)
    assert results["a"]["value"] == 1.0 and results["c"]["value"] == 3.0
    assert results["boom"] == {"error": "kaput", "type": "RuntimeError"}
    assert results["dead"]["type"] == "WorkerDied" and "signal 9" in results["dead"]["error"]
    assert sorted(info.value.failures) == ["boom", "dead"]
    assert "**This section failed**" in md


def test_jobs_must_be_a_positive_integer(tmp_path):
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match=f"jobs must be an integer >= 1, got {bad!r}"):
            run_sections(["a"], tmp_path, registry=registry(a=_ok(1.0)), jobs=bad)


def test_jobs_start_a_section_after_the_sections_it_reuses(tmp_path):
    """``after``: b reuses what a trains, so the free slot takes c (registered later)
    first, and b starts only once a has finished: a ends only after c has started, and b
    finds a's result on disk when it starts."""
    c_started = multiprocessing.get_context("fork").Event()   # shared by forked workers

    def a(ctx):
        return {"saw_c": c_started.wait(120)}   # the timeout is a guard

    def b(ctx):
        done = json.loads((ctx.out / "results.json").read_text()) if (
            ctx.out / "results.json").exists() else {}
        return {"a_done": "a" in done}

    def c(ctx):
        c_started.set()
        return {}
    reg = {"a": Section("a", a, "A", 0), "b": Section("b", b, "B", 1, after=("a",)),
           "c": Section("c", c, "C", 2)}
    res, _ = run_sections(["a", "b", "c"], tmp_path / "out", registry=reg, jobs=2)
    assert res["a"]["saw_c"] and res["b"]["a_done"]
    assert list(res) == ["a", "b", "c"]
    alone, _ = run_sections(["b"], tmp_path / "alone", registry=reg, jobs=2)  # a not run
    assert set(alone) == {"b"} and not alone["b"]["a_done"]
