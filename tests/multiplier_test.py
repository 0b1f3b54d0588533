"""Multipliers of the lambda cycle map (symmotor.analysis.cyclemap): forward-mode AD
through the controller's step against a closed form and against central differences,
the step study, the iteration's contraction, and the map with learning on against
training's end state, on the set-up of a new user (two small modules, the quick
kinematic nets, 300 reaches without field and 300 in a viscous field, six targets)."""
import numpy as np
import pytest

import symmotor as sm
from symmotor.analysis import lambdamap
from symmotor.control.gating import Bayes, Pooled, Softmax
from symmotor.model.params import MoveParams
from symmotor.recipes import random_pair

SIX = sm.TargetParams(n=6, radius=0.12)
SHORT = MoveParams(duration=0.15, sim_time=0.15)
GOALS = [[0.0, 0.45], [0.1, 0.35], [-0.08, 0.3]]


def twins(strategy, sig2=(1.0, 1.0), seed=0):
    """Two modules with the same random weights (the same command for every lambda on
    the simplex, the same errors)."""
    return random_pair(strategy, sig2=sig2, seed=seed, same=True, move=SHORT)


def different(seed=1, strategy="softmax"):
    return random_pair(strategy, lam=[0.7, 0.3], seed=seed, move=SHORT)


@pytest.mark.parametrize("lam1", [0.5, 0.8, 0.03])
def test_multiplier_matches_closed_form(lam1):
    # Identical modules, variances frozen: the soft-max target is 1/2 and each 5 ms Euler
    # step of (5.5) maps lambda_1 - 1/2 to r (lambda_1 - 1/2), r = 1 - dt / tau_lambda.
    # Over K steps: lambda_1' - 1/2 = r^K (lambda_1 - 1/2), so in log-odds
    # d logit' / d logit = r^K lambda_1 lambda_2 / (lambda_1' lambda_2').
    ctrl = twins(Softmax(tau_sigma=1e300))
    lam = np.array([lam1, 1 - lam1])
    out = lambdamap.lambda_cycle_multiplier(ctrl, lam, targets=GOALS)
    r = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** (len(GOALS)
                                                                 * ctrl.move.n_steps)
    after = 0.5 + r * (lam1 - 0.5)
    np.testing.assert_allclose(out["lambda_after"], [after, 1 - after], rtol=0, atol=1e-12)
    known = r * lam1 * (1 - lam1) / (after * (1 - after))
    assert abs(out["multiplier"] - known) < 1e-6 * max(1.0, abs(known))
    assert abs(out["multiplier"] - known) < 1e-10   # what AD actually gives
    # The values of the tangent's own steps are the compiled kernel's map.
    np.testing.assert_allclose(lambdamap.lambda_cycle_map(ctrl, lam, targets=GOALS),
                               out["lambda_after"], rtol=0, atol=1e-10)


@pytest.mark.parametrize("strategy", [Softmax(), Bayes(kappa=0.2), Pooled(kappa=0.2)])
def test_multiplier_matches_differences(strategy):
    # A map with no closed form: AD against central differences of the map itself (two
    # steps, both O(h^2)), and the map's value against the kernel's.
    ctrl = different(strategy=strategy)
    lam = np.array([0.7, 0.3])
    out = lambdamap.lambda_cycle_multiplier(ctrl, lam, targets=GOALS)
    ell = np.log(lam[0] / lam[1])
    f = lambda e: lambdamap._logit(lambdamap.lambda_cycle_map(  # noqa: E731
        ctrl, lambdamap._from_logit(e), targets=GOALS))
    for h in (1e-3, 1e-4):
        fd = (f(ell + h) - f(ell - h)) / (2 * h)
        assert abs(out["multiplier"] - fd) < 1e-5 * max(1.0, abs(fd)), (h, fd, out)
    assert abs(out["multiplier"]) > 1e-3   # not a trivially zero derivative
    np.testing.assert_allclose(lambdamap.lambda_cycle_map(ctrl, lam, targets=GOALS),
                               out["lambda_after"], rtol=0, atol=1e-9)


def test_step_study_flags_a_kink_and_finds_a_smooth_derivative():
    smooth = lambdamap.step_study(np.exp, 0.2)
    assert smooth["smooth"] and abs(smooth["estimate"] - np.exp(0.2)) < 1e-8
    assert smooth["error"] < 1e-6
    kink = lambdamap.step_study(lambda x: abs(x - 2e-3), 0.0)
    assert not kink["smooth"] and kink["spread"] > 0.5
    with pytest.raises(ValueError, match="steps"):
        lambdamap.step_study(np.exp, 0.0, steps=(1e-3,))


def test_contraction_of_a_geometric_iteration():
    hist = [3.0 + 2.0 * 0.3 ** k for k in range(8)]
    assert abs(lambdamap._contraction(hist) - 0.3) < 1e-9
    assert lambdamap._contraction([1.0, 1.0, 1.0]) is None


@pytest.fixture(scope="module")
def trained(quick_ik):
    """The user's set-up: two small modules, quick kinematic nets, 300 reaches without
    field then 300 in a viscous field (b_v = 12 N s/m), six targets of 0.12 m."""
    ik = quick_ik
    out = {}
    for strategy in ("softmax", "pooled"):
        ctrl = sm.task_controller([sm.empty_module(2, 2), sm.empty_module(2, 2)], ik,
                                  lam=[0.5, 0.5], sig2=[1.0, 10.0], strategy=strategy,
                                  plant=sm.Plant(field=sm.viscous_field()))
        for name, b_v, seed in (("null", 0.0, 0), ("visc", 12.0, 1)):
            sm.train(ctrl, sm.Block(name, reaches=300, targets=SIX, field={"b_v": b_v},
                                    seed=seed))
        out[strategy] = ctrl
    return out


@pytest.mark.parametrize("b_v", [0.0, 12.0])
def test_fixed_point_multiplier_agrees_across_steps_and_with_contraction(trained, b_v):
    ctrl = trained["softmax"]
    before = ctrl.state
    r = sm.lambda_fixed_point(ctrl, field={"b_v": b_v}, targets=SIX)
    assert r["converged"] and r["reliable"] and r["multiplier_method"] == "ad"
    m = r["multiplier"]
    assert 0 < abs(m) < 1            # an attracting fixed point
    for v in r["differences"]["values"]:   # steps 1e-2, 1e-3, 1e-4
        assert abs(v - m) <= 0.1 * abs(m)
    assert r["contraction"] is not None and r["contraction_agrees"]
    assert abs(r["contraction"] - m) <= 0.1 * abs(m)
    assert r["multiplier_error"] < 1e-2 * abs(m)
    # Another step gives the same AD multiplier (it has no step).
    r2 = sm.lambda_fixed_point(ctrl, field={"b_v": b_v}, targets=SIX, eps=1e-4)
    assert abs(r2["multiplier"] - m) < 1e-6
    after = ctrl.state
    np.testing.assert_array_equal(after.lam, before.lam)
    np.testing.assert_array_equal(after.W[0], before.W[0])


def test_learning_on_map_is_flagged_when_not_smooth(trained):
    # With learning on, the plain controller's boundary layers enter the map: the step
    # study decides, and reliable follows it.
    r = sm.lambda_fixed_point(trained["softmax"], field={"b_v": 0.0}, targets=SIX,
                              learn=True)
    assert r["multiplier_method"] == "differences" and r["learn"]
    fd = r["differences"]
    assert r["reliable"] == (r["converged"] and fd["smooth"] and fd["error"] <= 0.1 * max(
        abs(r["multiplier"]), 1e-2) and r["contraction_agrees"] is not False)
    # Here the steps 1e-2, 1e-3, 1e-4 disagree by more than 10 % (0.23 / 0.20 / 0.23 on
    # this machine): the map is not smooth there and the multiplier is not reliable.
    assert r["converged"] and not fd["smooth"] and not r["reliable"]
    assert fd["spread"] > 0.1 * max(abs(v) for v in fd["values"])


def test_training_end_state_is_the_fixed_point_with_learning_on(trained):
    # Pooled gating ends the viscous block with module 1 responsible. With learning
    # frozen its forward model (which tracked the acceleration while learning) predicts
    # worse than module 2's, so the frozen map hands the context to module 2; the map
    # with learning on (the regime of training) keeps it with module 1.
    ctrl = trained["pooled"]
    assert ctrl.lam[0] > 0.9
    for b_v in (12.0, 0.0):
        on = sm.lambda_fixed_point(ctrl, field={"b_v": b_v}, targets=SIX, learn=True)
        off = sm.lambda_fixed_point(ctrl, field={"b_v": b_v}, targets=SIX)
        assert on["converged"] and on["lambda"][0] > 0.9, on
        assert off["converged"] and off["lambda"][1] > 0.9, off
        assert abs(on["multiplier"]) < 1 and abs(off["multiplier"]) < 1
