"""Three contexts with a pool of modules: the recipe's start, the outcome over several
contexts, the engaged spares, and the ``three_contexts`` section in quick mode."""
import json

import numpy as np
import pytest

from symmotor.analysis.retention import CONTEXT_OUTCOMES, classify_contexts, engaged_modules
from symmotor.recipes import pool_task, single_module_task, task3_controller

REFS = {"null": 3.2, "curl+40": 3.0, "curl-40": 3.1}
OWN = {"null": [0.95, 0.03, 0.02, 0.0], "curl+40": [0.02, 0.96, 0.01, 0.01],
       "curl-40": [0.01, 0.02, 0.03, 0.94]}


def test_pool_task_start_is_task1_module_beside_empty_spares(quick_ik, tmp_path):
    ctrl = pool_task(quick_ik, quick=True, checkpoint=tmp_path)
    task1 = single_module_task("task1", quick_ik, quick=True, checkpoint=tmp_path)[0]
    assert ctrl.n == 4 and ctrl.strategy.name == "contextual"
    assert ctrl.lam.tolist() == [0.9, 0.1, 0.0, 0.0]
    assert ctrl.sig2.tolist() == [float(task1.sig2[0]), 10.0, 10.0, 10.0]
    np.testing.assert_array_equal(ctrl.modules[0].fd.W, task1.modules[0].fd.W)
    np.testing.assert_array_equal(ctrl.modules[0].id.W, task1.modules[0].id.W)
    for m in ctrl.modules[1:]:
        assert not np.any(m.fd.W) and not np.any(m.id.W)
        assert m.fd.W.shape == task1.modules[0].fd.W.shape
    np.testing.assert_array_equal(
        ctrl.z, ctrl.strategy.initial_state(4, use=[float(task1.z[0])]))
    use = ctrl.z[:4]   # the competent use (contextual inference keeps experience after it)
    assert use[0] > 0 and not np.any(use[1:])


def test_pool_task_with_one_spare_is_task3s_start(quick_ik, tmp_path):
    pool = pool_task(quick_ik, quick=True, spares=1, strategy="pooled", checkpoint=tmp_path)
    task3 = task3_controller(quick_ik, strategy="pooled", quick=True, checkpoint=tmp_path)
    for name in ("lam", "sig2", "z"):
        np.testing.assert_array_equal(getattr(pool, name), getattr(task3, name))
    for a, b in zip(pool.modules, task3.modules):
        np.testing.assert_array_equal(a.fd.W, b.fd.W)
        np.testing.assert_array_equal(a.id.W, b.id.W)


def test_pool_task_lam0(quick_ik, tmp_path):
    ctrl = pool_task(quick_ik, quick=True, spares=2, lam0=[0.5, 0.25, 0.25],
                     checkpoint=tmp_path)
    assert ctrl.lam.tolist() == [0.5, 0.25, 0.25]


@pytest.mark.parametrize("kwargs,match", [
    ({"spares": 0}, "spares must be an integer >= 1, got 0"),
    ({"spares": 1.5}, "spares must be an integer"),
    ({"lam0": [0.9, 0.1]}, r"lam0 must hold 4 responsibilities .* got \[0.9, 0.1\]"),
    ({"lam0": [[0.9, 0.1]]}, "lam0 must hold 4"),
    ({"lam0": [0.9, 0.1, 0.1, 0.1]}, r"simplex .* got \[0.9, 0.1, 0.1, 0.1\]"),
    ({"lam0": [1.1, -0.1, 0.0, 0.0]}, "simplex"),
    ({"lam0": [np.nan, 1.0, 0.0, 0.0]}, "simplex"),
])
def test_pool_task_refuses_a_bad_start_before_training(kwargs, match):
    with pytest.raises(ValueError, match=match):
        pool_task(None, quick=True, **kwargs)   # no ik: nothing may train


@pytest.mark.parametrize("lams,errors,expected,reason", [
    (OWN, {"null": 3.3, "curl+40": 3.4, "curl-40": 3.8}, "retained", "module of its own"),
    ({**OWN, "curl-40": [0.01, 0.95, 0.02, 0.02]}, None, "shared",
     "module 2 wins contexts curl+40, curl-40"),
    ({**OWN, "curl-40": [0.01, 0.02, 0.47, 0.5]}, None, "blended",
     "no module reaches lambda 0.9 in context curl-40 (largest 0.5)"),
    (OWN, {"null": 3.3, "curl+40": 3.9, "curl-40": 3.1}, "degraded",
     "context curl+40's error is 1.3x its single-module reference (limit 1.25x)"),
])
def test_classify_contexts(lams, errors, expected, reason):
    out = classify_contexts(lams, errors=errors, references=None if errors is None else REFS)
    assert out["outcome"] == expected and expected in CONTEXT_OUTCOMES
    assert reason in out["reason"], out["reason"]
    assert list(out["winners"]) == list(lams)


def test_classify_contexts_limits_and_sequences():
    three = list(OWN.values())
    assert classify_contexts(three)["winners"] == {"1": 1, "2": 2, "3": 4}
    edge = classify_contexts([[0.9, 0.1], [0.1, 0.9]], errors=[1.25, 1.0],
                             references=[1.0, 1.0])
    assert edge["outcome"] == "retained"                       # both limits inclusive
    with pytest.raises(ValueError, match="2 or more contexts"):
        classify_contexts({"a": [1.0, 0.0]})
    with pytest.raises(ValueError, match="same length"):
        classify_contexts([[1.0, 0.0], [1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="one value per context"):
        classify_contexts(OWN, errors={"null": 1.0}, references=REFS)
    with pytest.raises(ValueError, match="together"):
        classify_contexts(OWN, errors=REFS)
    with pytest.raises(ValueError, match="level"):
        classify_contexts(OWN, level=0.5)


def test_engaged_modules():
    hist = [[0.9, 0.1, 0.0], [0.45, 0.5, 0.05], [0.2, 0.3, 0.5]]
    out = engaged_modules(hist)
    assert out == {"engaged": [], "count": 0, "peak_lambda": [0.9, 0.5, 0.5]}   # > 0.5
    assert engaged_modules(hist, level=0.4)["engaged"] == [2, 3]
    assert engaged_modules(hist, first_spare=0, level=0.4)["engaged"] == [1, 2, 3]
    with pytest.raises(ValueError, match="sets, modules"):
        engaged_modules([0.5, 0.5])
    with pytest.raises(ValueError, match="first_spare"):
        engaged_modules(hist, first_spare=4)


def test_spares_option_is_validated():
    from symmotor.reproduce import sections  # noqa: F401  (registers the sections)
    from symmotor.reproduce.report import PlanError, check_plan
    assert check_plan(["three_contexts"], {"spares": "2"}) == ["three_contexts"]
    for bad in ("0", "two", "-1"):
        with pytest.raises(PlanError, match="spares"):
            check_plan(["three_contexts"], {"spares": bad})


@pytest.mark.slow
def test_section_quick_writes_the_contract_keys(tmp_path):
    from symmotor.reproduce import sections  # noqa: F401  (registers the sections)
    from symmotor.reproduce.report import run_sections
    from symmotor.reproduce.sections.contexts import CONTEXTS, SCHEDULE
    run_sections(["three_contexts"], tmp_path, quick=True,
                 options={"strategy": "pooled", "spares": "2"})
    res = json.loads((tmp_path / "results.json").read_text())["three_contexts"]
    assert list(res["strategies"]) == ["pooled"] and res["spares"] == 2
    st = res["strategies"]["pooled"]
    assert sorted(st["contexts"]) == sorted(name for name, _ in CONTEXTS)
    for name, c in st["contexts"].items():
        assert 1 <= c["winner"] <= 3 and len(c["lambda"]) == 3
        assert c["error_ratio"] > 0
        assert {"multiplier", "multiplier_abs", "reliable"} <= set(c["stability"])
    assert st["outcome"] in CONTEXT_OUTCOMES and st["outcome_detail"]["reason"]
    assert 0 <= st["modules_engaged"] <= 2 and 0 <= st["control_modules_engaged"] <= 2
    assert len(st["peak_lambda"]) == len(st["control_peak_lambda"]) == 3
    assert len(st["lambda_history"]) == len(st["control_lambda_history"])
    assert [b["context"] for b in res["schedule"]] == list(SCHEDULE)
    assert sorted(res["single_module_rms_mm"]) == sorted(name for name, _ in CONTEXTS)
    assert (tmp_path / "figures" / "three_contexts_pooled_lambda.png").exists()
    md = (tmp_path / "report.md").read_text()
    assert "| three_contexts [pooled] outcome | retained |" in md


def test_schedule_is_not_periodic_and_repeats_every_context():
    from symmotor.reproduce.sections.contexts import CONTEXTS, SCHEDULE
    assert all(SCHEDULE.count(name) >= 2 for name, _ in CONTEXTS)
    n = len(SCHEDULE)
    assert not any(all(SCHEDULE[i] == SCHEDULE[i % p] for i in range(n))
                   for p in range(1, n))
