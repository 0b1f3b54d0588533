"""symmotor.simplified: the chapter-8 toy system, its spectrum (C.35-C.37), its dynamics."""
import math

import numpy as np
import pytest

from tests.derivcheck import check_derivatives
from symmotor.analysis import simplified as sm
from symmotor.analysis import stability as st

E = math.e


def _system(reading="appendix", tau=2.0):
    return sm.SimplifiedSystem(sm.SimplifiedParams(tau_lambda=tau, sign_reading=reading))


def test_layout_and_parameters():
    S = _system()
    assert S.params.sign_reading == "appendix" and sm.SimplifiedParams().tau_lambda == 2.0
    idx = np.concatenate([np.arange(12)[s] for s in S.blocks.values()])
    assert sorted(idx) == list(range(12)) and len(sm.STATE_NAMES) == 12
    assert list(S.blocks) == ["x", "xdot", "v1", "v2", "lambda"]
    assert S.F.size1_in(0) == 12 and S.F.size1_out(0) == 12
    with pytest.raises(ValueError, match="sign_reading must be one of"):
        sm.SimplifiedParams(sign_reading="flipped")
    with pytest.raises(ValueError, match="tau_lambda must be > 0"):
        sm.SimplifiedParams(tau_lambda=0.0)


def test_both_readings_have_the_printed_equilibrium_8_20():
    for reading in sm.SIGN_READINGS:
        S = _system(reading)
        X0 = S.equilibrium()
        np.testing.assert_array_equal(X0, [0, 0, -1, 1, -1, 1, -1, 1, -1, 1, .5, .5])
        assert np.abs(S.rate(X0)).max() < 1e-15
        np.testing.assert_allclose(np.asarray(S.update(X0)).ravel(), [0.5, 0.5])
    assert sm.plant_weights("appendix") == sm.STATED_V_STAR
    assert sm.plant_weights("printed") == tuple(-v for v in sm.STATED_V_STAR)


def test_derivatives_of_the_rhs():
    rng = np.random.default_rng(0)
    X = np.r_[0.3, -0.2, rng.normal(size=8), 0.6, 0.3]
    check_derivatives(_system().F, [X])


@pytest.mark.parametrize("tau", [2.0, 0.7])
def test_appendix_reading_reproduces_C35_to_C37(tau):
    S = _system("appendix", tau)
    X0 = S.equilibrium()
    A = st.jacobian(S.F, X0)
    # block structure (8.21)/(C.34) and the blocks themselves
    ix = np.r_[0:2]
    iv = np.r_[2:10]
    il = np.r_[10:12]
    for a, b in ((ix, iv), (ix, il), (iv, ix), (iv, il), (il, ix), (il, iv)):
        assert np.abs(A[np.ix_(a, b)]).max() == 0
    np.testing.assert_allclose(A[np.ix_(ix, ix)], [[0, 1], [-4 / E, -4 / E]], atol=1e-15)
    np.testing.assert_allclose(A[np.ix_(iv, iv)], np.full((8, 8), -0.25 / E**2), atol=1e-15)
    np.testing.assert_allclose(A[np.ix_(il, il)], -np.eye(2) / tau, atol=1e-15)
    rep = st.eigen_report(A, S.blocks)
    assert sm.eigenvalue_mismatch(rep.eigenvalues, sm.thesis_eigenvalues(tau)) < 1e-8
    assert rep.counts == {"stable": 5, "neutral": 7, "unstable": 0}
    verdict = st.lyapunov_verdict(rep)
    assert verdict.verdict == "inconclusive"
    assert verdict.neutral_blocks["v1"] + verdict.neutral_blocks["v2"] == pytest.approx(7)
    zero = [c for c in rep.clusters if c.kind == "neutral"]
    assert len(zero) == 1 and zero[0].multiplicity == 7


def test_printed_reading_does_not_reproduce_C35():
    S = _system("printed")
    A = st.jacobian(S.F, S.equilibrium())
    np.testing.assert_allclose(A[1, :2], [4 / E, 4 / E], atol=1e-15)
    rep = st.eigen_report(A, S.blocks)
    assert sm.eigenvalue_mismatch(rep.eigenvalues, sm.thesis_eigenvalues()) > 1.0
    assert st.lyapunov_verdict(rep).verdict == "unstable"
    lam_plus = 2 / E + 2 * math.sqrt(1 / E + 1 / E**2)
    assert rep.eigenvalues[0].real == pytest.approx(lam_plus, rel=1e-12)


def test_responsibility_returns_to_one_half_from_a_perturbed_start():
    S = _system()
    X0 = S.equilibrium(lam=(0.9, 0.1), x=0.9)
    t, X = S.simulate(X0, 30.0, n_out=301)
    np.testing.assert_allclose(X[-1, 10:], [0.5, 0.5], atol=1e-6)
    # lambda_1 - 1/2 decays as exp(-t / tau) (weights exact: no training)
    np.testing.assert_allclose(X[:, 10] - 0.5, 0.4 * np.exp(-t / 2.0), atol=1e-9)
    np.testing.assert_allclose(X[:, 2:10], np.tile(X0[2:10], (t.size, 1)), atol=1e-12)
    assert abs(X[-1, 0]) < 1e-6  # the appendix reading's origin is a stable focus


def test_mirror_weights_keep_responsibility_at_one_half_for_every_state():
    """v1 + v2 = 2 v*, lambda = .5 is invariant in motion: e2 = -e1 makes (8.19) = 1/2."""
    S = _system()
    d = np.array([0.3, -0.2, 0.1, -0.2])
    vs = np.array(sm.STATED_V_STAR)
    X0 = S.equilibrium(v1=vs + d, v2=vs - d, x=0.9)
    t, X = S.simulate(X0, 10.0, n_out=101)
    assert np.abs(X[:, 2:] - X0[2:]).max() < 1e-12
    d2 = np.array([0.5, 0.1, 0.4, -0.3])  # need not sum to zero
    X2 = S.simulate(S.equilibrium(v1=vs + d2, v2=vs - d2, x=0.9, xdot=-0.5), 10.0)[1]
    assert np.abs(X2[:, 2:] - X2[0, 2:]).max() < 1e-12
    for x in (-2.0, 0.4, 1.5):
        roots = sm.equilibrium_responsibility(vs + d, x)
        assert np.any(np.abs(roots - 0.5) < 1e-10)


def test_thesis_eigenvalue_list_and_matching():
    ev = sm.thesis_eigenvalues(2.0)
    assert ev.size == 12 and np.sum(ev == 0) == 7
    assert ev[0] == pytest.approx(complex(-2 / E, 2 * math.sqrt(1 / E - 1 / E**2)))
    assert sm.eigenvalue_mismatch(ev[::-1], ev) == 0
    with pytest.raises(ValueError, match="equally many"):
        sm.eigenvalue_mismatch(ev[:3], ev)


@pytest.mark.slow
def test_chapter8_sections_run(tmp_path):
    import json

    from symmotor.reproduce.sections import ideal_responsibility as ir
    from symmotor.reproduce.report import run_sections

    _, text = run_sections(["simplified_system", "ideal_responsibility"], tmp_path,
                           quick=True)
    res = json.loads(text)
    ss, idr = res["simplified_system"], res["ideal_responsibility"]
    assert ss["sign_reading"] == "appendix" and ss["verdict"] == "inconclusive"
    assert len(ss["equilibrium"]) == 12 and len(ss["eigenvalues"]) == 12
    assert ss["max_abs_error_vs_C35"] < 1e-8
    np.testing.assert_allclose(ss["lambda_final_from_perturbed"], [0.5, 0.5], atol=1e-5)
    l1, l2 = idr["lambda"]
    assert l1 + l2 == pytest.approx(1) and 0 < l1 < 0.5
    assert idr["rms_acc_diff"] > 0 and idr["sigma1_sq_for_0_1"] > 0
    # the ideal update inverts consistently
    assert ir.ideal_update(idr["rms_acc_diff"], idr["sigma1_sq_for_0_1"])[0] == \
        pytest.approx(0.1)
    for name in ("fig8-1_hand_accel_x", "fig8-2_hand_accel_y",
                 "fig8-4_equilibrium_responsibility", "fig8-5_responsibility_history"):
        assert (tmp_path / "figures" / f"{name}.png").exists()
    with pytest.raises(ValueError, match="lambda1 must lie in"):
        ir.sigma_for(0.5, 0.7)
