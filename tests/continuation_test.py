"""Continuation and bifurcation detection on normal forms with closed-form special points."""
import json

import casadi as ca
import numpy as np
import pytest

from symmotor.analysis.continuation import (Branch, SpecialPoint, continue_equilibria,
                                            continue_fixed_points, continue_special_point)

W = 2.5  # Hopf frequency [rad/s]


def function(expr, *inputs):
    return ca.Function("F", list(inputs), [expr])


def fold_normal_form():
    x, mu = ca.SX.sym("x"), ca.SX.sym("mu")
    return function(mu - x**2, x, mu)


def hopf_normal_form(mu_of=lambda mu, c: mu):
    z, mu, c = ca.SX.sym("z", 2), ca.SX.sym("mu"), ca.SX.sym("c")
    x, y, m = z[0], z[1], mu_of(mu, c)
    r2 = x**2 + y**2
    rate = ca.vertcat(m * x - W * y - x * r2, W * x + m * y - y * r2)
    return function(rate, z, mu, c)


def hopf_1p():
    z, mu = ca.SX.sym("z", 2), ca.SX.sym("mu")
    return function(hopf_normal_form()(z, mu, 0), z, mu)


def logistic(shift=0):
    x, r, c = ca.SX.sym("x"), ca.SX.sym("r"), ca.SX.sym("c")
    return function((r + shift * c) * x * (1 - x), x, r, c)


def delayed_logistic(shift=0):
    z, a, c = ca.SX.sym("z", 2), ca.SX.sym("a"), ca.SX.sym("c")
    return function(ca.vertcat((a + shift * c) * z[0] * (1 - z[1]), z[0]), z, a, c)


def at(F, c=0.0):
    """The one-parameter function F(x, p, c) at fixed c."""
    x, p = ca.MX.sym("x", F.numel_in(0)), ca.MX.sym("p")
    return function(F(x, p, c), x, p)


def only(branch, kind):
    points = [s for s in branch.special if s.kind == kind]
    assert len(points) == 1, [(s.kind, s.p) for s in branch.special]
    return points[0]


def assert_stability_changes_at(branch, point):
    i = point.index
    assert branch.p[i] == point.p and np.array_equal(branch.x[i], point.x)
    before, after = branch.stable[:i], branch.stable[i + 1:]
    assert len(before) and len(after) and not branch.stable[i]
    assert np.all(before == before[0]) and np.all(after == after[0])
    assert before[0] != after[0]


def test_fold_of_equilibria():
    branch = continue_equilibria(fold_normal_form(), [1.0], 1.0, -1.0, max_points=80)
    fold = only(branch, "fold")
    assert abs(fold.p) < 1e-6 and abs(fold.x[0]) < 1e-3
    assert_stability_changes_at(branch, fold)
    assert branch.stable[0] and branch.kind == "equilibrium"
    assert np.allclose(branch.p, branch.x[:, 0] ** 2, atol=1e-9)  # stays on mu = x^2
    assert branch.stop == "max_points" and branch.x[-1, 0] < 0  # turned onto x = -sqrt(mu)


def test_hopf_of_normal_form():
    branch = continue_equilibria(hopf_1p(), [0.0, 0.0], -1.0, 1.0)
    hopf = only(branch, "hopf")
    assert abs(hopf.p) < 1e-6
    assert abs(hopf.data["frequency"] - W) < 1e-6
    assert abs(hopf.data["frequency_hz"] - W / (2 * np.pi)) < 1e-6
    assert_stability_changes_at(branch, hopf)
    assert np.all(branch.stable[branch.p < 0]) and not np.any(branch.stable[branch.p > 0])
    assert branch.stop == "p_stop" and branch.p[-1] == 1.0
    assert np.allclose(branch.eigenvalues[:, 0], branch.p + 1j * W)


def test_no_hopf_at_a_neutral_saddle():
    z, mu = ca.SX.sym("z", 2), ca.SX.sym("mu")
    saddle = function(ca.vertcat(mu * z[0] + z[1], z[0] + mu * z[1]), z, mu)  # mu +- 1
    branch = continue_equilibria(saddle, [0.0, 0.0], -0.5, 0.5)
    assert not branch.special and not np.any(branch.stable)


def test_flip_of_logistic_map():
    branch = continue_fixed_points(at(logistic()), [0.5], 2.0, 3.5)
    flip = only(branch, "flip")
    assert abs(flip.p - 3.0) < 1e-6 and abs(flip.x[0] - 2 / 3) < 1e-6
    assert np.allclose(branch.x[:, 0], 1 - 1 / branch.p)
    assert_stability_changes_at(branch, flip)
    assert branch.kind == "fixed_point" and branch.stable[0]


def test_neimark_sacker_of_delayed_logistic_map():
    branch = continue_fixed_points(at(delayed_logistic()), [1 / 3, 1 / 3], 1.5, 2.5)
    ns = only(branch, "neimark_sacker")
    assert abs(ns.p - 2.0) < 1e-6 and np.allclose(ns.x, 0.5, atol=1e-6)
    assert abs(ns.data["theta"] - np.pi / 3) < 1e-6
    assert_stability_changes_at(branch, ns)
    assert np.allclose(np.abs(branch.eigenvalues[:, 0]) ** 2, branch.p - 1)


def test_fold_of_map():
    x, mu = ca.SX.sym("x"), ca.SX.sym("mu")
    branch = continue_fixed_points(function(x + mu - x**2, x, mu), [0.5], 0.25, -1.0,
                                   max_points=40)
    fold = only(branch, "fold")
    assert abs(fold.p) < 1e-6
    assert_stability_changes_at(branch, fold)


def test_fold_curve_of_cubic():
    x, a, b = ca.SX.sym("x"), ca.SX.sym("a"), ca.SX.sym("b")
    cubic = function(a + b * x - x**3, x, a, b)
    branch = continue_equilibria(at(cubic, 1.0), [1.0], 0.0, -1.0)  # the S passes both folds
    fold, other = branch.special
    assert fold.kind == other.kind == "fold" and branch.stop == "p_stop"
    assert abs(fold.p + 2 * (1 / 3) ** 1.5) < 1e-6 and abs(other.p - 2 * (1 / 3) ** 1.5) < 1e-6
    curve = continue_special_point(cubic, fold, 1.0, 2.0)
    assert curve.kind == "fold" and curve.stop == "p_stop" and len(curve.p2) > 3
    assert curve.p2[0] == 1.0 and curve.p2[-1] == 2.0
    assert np.max(np.abs(curve.p1 + 2 * (curve.p2 / 3) ** 1.5)) < 1e-6
    assert np.allclose(curve.x[:, 0], np.sqrt(curve.p2 / 3))
    assert np.allclose(curve.eigenvalue, 0)


@pytest.mark.parametrize("family,x0,p0,p_stop,kind,at_c0,is_map", [
    (hopf_normal_form(lambda mu, c: mu + c), [0, 0], -1.0, 1.0, "hopf", 0.0, False),
    (logistic(shift=1), [0.5], 2.0, 3.5, "flip", 3.0, True),
    (delayed_logistic(shift=1), [1 / 3, 1 / 3], 1.5, 2.5, "neimark_sacker", 2.0, True),
])
def test_curves_of_hopf_flip_and_neimark_sacker(family, x0, p0, p_stop, kind, at_c0, is_map):
    """The critical p1 is at_c0 - c along c in [0, 0.5]."""
    trace = continue_fixed_points if is_map else continue_equilibria
    point = only(trace(at(family), x0, p0, p_stop), kind)
    curve = continue_special_point(family, point, 0.0, 0.5, map=is_map)
    assert curve.kind == kind and curve.p2[-1] == 0.5
    assert np.max(np.abs(curve.p1 - (at_c0 - curve.p2))) < 1e-6
    expected = {"hopf": 1j * W, "flip": -1, "neimark_sacker": np.exp(1j * np.pi / 3)}[kind]
    assert np.allclose(curve.eigenvalue, expected)


def test_user_eigenvalues_give_the_same_special_points():
    F = hopf_1p()
    z, mu = ca.SX.sym("z", 2), ca.SX.sym("mu")
    jac = ca.Function("J", [z, mu], [ca.jacobian(F(z, mu), z)])
    calls = []

    def eigenvalues(x, p):
        calls.append(p)
        return np.linalg.eigvals(jac(x, p).full())

    dense = continue_equilibria(F, [0.0, 0.0], -1.0, 1.0)
    user = continue_equilibria(F, [0.0, 0.0], -1.0, 1.0, eigenvalues=eigenvalues)
    assert calls and [s.kind for s in user.special] == [s.kind for s in dense.special] == ["hopf"]
    for a, b in zip(user.special, dense.special):
        assert a.index == b.index and abs(a.p - b.p) < 1e-9
        assert a.data == pytest.approx(b.data, abs=1e-9)
    assert np.array_equal(user.stable, dense.stable)


def test_unknown_keyword_raises_type_error_naming_it():
    with pytest.raises(TypeError, match="stepsize"):
        continue_equilibria(fold_normal_form(), [1.0], 1.0, -1.0, stepsize=0.1)
    with pytest.raises(TypeError, match="locate_tol"):
        continue_special_point(fold_normal_form(), None, 0.0, 1.0, locate_tol=1e-9)


def test_bad_inputs_raise_value_error_naming_value_and_limit():
    F = fold_normal_form()
    with pytest.raises(ValueError, match=r"x0 has size 2.*size 1"):
        continue_equilibria(F, [1.0, 2.0], 1.0, -1.0)
    with pytest.raises(ValueError, match="x0 must be finite"):
        continue_equilibria(F, [np.nan], 1.0, -1.0)
    with pytest.raises(ValueError, match="p_stop must differ"):
        continue_equilibria(F, [1.0], 1.0, 1.0)
    with pytest.raises(ValueError, match="p_stop must be a finite"):
        continue_equilibria(F, [1.0], 1.0, np.inf)
    with pytest.raises(ValueError, match="casadi.Function"):
        continue_equilibria(lambda x, p: p - x**2, [1.0], 1.0, -1.0)
    with pytest.raises(ValueError, match="2 inputs"):
        continue_equilibria(logistic(), [0.5], 2.0, 3.0)
    with pytest.raises(ValueError, match=r"step must lie in \[min_step, max_step\]"):
        continue_equilibria(F, [1.0], 1.0, -1.0, step=1.0, max_step=0.5)
    with pytest.raises(ValueError, match="max_points must be an integer >= 2"):
        continue_equilibria(F, [1.0], 1.0, -1.0, max_points=1)
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    with pytest.raises(ValueError, match="not a solution.*tol = 1e-10"):
        continue_equilibria(function(x**2 + 1 + p, x, p), [1.0], 1.0, 2.0)
    with pytest.raises(ValueError, match="size of x, 1, got 2"):
        continue_equilibria(function(ca.vertcat(x, p), x, p), [1.0], 1.0, 2.0)
    point = SpecialPoint("flip", 3.0, np.array([2 / 3]), 0, {})
    with pytest.raises(ValueError, match="kind must be one of.*got 'flip'"):
        continue_special_point(logistic(), point, 0.0, 1.0)


def test_to_dict_is_json_serialisable_and_segments_join():
    branch = continue_equilibria(hopf_1p(), [0.0, 0.0], -1.0, 1.0)
    assert isinstance(branch, Branch)
    data = json.loads(json.dumps(branch.to_dict()))
    assert data["kind"] == "equilibrium" and len(data["p"]) == len(branch.p)
    assert np.allclose(np.array(data["eigenvalues_real"]) + 1j * np.array(data["eigenvalues_imag"]),
                       branch.eigenvalues)
    assert data["special"][0]["data"]["frequency"] == pytest.approx(W)
    (p_s, _, s_s), (p_u, _, s_u) = branch.segments()
    assert s_s and not s_u and p_s[-1] == p_u[0] == branch.special[0].p
    assert len(p_s) + len(p_u) == len(branch.p) + 1


# --------------------------------------------------------------------------- numeric maps
def numeric(fun, n, **options):
    from symmotor.analysis.continuation import numeric_function
    return numeric_function(fun, n, **options)


@pytest.mark.parametrize("central,h", [(True, 1e-6), (False, 1e-8)])
def test_numeric_map_finds_the_flip_of_the_logistic_map(central, h):
    """A map given only numerically (as a simulation would be), differentiated by
    differences: the same flip at r = 3 as the symbolic map."""
    P = numeric(lambda x, r: r * x * (1 - x), 1, central=central, h=h)
    branch = continue_fixed_points(P, [0.5], 2.0, 3.5, tol=1e-9)
    flip = only(branch, "flip")
    assert abs(flip.p - 3.0) < 1e-6 and abs(flip.x[0] - 2 / 3) < 1e-6
    assert_stability_changes_at(branch, flip)
    assert np.allclose(branch.x[:, 0], 1 - 1 / branch.p, atol=1e-8)


@pytest.mark.parametrize("central", [True, False])
def test_numeric_differences_in_threads_are_the_serial_ones_bit_for_bit(central):
    """``parallel=True`` evaluates the difference points in threads: every Jacobian entry
    and the whole branch are the serial numbers exactly, and every call is counted."""
    import threading
    seen = set()

    def fun(z, a):
        seen.add(threading.current_thread().name)
        return [a * z[0] * (1 - z[1]), z[0]]
    serial, threaded = (numeric(fun, 2, central=central, parallel=par) for par in (False, True))
    x, p = np.array([0.3, 0.4]), [1.7]
    J_s, J_t = serial.jacobians(x, p), threaded.jacobians(x, p)
    assert all(np.array_equal(a, b) for a, b in zip(J_s, J_t))
    assert serial.evaluations == threaded.evaluations == (6 if central else 4)
    b_s = continue_fixed_points(serial, [1 / 3, 1 / 3], 1.5, 2.5, tol=1e-9)
    b_t = continue_fixed_points(threaded, [1 / 3, 1 / 3], 1.5, 2.5, tol=1e-9)
    assert np.array_equal(b_s.x, b_t.x) and np.array_equal(b_s.eigenvalues, b_t.eigenvalues)
    assert serial.evaluations == threaded.evaluations
    from symmotor.util.parallel import threads
    assert threads() == 1 or any(name.startswith("symmotor") for name in seen)


def test_numeric_map_finds_the_neimark_sacker_point_and_its_angle():
    P = numeric(lambda z, a: [a * z[0] * (1 - z[1]), z[0]], 2)
    branch = continue_fixed_points(P, [1 / 3, 1 / 3], 1.5, 2.5, tol=1e-9)
    ns = only(branch, "neimark_sacker")
    assert abs(ns.p - 2.0) < 1e-6 and abs(ns.data["theta"] - np.pi / 3) < 1e-6
    assert_stability_changes_at(branch, ns)


def test_numeric_rate_finds_the_fold_and_the_hopf_point():
    F = numeric(lambda x, mu: mu - x**2, 1)
    fold = only(continue_equilibria(F, [1.0], 1.0, -1.0, max_points=80, tol=1e-9), "fold")
    assert abs(fold.p) < 1e-6

    def hopf(z, mu):
        r2 = z[0]**2 + z[1]**2
        return [mu * z[0] - W * z[1] - z[0] * r2, W * z[0] + mu * z[1] - z[1] * r2]
    branch = continue_equilibria(numeric(hopf, 2), [0.0, 0.0], -1.0, 1.0, tol=1e-9)
    point = only(branch, "hopf")
    assert abs(point.p) < 1e-6 and abs(point.data["frequency"] - W) < 1e-6
    assert_stability_changes_at(branch, point)


def test_numeric_map_with_a_given_jacobian_calls_it_and_not_differences():
    calls = []

    def jacobian(x, r):
        calls.append(r)
        return [[r * (1 - 2 * x[0])], [x[0] * (1 - x[0])]]
    P = numeric(lambda x, r: r * x * (1 - x), 1, jacobian=jacobian)
    branch = continue_fixed_points(P, [0.5], 2.0, 3.5, tol=1e-10)
    assert abs(only(branch, "flip").p - 3.0) < 1e-8
    # Chord corrections: one Jacobian per branch point and per located trial point.
    assert len(branch.p) <= len(calls) <= 2 * len(branch.p) + 12


def test_numeric_overflow_refuses_the_step_instead_of_failing():
    def fun(x, p):
        if p > 1.2:
            raise FloatingPointError("diverged")
        return p - x
    branch = continue_equilibria(numeric(fun, 1), [0.0], 0.0, 2.0, max_step=0.1)
    assert branch.stop == "min_step" and 1.1 < branch.p.max() <= 1.2


def test_numeric_function_bad_inputs():
    with pytest.raises(ValueError, match="fun must be callable"):
        numeric(3.0, 1)
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        numeric(lambda x, p: x, 0)
    with pytest.raises(ValueError, match="h must be finite and > 0"):
        numeric(lambda x, p: x, 1, h=0.0)
    P = numeric(lambda x, p: [x[0], x[0]], 1)
    with pytest.raises(RuntimeError, match="returned 2 numbers, expected 1"):
        P(1.0, 0.0)
