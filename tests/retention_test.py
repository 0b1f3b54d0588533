"""The outcome classifier of two-context runs, on constructed results and on the toy."""
import pytest

from symmotor.analysis.retention import OUTCOMES, classify_outcome
from symmotor.control.toy import two_context_toy

REF = (3.2, 3.0)


@pytest.mark.parametrize("lam1,lam2,errors,expected", [
    ([0.97, 0.03], [0.02, 0.98], (3.3, 3.4), "retained"),
    ([0.97, 0.03], [0.02, 0.98], (4.1, 3.4), "degraded"),     # 4.1 / 3.2 = 1.28 > 1.25
    ([0.97, 0.03], [0.02, 0.98], (3.3, 3.8), "degraded"),     # 3.8 / 3.0 = 1.27
    ([0.04, 0.96], [0.95, 0.05], (3.3, 3.4), "swapped"),
    ([0.96, 0.04], [0.93, 0.07], (3.3, 3.4), "merged"),
    ([0.03, 0.97], [0.08, 0.92], (3.3, 3.4), "merged"),
    ([0.60, 0.40], [0.02, 0.98], (3.3, 3.4), "blended"),
    ([0.97, 0.03], [0.14, 0.86], (3.3, 3.4), "blended"),
])
def test_each_outcome(lam1, lam2, errors, expected):
    out = classify_outcome(lam1, lam2, errors=errors, references=REF)
    assert out["outcome"] == expected, out
    assert out["outcome"] in OUTCOMES and out["reason"]


def test_boundaries_are_inclusive_at_the_limits():
    assert classify_outcome([0.9, 0.1], [0.1, 0.9], errors=(4.0, 3.75),
                            references=REF)["outcome"] == "retained"
    assert classify_outcome([0.9 - 1e-9, 0.1], [0.1, 0.9])["outcome"] == "blended"


def test_original_module_index_decides_swapped():
    lam1, lam2 = [0.04, 0.96], [0.95, 0.05]
    assert classify_outcome(lam1, lam2)["outcome"] == "swapped"
    assert classify_outcome(lam1, lam2, original=1)["outcome"] == "retained"


def test_bad_input_names_the_value():
    with pytest.raises(ValueError, match="same length"):
        classify_outcome([1.0, 0.0], [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="level"):
        classify_outcome([1.0, 0.0], [0.0, 1.0], level=0.4)
    with pytest.raises(ValueError, match="together"):
        classify_outcome([1.0, 0.0], [0.0, 1.0], errors=(1, 1))


@pytest.mark.parametrize("strategy", ["consolidating", "bayes"])
def test_toy_with_roles_swapped_is_classified_swapped(strategy):
    plain = two_context_toy(strategy, train_s=100.0, eval_s=10.0)
    assert classify_outcome(plain["lambda_A"], plain["lambda_B"])["outcome"] == "retained"
    swapped = two_context_toy(strategy, train_s=100.0, eval_s=10.0, swapped=True)
    assert classify_outcome(swapped["lambda_A"], swapped["lambda_B"])["outcome"] == "swapped"


def _pair():
    from symmotor.control.controller import Controller
    from symmotor.model.params import MoveParams
    from symmotor.recipes import empty_module
    return Controller([empty_module(2, 2, "a"), empty_module(2, 2, "b")],
                      move=MoveParams(duration=0.3, sim_time=0.3), strategy="bayes",
                      lam=[0.9, 0.1], sig2=[0.3, 10.0])


def test_trace_records_each_set_without_changing_the_run():
    import numpy as np
    from symmotor.analysis.retention import trace
    from symmotor.control.protocol import Block, Protocol
    from symmotor.control.training import train, validate
    protocol = Protocol((Block("null", reaches=16, field={"b_c": 0.0}, seed=1),
                         Block("curl", reaches=16, field={"b_c": 40.0}, seed=2)))
    contexts = {"null": {"field": {"b_c": 0.0}}, "curl": {"field": {"b_c": 40.0}}}
    plain, traced = _pair(), _pair()
    start = traced.state
    train(plain, protocol)
    out = trace(traced, protocol, contexts)
    for a, b in zip(plain.modules, traced.modules):        # recording changed nothing
        np.testing.assert_array_equal(a.id.W, b.id.W)
        np.testing.assert_array_equal(a.fd.W, b.fd.W)
    np.testing.assert_array_equal(plain.lam, traced.lam)
    rows = out["trace"]
    assert [r["set"] for r in rows] == [1, 2, 3, 4]
    assert [r["block"] for r in rows] == ["null", "null", "curl", "curl"]
    last = rows[-1]
    assert last["lam"] == traced.lam.tolist() and last["sig2"] == traced.sig2.tolist()
    for i in range(2):
        assert last["curl"]["rms_mm"][i] == validate(traced, field={"b_c": 40.0},
                                                     only=i)["rms_mm"]["total"]
        dw = np.linalg.norm(traced.modules[i].id.W - start.W[i])   # zero start: absolute
        assert last["weight_change"][i][0] == dw
    assert len(out["history"]) == 2
    every_other = trace(_pair(), protocol, contexts, every=2)["trace"]
    assert [r["set"] for r in every_other] == [2, 4]
    with pytest.raises(ValueError, match="every"):
        trace(_pair(), protocol, contexts, every=0)
    with pytest.raises(ValueError, match="contexts"):
        trace(_pair(), protocol, {"null": {"b_c": 0.0}})


@pytest.mark.slow
def test_task3_stable_trace_and_no_cycle_proof(tmp_path):
    from symmotor.reproduce import sections  # noqa: F401  (registers the sections)
    from symmotor.reproduce.report import run_sections
    results, _ = run_sections(["task3_stable"], tmp_path, quick=True,
                              options={"strategy": "consolidating", "trace": "on",
                                       "cycle_proof": "off"})
    ev = results["task3_stable"]["comparison"]["consolidating"]
    assert [r["set"] for r in ev["trace"]] == list(range(1, len(ev["lambda_history"]) + 1))
    assert ev["trace"][-1]["lam"] != ev["trace"][0]["lam"]
    assert "cycle" not in ev["stability"]["context1"] and "cycle_verdict" not in ev
    assert (tmp_path / "figures" / "task3_stable_consolidating_trace.png").exists()


@pytest.mark.slow
def test_alternating_reports_the_outcome_before_and_after_the_blocks(tmp_path):
    from symmotor.analysis.retention import OUTCOMES
    from symmotor.reproduce import sections  # noqa: F401  (registers the sections)
    from symmotor.reproduce.report import run_sections
    results, _ = run_sections(["alternating"], tmp_path, quick=True,
                              options={"strategy": "consolidating"})
    st = results["alternating"]["strategies"]["consolidating"]
    for when in ("before", "after"):
        detail = st[f"outcome_detail_{when}"]
        assert st[f"outcome_{when}"] == detail["outcome"] in OUTCOMES
        assert len(detail["winners"]) == 2 and detail["reason"]
    assert st["half_expressed_by"] in ("blend", "own module", "one module")
    assert len(st["half_end_lambda"]) == 2
    for key, ratio in st["retention_ratio"].items():
        assert ratio == st["validation_after"][key] / st["validation_before"][key]


@pytest.mark.slow
def test_alternating_gives_contextual_inference_its_pool(tmp_path):
    from symmotor.reproduce import sections  # noqa: F401  (registers the sections)
    from symmotor.reproduce.report import run_sections
    from symmotor.reproduce.sections.gating import POOL
    results, _ = run_sections(["alternating"], tmp_path, quick=True,
                              options={"strategy": "contextual"})
    st = results["alternating"]["strategies"]["contextual"]
    assert len(st["half_end_lambda"]) == 1 + POOL
    assert st["half_expressed_by"] in ("blend", "own module", "one module")


def test_intermediate_expression_names_blend_own_module_or_one():
    from symmotor.analysis.retention import intermediate_expression
    assert intermediate_expression([0.3, 0.7, 0.0]) == "blend"
    assert intermediate_expression([0.2, 0.2, 0.6]) == "own module"
    assert intermediate_expression([0.25, 0.7, 0.05]) == "one module"
    with pytest.raises(ValueError, match="at least trained=2"):
        intermediate_expression([1.0])
