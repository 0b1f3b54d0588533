"""The full controller at rest for every strategy (symmotor.analysis.atrest): frozen
coordinates, one-line errors where a state has no equilibrium, lambda on the simplex."""
import numpy as np
import pytest

from symmotor.analysis import atrest, restspectrum
from symmotor.analysis.stability import EquilibriumError
from symmotor.recipes import random_pair


def make(strategy="softmax", lam=(0.9, 0.1), sig2=(0.3, 0.72), seed=0):
    return random_pair(strategy, lam, sig2, seed)


def on_simplex(lam):
    lam = np.asarray(lam)
    return bool(np.all(lam >= 0) and abs(lam.sum() - 1) < 1e-12)


@pytest.mark.parametrize("strategy", ["consolidating", "pooled"])
def test_accumulating_state_raises_one_line(strategy):
    with pytest.raises(EquilibriumError) as exc:
        restspectrum.at_rest_spectrum(make(strategy))
    msg = str(exc.value)
    assert "\n" not in msg
    assert f"the {strategy} strategy's state z[0, 1] has no equilibrium at rest" in msg
    assert "freeze=('z',)" in msg


@pytest.mark.parametrize("strategy", ["bayes", "consolidating", "pooled"])
def test_own_error_variances_raise_one_line(strategy):
    with pytest.raises(EquilibriumError) as exc:
        restspectrum.at_rest_spectrum(make(strategy), freeze=("z",))
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("sigma2 has no positive equilibrium")
    assert strategy in msg


@pytest.mark.parametrize("strategy", ["softmax", "bayes", "consolidating", "pooled"])
def test_frozen_variances_and_usage(strategy):
    ctrl = make(strategy)
    a = restspectrum.at_rest_spectrum(ctrl, freeze=("sigma2", "z"))
    eq = a.equilibrium
    assert eq.residual < 1e-9 and on_simplex(eq.lam)
    assert eq.sig2 == ctrl.sig2.tolist()
    b = a.problem.layout.blocks
    np.testing.assert_array_equal(a.X[b["z"]], ctrl.z)
    assert sum(a.spectrum.counts.values()) == a.spectrum.n
    # The variances and usage are held: their rates are zero at the equilibrium.
    r = a.problem.rate(a.X)
    assert np.all(r[b["sigma2"]] == 0) and np.all(r[b["z"]] == 0)


def test_split_is_the_trained_one_only_when_held():
    # With sigma^2 free, (8.9) makes every module's normalised error 1 / alpha, so the
    # equilibrium lambda is uniform whatever the controller's lambda was.
    ctrl = make("softmax", lam=(0.9, 0.1))
    free = restspectrum.at_rest_spectrum(ctrl).equilibrium
    assert free.lam == [0.5, 0.5]
    held = restspectrum.at_rest_spectrum(ctrl, freeze={"lambda": [0.9, 0.1], "sigma2": [0.3, 0.72]})
    np.testing.assert_array_equal(held.equilibrium.lam, [0.9, 0.1])
    np.testing.assert_array_equal(held.equilibrium.sig2, [0.3, 0.72])
    assert held.equilibrium.residual < 1e-9


def test_frozen_lambda_off_the_simplex_is_refused():
    with pytest.raises(EquilibriumError, match=r"frozen lambda = \[1.041, -0.041\] is off "
                                               r"the simplex"):
        restspectrum.at_rest_spectrum(make(), freeze={"lambda": [1.041, -0.041], "sigma2": None})
    with pytest.raises(ValueError, match="unknown block"):
        restspectrum.at_rest_spectrum(make(), freeze=("arm",))
    with pytest.raises(ValueError, match="has 3 numbers"):
        restspectrum.at_rest_spectrum(make(), freeze={"sigma2": [1.0, 2.0, 3.0]})


@pytest.mark.parametrize("sig2", [(0.3, 0.72), (0.1, 0.72), (0.72, 0.05)])
def test_solved_lambda_stays_on_the_simplex(sig2):
    # Held variances far apart put the equilibrium near an edge, where a linear Newton
    # step in lambda leaves the simplex; the log-odds cannot.
    for strategy in ("softmax", "bayes"):
        eq = restspectrum.at_rest_spectrum(make(strategy, sig2=sig2),
                                     freeze=("sigma2",)).equilibrium
        assert eq.residual < 1e-9 and on_simplex(eq.lam), (strategy, eq)


def test_solved_lambda_must_start_inside():
    pb = atrest.at_rest_problem(atrest.continuous_form(make()))
    with pytest.raises(EquilibriumError, match=r"lambda = \[1.0, 0.0\] is off the simplex "
                                               r"\(each > 0"):
        atrest.at_rest_equilibrium(pb, lam0=[1.0, 0.0])


def test_problem_docstring_counts_match():
    pb = atrest.at_rest_problem(atrest.continuous_form(make()))
    doc = atrest.AtRestProblem.__doc__
    assert f"({pb.F.n_in()} inputs)" in doc
    assert f"(the {len(pb.args)} inputs after ``X``)" in doc
    assert len(pb.args) == pb.F.n_in() - 1
    assert pb.rate(pb.state()).shape == (pb.layout.size,)


def test_linear_newton_would_leave_the_simplex_and_the_solve_does_not():
    # Bayesian gating with the variances held far apart: Newton in lambda's own
    # coordinates lands on the root of the rates outside the simplex (lambda_2 < 0);
    # the solve refuses it and returns the root on the simplex.
    ctrl = make("bayes", sig2=(0.72, 0.05))
    pb = atrest.at_rest_problem(atrest.continuous_form(ctrl), frozen=("sigma2", "z"))
    b = pb.layout.blocks
    X0 = pb.state()
    X0[b["lambda"]] = [0.5, 0.5]
    _, g_id, g_fd, _, _ = atrest._observe(pb, X0)
    groups = {}
    for blk in ("arm", "lambda"):
        idx = np.arange(pb.layout.size)[b[blk]]
        E = np.zeros((pb.layout.size, idx.size))
        E[idx, np.arange(idx.size)] = 1.0
        groups[blk] = (E, [])
    for kind, g in (("w", g_id), ("v", g_fd)):
        groups[kind] = (atrest._weight_direction(pb.layout, pb.ctrl, kind, [0.5, 0.5], g), [])
    linear = atrest._staged(pb, X0, groups, 1e-12, 60)[b["lambda"]]
    assert linear.min() < -1e-3 and not on_simplex(linear)
    X, info = atrest.at_rest_equilibrium(pb, lam0=[0.5, 0.5])
    assert on_simplex(info.lam) and info.residual < 1e-9 and info.lam[1] > 0.99
