"""``tune_step_sizes`` in a geometry where the step sizes from the loop limit at rest do
not learn: two soft-max modules, the quick kinematic nets, 300 reaches without a field
then 300 in a 12 N s/m viscous field, six targets on a 0.12 m circle (seed 0 throughout)."""
import numpy as np
import pytest

import symmotor as sm


@pytest.fixture(scope="module")
def user_case(tmp_path_factory):
    ik = sm.controller_ik(tmp_path_factory.mktemp("models"), quick=True)
    six = sm.TargetParams(n=6, radius=0.12)
    ctrl = sm.task_controller([sm.empty_module(2, 2), sm.empty_module(2, 2)], ik,
                              lam=[0.5, 0.5], sig2=[1.0, 1.0], strategy="softmax",
                              plant=sm.Plant(field=sm.viscous_field()))
    protocol = (sm.Block("null", reaches=300, targets=six)
                + sm.Block("viscous", reaches=300, targets=six, field={"b_v": 12.0}, seed=1))
    return ctrl, protocol


def test_the_tuned_steps_learn_where_the_rest_limit_does_not(user_case):
    ctrl, protocol = user_case
    before = ctrl.state
    steps = sm.tune_step_sizes(ctrl, protocol)
    first, chosen = steps.trials[0], steps.trials[-1]
    assert len(steps.trials) >= 2 and not first["learns"] and chosen["learns"]
    viscous = first["blocks"][1]
    assert viscous["last_mm"] > viscous["first_mm"]           # the error grows
    assert all(b["last_mm"] < b["first_mm"] for b in chosen["blocks"]) and not \
        chosen["warnings"]
    assert steps.params.alpha_id == pytest.approx(first["alpha_id"] / 2 ** (
        len(steps.trials) - 1))
    np.testing.assert_array_equal(ctrl.state.W[0], before.W[0])   # ctrl left unchanged
    hist = sm.train(ctrl.replace(params=steps.params), protocol)  # the same run again
    rms = np.asarray(hist[1]["trials"]["rms_mm"])
    assert rms[-75:].mean() == pytest.approx(chosen["blocks"][1]["last_mm"])


def test_no_step_that_learns_is_an_error(user_case):
    ctrl, protocol = user_case
    with pytest.raises(ValueError, match="no alpha_id down to"):
        sm.tune_step_sizes(ctrl, protocol, halvings=0)
