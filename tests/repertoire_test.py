"""Contextual inference over a pool of modules (symmotor.control.contextual): recruitment
on the two-context toy with a known answer, channel trials that carry no evidence, the
observation flag reaching only the strategies that read it, and the n-module lambda cycle
map against a closed form."""
import casadi as ca
import numpy as np
import pytest

from symmotor.analysis import lambdamap
from symmotor.analysis.retention import engaged_modules
from symmotor.control.contextual import Contextual
from symmotor.control.controller import HYPER, Controller
from symmotor.control.gating import Softmax
from symmotor.control.protocol import Block
from symmotor.control.toy import W_A, W_B, two_context_toy
from symmotor.model.params import MoveParams, TargetParams
from symmotor.recipes import random_modules

SHORT = MoveParams(duration=0.15, sim_time=0.15)
GOALS = [[0.0, 0.45], [0.1, 0.35], [-0.08, 0.3]]


@pytest.mark.parametrize("spares", [1, 3])
def test_a_new_context_engages_exactly_one_spare_and_module_1_keeps_its_own(spares):
    # The known answer: module 1 was trained on A (100 s of use); training in B must
    # engage one spare (the first of the pool), which answers for B, while module 1
    # still answers for A with its weights unchanged.
    r = two_context_toy(Contextual(), train_s=100.0, eval_s=10.0, dt=0.02,
                        spares=spares, use=100.0)
    eng = engaged_modules(r["lambda_history"])
    assert eng["engaged"] == [2], eng
    assert r["lambda_B"][1] > 0.9 and r["lambda_A"][0] > 0.9, r
    assert r["module1_drift"] < 0.05, r
    np.testing.assert_allclose(r["weights"][1], W_B, atol=0.1)
    for w in r["weights"][2:]:   # the rest of the pool learns nothing to speak of
        np.testing.assert_allclose(w, 0.0, atol=1e-6)


def test_a_session_in_the_known_context_engages_none():
    r = two_context_toy(Contextual(), train_s=100.0, eval_s=10.0, dt=0.02, spares=3,
                        context=0, use=100.0)
    assert engaged_modules(r["lambda_history"])["count"] == 0
    np.testing.assert_allclose(r["weights"][0], W_A, atol=1e-9)


def _sym(n):
    s = Contextual()
    return (s, ca.DM([0.6, 0.3, 0.1][:n]), ca.DM([0.5, 2.0, 10.0][:n]),
            ca.DM(s.initial_state(n, use=[40.0, 8.0][:n - 1])))


@pytest.mark.parametrize("sq", [[0.1, 5.0, 0.2], [9.0, 0.0, 1.0]])
def test_without_state_feedback_lambda_only_relaxes_toward_the_prior(sq):
    # observed = 0: no evidence (the errors do not matter), no learning, the variances and
    # the experience held; lambda mixes toward the prior at the switch rate.
    s, lam, sig2, z = _sym(3)
    dt, q = 0.005, s.params.switch_rate
    lam2, sig2_2, z2 = s.step(lam, sig2, ca.DM(sq), z, 0.0, dt, observed=0)
    prior = s.prior(lam, z, 0.0)
    np.testing.assert_allclose(np.ravel(lam2), np.ravel((1 - q * dt) * lam + q * dt * prior),
                               rtol=0, atol=1e-15)
    np.testing.assert_array_equal(np.ravel(sig2_2), np.ravel(sig2))
    u, w, r = (np.ravel(p) for p in s.parts(z2))
    u0, w0, r0 = (np.ravel(p) for p in s.parts(z))
    np.testing.assert_array_equal(u, u0)
    np.testing.assert_array_equal(r, r0)
    np.testing.assert_allclose(w, w0 * (1 - dt / s.memory), rtol=1e-15)
    assert not np.any(np.ravel(s.learning_gain(lam, z, ca.DM(sq), sig2, observed=0)))
    # ... and with feedback the errors do act.
    lam3 = s.step(lam, sig2, ca.DM(sq), z, 0.0, dt, observed=1)[0]
    assert np.max(np.abs(np.ravel(lam3) - np.ravel(lam2))) > 1e-4


def test_step_is_first_order_in_its_rates_with_and_without_feedback():
    s, lam, sig2, z = _sym(3)
    sq = ca.DM([0.4, 3.0, 1.0])
    for o in (0, 1):
        dlam, dsig2, dz = s.rates(lam, sig2, sq, z, 0.0, observed=o)
        for dt in (1e-4, 1e-5):
            lam2, sig2_2, z2 = s.step(lam, sig2, sq, z, 0.0, dt, observed=o)
            assert np.max(np.abs(np.ravel((lam2 - lam) / dt - dlam))) < 1e3 * dt
            # sigma^2 and the state take the Euler step of their rates
            np.testing.assert_allclose(np.ravel(sig2_2), np.ravel(sig2 + dt * dsig2),
                                       rtol=1e-15, atol=0)
            np.testing.assert_allclose(np.ravel(z2), np.ravel(z + dt * dz), rtol=1e-15,
                                       atol=0)


def test_only_the_first_spare_is_offered_for_a_new_context():
    s = Contextual()
    z = ca.DM(s.initial_state(4, use=[450.0]))
    f = np.ravel(s.newcomer(z))
    np.testing.assert_allclose(f, [0.0, 1.0, 0.0, 0.0], atol=1e-12)
    # Once module 2 has been responsible for a while, module 3 is the newcomer.
    u, w, r = (np.ravel(p).copy() for p in s.parts(z))
    r[1] = 50 * s.engage_use
    f = np.ravel(s.newcomer(ca.DM(np.r_[u, w, r])))
    np.testing.assert_allclose(f, [0.0, 0.0, 1.0, 0.0], atol=1e-12)


def test_the_observation_flag_reaches_only_strategies_that_read_it():
    mods = random_modules(2, seed=3)
    soft = Controller(mods, lam=[0.5, 0.5], sig2=[1.0, 1.0], strategy=Softmax(), move=SHORT)
    ctx = Controller(random_modules(2, seed=3), lam=[0.5, 0.5], sig2=[1.0, 1.0],
                     strategy=Contextual(), move=SHORT)
    assert soft.hyper_names[:len(HYPER)] == HYPER and "observed" not in soft.hyper_names
    assert ctx.hyper_names[len(HYPER)] == "observed"
    assert ctx.hyper(observed=False)[len(HYPER)] == 0.0
    assert ctx.hyper()[len(HYPER)] == 1.0
    np.testing.assert_array_equal(soft.hyper(observed=False), soft.hyper())
    with pytest.raises(ValueError, match="observed must be True or False"):
        Block("b", reaches=1, observed="no")
    assert "observed" not in Block("b", reaches=8).describe()   # old fingerprints stand
    assert Block("b", reaches=8, observed=False).describe()["observed"] is False


def test_an_unobserved_reach_leaves_the_weights_and_moves_lambda_to_the_prior():
    c = Controller(random_modules(3, seed=5), lam=[0.6, 0.3, 0.1], sig2=[0.5, 1.0, 10.0],
                   strategy=Contextual(), move=SHORT)
    c.z = c.strategy.initial_state(3, use=[30.0, 5.0])
    W = [m.id.W.copy() for m in c.modules]
    V = [m.fd.W.copy() for m in c.modules]
    lam0 = c.lam.copy()
    prior = np.ravel(c.strategy.prior(ca.DM(lam0), ca.DM(c.z), 0.0))
    c.run_move((0.0, 0.35), (0.0, 0.5), field={"b_c": 40.0}, observed=False)
    for m, w, v in zip(c.modules, W, V):
        np.testing.assert_array_equal(m.id.W, w)
        np.testing.assert_array_equal(m.fd.W, v)
    # lambda moved straight toward the prior (the prior itself moves only by forgetting)
    step = c.lam - lam0
    toward = prior - lam0
    assert np.allclose(step / np.linalg.norm(step), toward / np.linalg.norm(toward),
                       atol=1e-3)


@pytest.mark.parametrize("lam", [[1 / 3, 1 / 3, 1 / 3], [0.6, 0.3, 0.1], [0.05, 0.15, 0.8]])
def test_three_module_cycle_map_matches_the_closed_form(lam):
    # Three identical modules, variances frozen: the soft-max target is 1/3 each, and each
    # Euler step of (5.5) maps lambda - 1/3 to r (lambda - 1/3), r = 1 - dt / tau_lambda.
    # In additive log-ratio coordinates y = log(lambda_j / lambda_3) the Jacobian is
    # D(lambda') r^K T(lambda), with T = d lambda / d y and D = d y / d lambda.
    ctrl = Controller(random_modules(3, same=True), lam=lam, sig2=[1.0] * 3,
                      strategy=Softmax(tau_sigma=1e300), move=SHORT)
    out = lambdamap.lambda_cycle_multiplier(ctrl, lam, targets=GOALS)
    r = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** (len(GOALS)
                                                                 * ctrl.move.n_steps)
    lam = np.asarray(lam)
    after = 1 / 3 + r * (lam - 1 / 3)
    np.testing.assert_allclose(out["lambda_after"], after, rtol=0, atol=1e-12)
    D = np.column_stack([np.diag(1 / after[:2]), -1 / after[2] * np.ones(2)])
    T = lambdamap.alr_tangent(lam)
    known = r * D @ T
    np.testing.assert_allclose(out["jacobian"], known, rtol=1e-9, atol=1e-12)
    mu = sorted(np.abs(np.linalg.eigvals(known)), reverse=True)
    np.testing.assert_allclose([abs(complex(*m)) for m in out["multipliers"]], mu,
                               rtol=1e-9)


def test_contextual_with_three_modules_keeps_lambda_on_the_simplex_in_a_reach():
    c = Controller(random_modules(3, seed=2), lam=[0.6, 0.3, 0.1], sig2=[0.5, 1.0, 10.0],
                   strategy=Contextual(), move=SHORT)
    for k, (field, obs) in enumerate([({"b_c": 40.0}, True), ({"b_c": 0.0}, False)]):
        r = c.run_move((0.0, 0.35), GOALS[k], field=field, observed=obs)
        assert np.all(r["lam"] >= 0)
        np.testing.assert_allclose(r["lam"].sum(axis=1), 1.0, atol=1e-12)
    assert c.z.shape == (9,)
    assert TargetParams().n == 8   # the default targets the sections use


def test_only_contextual_inference_recruits_among_the_registered_strategies():
    from symmotor.control import gating
    assert {n for n, cls in gating.STRATEGIES.items() if cls.recruits} == {"contextual"}
