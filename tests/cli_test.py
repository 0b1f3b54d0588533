"""Tests of the command line ``symmotor reproduce`` (run as ``python -m symmotor``), and
property-based tests of its option parsing (:func:`symmotor.cli.parse_plan`)."""
import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from symmotor.cli import parse_plan
from symmotor.reproduce.report import PlanError, Section
from tests.fault_points import sigint_default, start_paused, symmotor

from symmotor.model.simulate import openloop_reaches, rms_error
from symmotor.model.trajectory import targets

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run_cli(*args, cwd=None):
    """Run ``python -m symmotor ARGS`` and return the completed process."""
    return subprocess.run([sys.executable, "-m", "symmotor", *args], capture_output=True,
                          text=True, timeout=120, cwd=cwd)


@pytest.fixture(scope="module")
def openloop_run(tmp_path_factory):
    """One ``reproduce --only openloop --json`` run shared by the tests below (the name is
    given twice: it runs once)."""
    out = tmp_path_factory.mktemp("reproduce") / "out"
    proc = run_cli("reproduce", "--only", "openloop, openloop", "--json", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return proc, out


@pytest.mark.slow
def test_json_mode_prints_only_json(openloop_run):
    proc, _ = openloop_run
    results = json.loads(proc.stdout)  # the whole of stdout, nothing else
    assert set(results) == {"openloop"}
    rms = results["openloop"]["rms_cm"]
    assert set(rms) >= {"unperturbed", "curl"}
    assert all(isinstance(v, float) for v in rms.values())
    assert "[openloop]" in proc.stderr  # progress goes to stderr


def test_json_numbers_are_the_library_numbers(openloop_run):
    rms = json.loads(openloop_run[0].stdout)["openloop"]["rms_cm"]
    for name, b_c in (("unperturbed", 0.0), ("curl", 40.0)):
        r = openloop_reaches(targets(), field={"b_c": b_c})
        assert rms[name] == pytest.approx(100 * rms_error(r.x, r.xd)[0], rel=1e-9)


def test_writes_results_report_and_figures(openloop_run):
    proc, out = openloop_run
    assert json.loads((out / "results.json").read_text()) == json.loads(proc.stdout)
    report = (out / "report.md").read_text()
    rms = json.loads(proc.stdout)["openloop"]["rms_cm"]
    for name, thesis in (("unperturbed", "2"), ("curl", "3.5")):
        row = re.search(rf"^\|\s*openloop\s*\|[^|]*\b{name}\b[^|]*\|\s*{thesis}(\.0*)?\s*\|"
                        r"\s*([-+.\deE]+)\s*\|$", report, re.M)
        assert row, f"no table row for {name} with thesis value {thesis}"
        assert float(row.group(2)) == pytest.approx(rms[name], rel=1e-3)
    figs = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", report)
    assert len(figs) >= 3
    for rel in figs:
        data = (out / rel).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 5000, rel
    assert sorted(p.name for p in (out / "figures").glob("*.png")) == \
        sorted(Path(f).name for f in figs)


def test_repeated_section_runs_once_and_says_so(openloop_run):
    proc, _ = openloop_run
    assert proc.stderr.count("[openloop] start") == 1
    assert re.search(r"^symmotor: note: .*'openloop' more than once", proc.stderr, re.M)


def _one_error_line(proc):
    """The stderr of a refused or failed command: ends in one ``symmotor: error:`` line,
    no traceback."""
    assert "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("symmotor: error: ")
    assert proc.stderr.count("symmotor: error:") == 1
    return last


@pytest.mark.parametrize("args, words", [
    (["--only", "openloop,nosuchsection"], ["'nosuchsection'", "openloop", "task1"]),
    (["--only", ""], ["no section named ''"]),
    (["--only", ","], ["no section named ''", "','"]),
    (["--only", "openloop", "--set", "strategy=bayes"], ["'strategy'", "none"]),
    (["--only", "openloop", "--set", "gating.usage_scale=abc"], ["'gating.usage_scale'"]),
    (["--only", "openloop", "--set", "novalue"], ["'novalue'", "KEY=VALUE"]),
])
@pytest.mark.slow
def test_invalid_plan_exits_2_before_running(tmp_path, args, words):
    proc = run_cli("reproduce", *args, "--json", "--out", str(tmp_path / "out"))
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    line = _one_error_line(proc)
    for w in words:
        assert w in line, line
    assert "start" not in proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_out_naming_a_file_is_refused(tmp_path):
    (tmp_path / "afile").write_text("keep me")
    proc = run_cli("reproduce", "--only", "openloop", "--out", str(tmp_path / "afile"))
    assert proc.returncode == 2
    assert "existing file" in _one_error_line(proc)
    proc = run_cli("reproduce", "--only", "openloop", "--out", str(tmp_path / "afile" / "x"))
    assert proc.returncode == 2 and "inside the file" in _one_error_line(proc)
    assert (tmp_path / "afile").read_text() == "keep me"


@pytest.mark.slow
def test_bench_out_naming_a_folder_is_refused_before_work(tmp_path):
    proc = run_cli("bench", "--quick", "--out", str(tmp_path))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [_one_error_line(proc)]  # no work began
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_failed_section_is_recorded_exit_1_json_still_only_json(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "figures").write_text("")  # savefig cannot create the folder: the section fails
    proc = run_cli("reproduce", "--only", "openloop", "--json", "--out", str(out))
    assert proc.returncode == 1
    results = json.loads(proc.stdout)
    assert results == json.loads((out / "results.json").read_text())
    assert set(results["openloop"]) == {"error", "type"}
    line = _one_error_line(proc)
    assert "openloop" in line and results["openloop"]["type"] in line
    debug = run_cli("reproduce", "--only", "openloop", "--debug", "--out", str(out))
    assert debug.returncode == 1 and "Traceback" in debug.stderr
    assert debug.stderr.strip().splitlines()[-1].startswith("symmotor: error: ")


@pytest.mark.slow
def test_ctrl_c_names_the_section_and_exits_130(tmp_path):
    proc, _ = start_paused(symmotor("reproduce", "--only", "openloop", "--out",
                                    tmp_path / "out"), "openloop: start",
                           preexec_fn=sigint_default)
    proc.send_signal(signal.SIGINT)
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 130, err
    assert err.strip().splitlines()[-1] == ("symmotor: interrupted during section openloop; "
                                            "finished sections and checkpoints are intact")
    assert "Traceback" not in err


@pytest.mark.slow
@pytest.mark.parametrize("to_group", [False, True])
def test_ctrl_c_with_sections_side_by_side_names_them_and_exits_130(tmp_path, to_group):
    """``--jobs 2``: a terminal's Ctrl-C (the whole process group) or a SIGINT to the
    main process alone stops both running sections, and the message names them."""
    import os
    proc, _ = start_paused(symmotor("reproduce", "--only", "openloop,ideal_responsibility",
                                    "--jobs", "2", "--out", tmp_path / "out"),
                           ["openloop: start", "ideal_responsibility: start"],
                           start_new_session=True, preexec_fn=sigint_default)
    if to_group:
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 130, err
    assert err.strip().splitlines()[-1] == (
        "symmotor: interrupted during section openloop, ideal_responsibility; finished "
        "sections and checkpoints are intact")
    assert "Traceback" not in err


def test_sections_lists_openloop():
    proc = run_cli("sections")
    assert proc.returncode == 0
    assert re.search(r"^openloop\s+Open-loop", proc.stdout, re.M)


# -- option parsing, property-based -------------------------------------------------------
REGISTRY = {"alpha": Section("alpha", None, "Alpha", 1),
            "beta": Section("beta", None, "Beta", 2, ("strategy", "gating.*")),
            "gamma": Section("gamma", None, "Gamma", 3, ("strategy",))}
NAMES = st.sampled_from(["alpha", "beta", "gamma", " beta ", "", "delta", "Alpha"])
ONLY = st.one_of(st.none(), st.text(max_size=20),
                 st.lists(st.one_of(NAMES, st.text(max_size=6)), max_size=5).map(",".join))
KEYS = st.one_of(st.sampled_from(["strategy", "gating.usage_scale", "gating.kappa",
                                  "gating.nosuch", "gating.", "bogus", " strategy"]),
                 st.text(max_size=8))
VALUES = st.one_of(st.sampled_from(["bayes", "softmax", "nosuch", "1.5", "abc", "-1", "nan",
                                    "inf", "1e400", "0", ""]), st.text(max_size=8))
ITEM = st.one_of(st.tuples(KEYS, VALUES).map("=".join), st.text(max_size=12))


def _tokens(only, items):
    toks = set(items) | {i.partition("=")[0].strip() for i in items}
    return toks | ({t.strip() for t in only.split(",")} if only is not None else set())


@pytest.mark.slow
@settings(max_examples=400, deadline=None, database=None)
@given(only=ONLY, items=st.lists(ITEM, max_size=4))
def test_parse_plan_gives_a_plan_or_one_line_naming_the_token(only, items):
    try:
        names, options = parse_plan(only, items, REGISTRY)
    except PlanError as exc:
        msg = str(exc)
        assert len(msg.splitlines()) == 1 and msg == msg.strip()
        assert exc.token in _tokens(only, items)
        assert repr(exc.token) in msg
        if msg.startswith("--only"):
            assert "no section named" in msg and only is not None
            assert exc.token in {t.strip() for t in only.split(",")}
        else:
            assert msg.startswith("--set ") and exc.token in _tokens(None, items)
        return
    assert names and len(set(names)) == len(names) and set(names) <= set(REGISTRY)
    assert names == sorted(names, key=lambda n: REGISTRY[n].order)
    accepted = {p for n in names for p in REGISTRY[n].options}
    for key, value in options.items():
        assert key == "strategy" and "strategy" in accepted or \
            key.startswith("gating.") and "gating.*" in accepted
        if key.startswith("gating."):
            assert float(value) > 0


@pytest.mark.parametrize("only, items, token, words", [
    ("", [], "", ["--only ''", "no section named ''"]),
    (",", [], "", ["no section named ''"]),
    ("alpha,,beta", [], "", ["no section named ''"]),
    ("alpha,delta", [], "delta", ["no section named 'delta'", "alpha, beta, gamma"]),
    ("alpha", ["strategy=bayes"], "strategy", ["'strategy'", "keys accepted: none"]),
    ("beta", ["gating.usage_scale=abc"], "gating.usage_scale", ["'abc'", "number"]),
    ("beta", ["gating.nosuch=1"], "gating.nosuch", ["no field 'nosuch'"]),
    ("gamma", ["gating.kappa=1"], "gating.kappa", ["keys accepted: strategy"]),
    ("beta", ["strategy=bayes", "strategy=softmax"], "strategy=softmax", ["already set"]),
    (None, ["=1"], "=1", ["KEY=VALUE"]),
])
def test_parse_plan_errors(only, items, token, words):
    with pytest.raises(PlanError) as info:
        parse_plan(only, items, REGISTRY)
    assert info.value.token == token
    for w in words:
        assert w in str(info.value)


def test_parse_plan_valid():
    notes = []
    assert parse_plan(" gamma,beta,gamma ", ["strategy = bayes", "gating.kappa=3"], REGISTRY,
                      notes) == (["beta", "gamma"], {"strategy": "bayes", "gating.kappa": "3"})
    assert len(notes) == 1 and "'gamma'" in notes[0]
    assert parse_plan(None, None, REGISTRY) == (["alpha", "beta", "gamma"], {})
