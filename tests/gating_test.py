"""Every gating strategy: its 5 ms step is consistent with its rates, and the simplex holds."""
import casadi as ca
import numpy as np
import pytest

from symmotor.control import gating


def _eval(strategy, fn, n=2, dt=None, err=(0.4, 2.5), lam=(0.7, 0.3), cue=1.0):
    lam_s, sig2_s, err_s = ca.SX.sym("l", n), ca.SX.sym("s", n), ca.SX.sym("e", n)
    z_s = ca.SX.sym("z", strategy.n_state(n))
    out = (strategy.rates(lam_s, sig2_s, err_s, z_s, cue) if dt is None else
           strategy.step(lam_s, sig2_s, err_s, z_s, cue, dt))
    f = ca.Function("f", [lam_s, sig2_s, err_s, z_s], list(out))
    z0 = 0.1 * np.arange(strategy.n_state(n))
    return [np.asarray(o).ravel() for o in f(np.array(lam), [0.3, 1.0], np.array(err), z0)], \
        np.r_[lam, [0.3, 1.0], z0]


@pytest.mark.parametrize("name", sorted(gating.STRATEGIES))
def test_step_is_first_order_consistent_with_rates(name):
    s = gating.get_strategy(name)
    rates, _ = _eval(s, "rates")
    for dt in (1e-3, 1e-5):
        new, x0 = _eval(s, "step", dt=dt)
        x_new = np.concatenate(new)
        fd = (x_new - x0) / dt
        np.testing.assert_allclose(fd, np.concatenate(rates), rtol=0, atol=50 * dt + 1e-9)


@pytest.mark.parametrize("name", sorted(gating.STRATEGIES))
def test_step_keeps_responsibilities_on_the_simplex_for_large_errors(name):
    s = gating.get_strategy(name)
    if name == "fixed":
        pytest.skip("fixed responsibilities do not move")
    (lam, _, _), _ = _eval(s, "step", dt=0.005, err=(1e3, 1e-3))
    assert np.all(lam >= 0) and lam.sum() == pytest.approx(1.0)


def test_bayes_rate_drives_lambda_toward_the_better_module():
    s = gating.get_strategy("bayes")
    (dlam, _, _), _ = _eval(s, "rates", err=(0.1, 3.0), lam=(0.5, 0.5))
    assert dlam[0] > 0 > dlam[1]
    (dlam, _, _), _ = _eval(gating.get_strategy("softmax"), "rates", err=(0.1, 3.0), lam=(0.5, 0.5))
    assert dlam[0] > 0 > dlam[1]


def test_pooled_and_shared_scales_give_the_evidence_to_the_better_predictor():
    """Task 3's first reaches at a seed whose task-1 variance is large: the trained module
    (sig2 = 2.3) predicts worse than the empty one (sig2 = 10, its initial value). With a
    variance per module the trained module still gains responsibility (it is charged less
    for its noise level); on the shared scale, or with the new module's variance pooled,
    the better predictor gains it."""
    lam, sig2, sq_err = ca.DM([0.9, 0.1]), ca.DM([2.3, 10.0]), ca.DM([5.0, 1.0])
    z = ca.DM.zeros(2)
    def dlam(name, sq_err, z):
        return np.asarray(gating.get_strategy(name).rates(lam, sig2, sq_err, z, 0.0)[0]).ravel()
    assert dlam("consolidating", sq_err, z)[0] > 0 > dlam("shared", sq_err, z)[0]
    # equal errors: no evidence on the shared scale, only the switching prior acts
    np.testing.assert_allclose(dlam("shared", ca.DM([3.0, 3.0]), z),
                               0.02 * (0.5 - np.array([0.9, 0.1])), atol=1e-15)
    # pooled: the new module (z = 0) is judged on the pool, so it gains as on the shared
    # scale; once both are experienced the per-module likelihood is recovered
    assert dlam("pooled", sq_err, ca.DM([470.0, 0.0]))[0] < 0
    exp = ca.DM([1e12, 1e12])
    np.testing.assert_allclose(dlam("pooled", sq_err, exp), dlam("consolidating", sq_err, exp),
                               rtol=1e-9)


def test_constants_are_carried_by_the_instance():
    # halving tau_lambda doubles the soft-max responsibility rate; sigma^2 rate unchanged
    (d2, s2, _), _ = _eval(gating.Softmax(), "rates")
    (d1, s1, _), _ = _eval(gating.Softmax(tau_lambda=1.0), "rates")
    assert np.abs(d2).max() > 1e-3
    np.testing.assert_allclose(d1, 2 * d2, rtol=1e-12)
    np.testing.assert_allclose(s1, s2, rtol=1e-12)
    (d3, _, _), _ = _eval(gating.Softmax().with_params(tau_lambda=1.0), "rates")
    np.testing.assert_allclose(d3, d1, rtol=1e-12)


def test_bad_params_rejected():
    with pytest.raises(ValueError, match="kappa"):
        gating.GatingParams(kappa=0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bayes", "consolidating", "cued"])
def test_new_strategies_separate_two_known_contexts(name):
    from symmotor.control.toy import two_context_toy
    r = two_context_toy(name, train_s=60.0, eval_s=10.0, dt=0.02)
    assert r["lambda_A"][0] > 0.9 and r["lambda_B"][1] > 0.9
    assert r["module1_drift"] < 0.1


@pytest.mark.slow
def test_thesis_softmax_fails_the_same_toy():
    from symmotor.control.toy import two_context_toy
    r = two_context_toy("softmax", train_s=60.0, eval_s=10.0, dt=0.02)
    assert r["lambda_A"][0] < 0.9 or r["module1_drift"] > 0.1


@pytest.mark.slow
def test_pooled_variances_fail_the_toy_whose_module_1_variance_is_far_below_the_pool():
    """The limitation the README states: with no recorded use, module 1's variance (0.01)
    is replaced by the pool, and module 1 keeps context B."""
    from symmotor.control.toy import two_context_toy
    r = two_context_toy("pooled", train_s=60.0, eval_s=10.0, dt=0.02)
    assert r["lambda_B"][0] > 0.5 and r["module1_drift"] > 0.1


def _gains(strategy, lam, z, sq_err, sig2=(1.0, 1.0)):
    """(inverse-model gain, forward-model gain, variance rate) at numbers."""
    syms = [ca.SX.sym(k, 2) for k in "lzqs"]
    gain = strategy.learning_gain(syms[0], syms[1], syms[2], syms[3])
    fd = strategy.fd_learning_gain(*syms[:2], syms[2], syms[3], gain)
    var = strategy.variance_rate(syms[0], syms[3], syms[2], syms[1])
    f = ca.Function("g", syms, [gain, fd, var])
    return [np.asarray(o).ravel() for o in f(lam, z, sq_err, sig2)]


def test_novelty_lets_a_new_module_learn_what_no_other_module_explains():
    """Module 1 trained (z = 500), module 2 new (z = 0), module 1 responsible."""
    nov, cons = gating.get_strategy("novelty"), gating.get_strategy("consolidating")
    lam, z = [0.99, 0.01], [500.0, 0.0]
    # a new context: neither module explains the sample (both errors large)
    g, fd, var = _gains(nov, lam, z, [20.0, 30.0])
    g_c, fd_c, var_c = _gains(cons, lam, z, [20.0, 30.0])
    np.testing.assert_array_equal(g, g_c)            # inverse models: the consolidating gate
    assert fd[1] > 0.99 and fd_c[1] < 1e-5          # the new module's forward model learns
    assert fd[0] == pytest.approx(g_c[0] + (1 - g_c[0]) / 6, rel=1e-6)  # z/usage_scale = 5
    assert var[1] == pytest.approx(var_c[1] / 0.01, rel=1e-3)  # its variance as if responsible
    # the known context: module 1 explains the sample, so module 2 learns nothing more
    g, fd, var = _gains(nov, lam, z, [1e-6, 30.0])
    g_c, fd_c, var_c = _gains(cons, lam, z, [1e-6, 30.0])
    assert fd[1] == pytest.approx(fd_c[1], abs=2e-6) and var[1] == pytest.approx(
        var_c[1], rel=1e-3, abs=1e-7)
    assert g_c[0] <= fd[0] <= g_c[0] + (1 - g_c[0]) / 6 + 1e-12  # module 1: its own data


def test_forward_gain_is_the_learning_gain_itself_unless_a_strategy_says_otherwise():
    """The default hook returns the very expression, so the step's graph (and every
    checkpoint fingerprint) is unchanged for the strategies that do not override it."""
    for name in sorted(gating.STRATEGIES):
        s = gating.get_strategy(name)
        syms = [ca.SX.sym(k, s.n_state(2) if k == "z" else 2) for k in "lzqs"]
        gain = s.learning_gain(*syms)
        same = s.fd_learning_gain(*syms, gain) is gain
        assert same == (name != "novelty"), name
