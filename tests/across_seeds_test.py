"""analysis/repertoire_across_seeds.py: the tally of finished sweep jobs (made-up jobs)."""
import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("across", ROOT / "analysis"
                                              / "repertoire_across_seeds.py")
across = importlib.util.module_from_spec(spec)
spec.loader.exec_module(across)


def _evidence(fav1, fav2, sig2_1):
    return {"context1": {f"module_{d}": {"favoured": f} for d, f in zip((1, 2), fav1)},
            "context2": {f"module_{d}": {"favoured": f} for d, f in zip((1, 2), fav2)},
            "sig2": [sig2_1, 0.2]}


def _job(folder, name, seed, point, outcome, evidence):
    d = folder / "jobs" / name
    d.mkdir(parents=True)
    (d / "job.json").write_text(json.dumps({"status": "ok", "seed": seed, "point": point}))
    st = {"outcome": outcome, "stability": {"context1": {"multiplier": 0.1},
                                            "context2": {"multiplier": -0.3}},
          "evidence": evidence}
    (d / "results.json").write_text(json.dumps(
        {"task3_stable": {"comparison": {point["strategy"]: st}}}))


def test_grid_axes_are_named_and_evidence_tallied(tmp_path):
    _job(tmp_path, "a", 0, {"strategy": "contextual", "id_velocity": "measured"},
         "retained", _evidence((1, 1), (2, 2), 0.3))
    _job(tmp_path, "b", 1, {"strategy": "contextual", "id_velocity": "desired"},
         "blended", _evidence((1, 3), (2, 2), 0.03))
    _job(tmp_path, "c", 25, {"strategy": "contextual", "id_velocity": "measured"},
         "blended", _evidence((3, 3), (1, 2), 2.4))
    t = across.tally([tmp_path], chosen={0, 1})["task3_stable"]
    assert set(t) == {"contextual (id_velocity=measured)", "contextual (id_velocity=desired)"}
    m = t["contextual (id_velocity=measured)"]
    assert m["chosen"]["retained"] == [(0, True)]
    assert m["chosen"]["context1_favours_module_1"] == [(0, True)]
    assert m["held-out"]["context1_favours_module_1"] == [(25, False)]
    assert m["held-out"]["context2_favours_module_2"] == [(25, False)]
    assert m["held-out"]["task1_module_sigma2_le_0.5"] == [(25, False)]
    assert m["chosen"]["max_multiplier"] == [(0, 0.3)]
    d = t["contextual (id_velocity=desired)"]["chosen"]
    assert d["context1_favours_module_1"] == [(1, False)]
    assert d["context2_favours_module_2"] == [(1, True)]
    assert any("1 of 1" in line for line in across.table({"task3_stable": t}))
