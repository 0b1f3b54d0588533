"""Context evidence (symmotor.analysis.evidence): each module's forward-model errors and
likelihood per context and driver, against closed forms."""
import copy

import numpy as np
import pytest

from symmotor import recipes
from symmotor.analysis.evidence import context_evidence
from symmotor.control.training import validate

GOALS = [[0.0, 0.45], [0.1, 0.35]]
CONTEXTS = {"null": {"b_c": 0.0}, "curl": {"b_c": 40.0}}


@pytest.fixture(scope="module")
def pair():
    """A Bayes pair whose second forward model is empty (it predicts no acceleration)."""
    ctrl = recipes.random_pair(seed=3, strategy="bayes", sig2=(0.5, 2.0))
    ctrl.modules[1].fd.W = np.zeros_like(ctrl.modules[1].fd.W)
    return ctrl


def test_an_empty_forward_model_errs_by_the_whole_acceleration(pair):
    """Closed form: a forward model of zero weights predicts 0, so its squared error is
    |xdd|^2 of the same reaches, with either module driving."""
    ev = context_evidence(pair, CONTEXTS, targets=GOALS)
    for i, field in enumerate(CONTEXTS.values()):
        for j in range(2):
            moves = validate(pair, field=field, targets=GOALS, only=j)["moves"]
            acc = np.mean(np.concatenate([np.sum(r["xdd"] ** 2, axis=1) for r in moves]))
            assert ev.sq_err[i, j, 1] == pytest.approx(acc, rel=1e-12)
    # the fields differ, so do the errors: the measurement reads the context
    assert not np.allclose(ev.sq_err[0], ev.sq_err[1])


def test_gaussian_likelihood_is_the_closed_form(pair):
    """Bayes's evidence is sq_err / (2 sig2) + log sig2, linear in sq_err: its mean over
    the steps is the same formula at the mean error."""
    ev = context_evidence(pair, CONTEXTS, targets=GOALS)
    sig2 = np.asarray(pair.sig2)
    np.testing.assert_allclose(ev.nll, ev.sq_err / (2 * sig2) + np.log(sig2), rtol=1e-10)
    np.testing.assert_array_equal(ev.favoured, np.argmin(ev.nll, axis=-1))
    for c in CONTEXTS:
        for m in range(2):
            c_i = ev.contexts.index(c)
            np.testing.assert_allclose(ev.margin(c, m), ev.nll[c_i, :, 1 - m]
                                       - ev.nll[c_i, :, m])
            assert ev.margin(c, m, driver=0) == pytest.approx(ev.margin(c, m)[0])


def test_twin_modules_have_equal_evidence():
    """Two copies of one module predict alike: equal errors and likelihoods."""
    ctrl = recipes.random_pair(seed=1, strategy="contextual", same=True, sig2=(1.0, 1.0))
    ev = context_evidence(ctrl, {"null": {"b_c": 0.0}}, targets=GOALS)
    np.testing.assert_allclose(ev.sq_err[..., 0], ev.sq_err[..., 1], rtol=1e-12)
    np.testing.assert_allclose(ev.nll[..., 0], ev.nll[..., 1], rtol=1e-12)


def test_leaves_the_controller_as_it_was(pair):
    state = copy.deepcopy(pair.state)
    stats = [copy.deepcopy(getattr(m, k).stats.to_dict()) for m in pair.modules
             for k in ("id", "fd")]
    context_evidence(pair, CONTEXTS, targets=GOALS)
    for a, b in zip(pair.state.W + pair.state.V, state.W + state.V):
        np.testing.assert_array_equal(a, b)
    for name in ("lam", "sig2", "z"):
        np.testing.assert_array_equal(getattr(pair.state, name), getattr(state, name))
    assert [getattr(m, k).stats.to_dict() for m in pair.modules
            for k in ("id", "fd")] == stats


def test_to_dict_names_modules_from_one(pair):
    d = context_evidence(pair, {"null": {"b_c": 0.0}}, drivers=[1], targets=GOALS).to_dict()
    assert set(d) == {"null", "sig2"} and set(d["null"]) == {"module_2"}
    assert d["null"]["module_2"]["favoured"] in (1, 2)


@pytest.mark.parametrize("kw, message", [
    ({"contexts": {}}, "at least one context"),
    ({"drivers": [2]}, r"drivers must be module indices in \[0, 1\], got \[2\]"),
    ({"drivers": []}, r"got \[\]"),
])
def test_bad_input_is_refused(pair, kw, message):
    args = {"contexts": CONTEXTS, **kw}
    with pytest.raises(ValueError, match=message):
        context_evidence(pair, args.pop("contexts"), targets=GOALS, **args)


def test_command_sensitivity_matches_finite_differences(pair):
    """The AD Jacobians against central differences of the numeric plant
    (:class:`~symmotor.model.arm.Arm`) and of the net's numeric output."""
    from symmotor.analysis.evidence import command_sensitivity
    from symmotor.model.arm import Arm
    arm, h, every = Arm(pair.arm_params), 1e-6, 25
    cs = command_sensitivity(pair, targets=GOALS, every=every)
    moves = validate(pair, targets=GOALS)["moves"]
    rel, gain = [], []
    for r in moves:
        for k in range(0, len(r["x"]), every):
            q = np.asarray(arm.ik(r["x"][k])).ravel()
            dq = np.linalg.solve(np.asarray(arm.jacobian(q)), r["xdot"][k])

            def acc(u):
                qdd = np.asarray(arm.accel(q, dq, u)).ravel()
                return np.asarray(arm.jacobian(q)) @ qdd + np.asarray(
                    arm.jacobian_dot(q, dq)) @ dq
            u = r["u"][k]
            jp = np.column_stack([(acc(u + h * e) - acc(u - h * e)) / (2 * h)
                                  for e in np.eye(2)])
            net = pair.modules[0].fd
            jf = np.column_stack([(net.predict(np.r_[r["x"][k], r["xdot"][k], u + h * e])
                                   - net.predict(np.r_[r["x"][k], r["xdot"][k], u - h * e]))
                                  / (2 * h) for e in np.eye(2)])
            rel.append(np.linalg.norm(jf - jp) / np.linalg.norm(jp))
            gain.append(np.linalg.norm(jf) / np.linalg.norm(jp))
    np.testing.assert_allclose(cs.relative_error[0], rel, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(cs.gain[0], gain, rtol=1e-6, atol=1e-9)
    # the empty second forward model ignores the command
    np.testing.assert_allclose(cs.relative_error[1], 1.0)
    np.testing.assert_allclose(cs.gain[1], 0.0)


def test_command_gain_is_linear_in_the_weights():
    """The net's output is linear in its weights: doubling them doubles J_fd."""
    from symmotor.analysis.evidence import command_sensitivity
    ctrl = recipes.random_pair(seed=5, fd_scale=0.5)
    a = command_sensitivity(ctrl, targets=GOALS, driver=0, every=30)
    for m in ctrl.modules:
        m.fd.W = 2 * m.fd.W
    # the same reaches: the forward models do not drive (learning frozen)
    b = command_sensitivity(ctrl, targets=GOALS, driver=0, every=30)
    np.testing.assert_allclose(b.gain, 2 * a.gain, rtol=1e-10)
    assert np.all(a.gain > 0)


def test_command_sensitivity_refuses_a_bad_stride(pair):
    from symmotor.analysis.evidence import command_sensitivity
    with pytest.raises(ValueError, match="every must be an integer >= 1, got 0"):
        command_sensitivity(pair, targets=GOALS, every=0)
