"""Training that speaks up: a plan with a field key the plant lacks is refused before any
block trains, and a learning block whose numbers pass ``WARN_LIMITS`` warns once per kind,
in the history too, the same whether it ran at once or resumed from a checkpoint."""
import warnings

import numpy as np
import pytest

from symmotor.control import training
from symmotor.control.controller import Controller
from symmotor.control.protocol import Block
from symmotor.control.training import TrainingWarning, train
from symmotor.model.params import TargetParams
from symmotor.recipes import empty_module

THREE = TargetParams(n=3)


def controller():
    return Controller([empty_module(2, 2)], strategy="fixed", lam=[1.0])


def test_a_misspelt_field_key_is_refused_before_any_block_trains():
    ctrl = controller()
    plan = Block("first", reaches=3, targets=THREE) + Block("second", reaches=3,
                                                             field={"bc": 40.0})
    with pytest.raises(ValueError, match=r"block 'second': field 'curl' has no "
                                         r"parameter\(s\) \['bc'\]; its parameters: \['b_c'\]"):
        train(ctrl, plan)
    assert not np.any(ctrl.state.W[0]) and not np.any(ctrl.state.V[0])  # nothing trained


def _run(**kw):
    ctrl = controller()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        hist = train(ctrl, Block("b", reaches=6, targets=THREE, **kw))
    return ctrl, hist, [w for w in seen if issubclass(w.category, TrainingWarning)]


def test_each_limit_warns_once_per_block_with_its_value(monkeypatch):
    monkeypatch.setitem(training.WARN_LIMITS, "hand_acc", 0.0)      # every set passes it
    monkeypatch.setitem(training.WARN_LIMITS, "sig2", 0.0)
    monkeypatch.setitem(training.WARN_LIMITS, "fraction_outside", -1.0)  # even none
    ctrl, hist, seen = _run()
    kinds = [w["kind"] for w in hist["warnings"]]
    assert sorted(kinds) == ["fraction_outside", "hand_acc", "sig2"] and len(seen) == 3
    acc = next(w for w in hist["warnings"] if w["kind"] == "hand_acc")
    assert acc["set"] == 0 and acc["value"] > 0 and acc["limit"] == 0.0
    sig2 = next(w for w in hist["warnings"] if w["kind"] == "sig2")
    assert sig2["set"] == 1 and sig2["value"] == float(np.max(ctrl.sig2))  # the block's end
    assert any("block 'b', set 0: hand acceleration" in str(w.message) for w in seen)


def test_no_warning_under_the_limits_or_without_learning(monkeypatch):
    monkeypatch.setitem(training.WARN_LIMITS, "sig2", 1e9)
    monkeypatch.setitem(training.WARN_LIMITS, "fraction_outside", 1.0)
    _, hist, seen = _run()
    assert "warnings" not in hist and not seen
    monkeypatch.setitem(training.WARN_LIMITS, "hand_acc", 0.0)
    _, hist, seen = _run(learn=False)
    assert "warnings" not in hist and not seen


def test_warnings_are_the_same_after_a_resume(tmp_path, monkeypatch):
    monkeypatch.setitem(training.WARN_LIMITS, "hand_acc", 0.0)
    monkeypatch.setitem(training.WARN_LIMITS, "sig2", 0.0)
    block = Block("b", reaches=9, targets=THREE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TrainingWarning)
        whole = train(controller(), block)
        ctrl = controller()
        train(ctrl, block, checkpoint=tmp_path, stop_after_sets=1)   # interrupted
        resumed = train(controller(), block, checkpoint=tmp_path)
    assert resumed["warnings"] == whole["warnings"]
