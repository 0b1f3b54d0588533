"""``analysis/compare_results.py``: every numeric leaf compared, noise and digits apart."""
import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "analysis" / "compare_results.py"


def run(tmp_path, a, b, *args):
    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_text(json.dumps(a))
    pb.write_text(json.dumps(b))
    return subprocess.run([sys.executable, str(SCRIPT), str(pa), str(pb), *args],
                          capture_output=True, text=True)


def test_identical_runs_pass_and_timing_is_skipped(tmp_path):
    a = {"s": {"x": [1.0, 2.5], "wall_s": 3.0, "note": "ok", "flag": True}}
    b = {"s": {"x": [1.0, 2.5], "wall_s": 9.0, "note": "ok", "flag": True}}
    proc = run(tmp_path, a, b)
    assert proc.returncode == 0, proc.stdout
    assert "s: 2 numeric leaves, 0 differ beyond 0" in proc.stdout


def test_differences_are_counted_with_digits_noise_and_missing_apart(tmp_path):
    a = {"s": {"x": 1.2344, "y": 1.0, "z": 3e-14, "gone": 1.0, "t": "a"}}
    b = {"s": {"x": 1.2346, "y": 1.0 + 1e-12, "z": -5e-14, "t": "b"}}
    proc = run(tmp_path, a, b, "--tol", "1e-9")
    assert proc.returncode == 1
    line = proc.stdout.splitlines()[0]
    assert "3 numeric leaves, 2 differ beyond 1e-09" in line  # x and z; y within tol
    assert "1 differ at 4 significant digits (1 more below 1e-12 in both)" in line
    assert "1 other leaves differ, 1 missing" in line
    assert "s.x: 1.2344 -> 1.2346" in proc.stdout and "s.t: 'a' -> 'b'" in proc.stdout
    assert run(tmp_path, a, b, "--sections", "nope").returncode == 2
