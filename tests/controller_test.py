"""Controller and gating: one parametrised suite across every gating strategy."""
import numpy as np
import pytest

from symmotor.control import gating
from symmotor.control.controller import Controller, ControllerParams
from symmotor.model.params import MoveParams
from symmotor.recipes import random_modules
from symmotor.model.trajectory import targets

MOVE = MoveParams(duration=0.3, sim_time=0.3)
START = (0.0, 0.35)


def make(strategy="softmax", n=2, lam=None, params=None, **kw):
    mods = random_modules(n, seed=1, fd_scale=0.5)  # non-zero weights so modules differ
    lam = lam if lam is not None else [0.7, 0.3][:n] if n == 2 else [1.0]
    return Controller(mods, params=params or ControllerParams(), strategy=strategy,
                      move=MOVE, lam=lam, sig2=[0.3] * n, **kw)


@pytest.mark.parametrize("strategy", sorted(gating.STRATEGIES))
def test_responsibilities_stay_non_negative_and_sum_to_one(strategy):
    c = make(strategy)
    for g in targets()[:3]:
        r = c.run_move(START, g, field={"b_c": 40.0}, jit=False)
        assert np.all(r["lam"] >= 0)   # exp underflow may give an exact 0
        np.testing.assert_allclose(r["lam"].sum(axis=1), 1.0, atol=1e-9)
    assert np.all(c.sig2 > 0)


@pytest.mark.slow
@pytest.mark.parametrize("strategy", sorted(gating.STRATEGIES))
def test_compiled_and_interpreted_moves_agree(strategy):
    a, b = make(strategy), make(strategy)
    ra = a.run_move(START, targets()[2], field={"b_c": 40.0}, jit=False)
    rb = b.run_move(START, targets()[2], field={"b_c": 40.0}, jit=True)
    np.testing.assert_allclose(ra["x"], rb["x"], rtol=0, atol=1e-12)
    for ma, mb in zip(a.modules, b.modules):
        np.testing.assert_allclose(ma.fd.W, mb.fd.W, rtol=0, atol=1e-12)


def test_module_with_zero_responsibility_does_not_learn_over_a_move():
    c = make("fixed", lam=[1.0, 0.0])
    W1, V1, W0 = c.modules[1].id.W.copy(), c.modules[1].fd.W.copy(), c.modules[0].id.W.copy()
    c.run_move(START, targets()[0], field={"b_c": 40.0}, jit=False)
    np.testing.assert_array_equal(c.modules[1].id.W, W1)
    np.testing.assert_array_equal(c.modules[1].fd.W, V1)
    assert not np.array_equal(c.modules[0].id.W, W0)


def test_zero_responsibility_module_untouched_in_one_step():
    # Under soft-max lambda_2 leaves 0 during a move, so check a single step.
    c = make("softmax", lam=[1.0, 0.0])
    f = c.step_function()
    W = [m.id.W for m in c.modules]
    V = [m.fd.W for m in c.modules]
    out = f(np.array([0.3, 1.5, 0.5, -0.5]), *W, *V, c.lam, c.sig2, c.z, 0.1,
            np.r_[START, targets()[0]], np.zeros((0, 0)), c.hyper({"b_c": 40.0}))
    np.testing.assert_array_equal(np.asarray(out[2]), W[1])
    np.testing.assert_array_equal(np.asarray(out[4]), V[1])
    assert not np.array_equal(np.asarray(out[1]), W[0])


def test_boundary_layer_stops_learning_below_tolerance():
    # A huge tolerance puts every error inside the boundary layer: nothing learns.
    p = ControllerParams(tol_id=10.0, tol_fd=1e6)
    c = make("fixed", n=1, params=p)
    W, V = c.modules[0].id.W.copy(), c.modules[0].fd.W.copy()
    c.run_move(START, targets()[1], jit=False)
    np.testing.assert_array_equal(c.modules[0].id.W, W)
    np.testing.assert_array_equal(c.modules[0].fd.W, V)
    c2 = make("fixed", n=1)
    c2.run_move(START, targets()[1], jit=False)
    assert not np.array_equal(c2.modules[0].id.W, W)


def test_frozen_validation_leaves_weights():
    c = make("softmax")
    W = [m.id.W.copy() for m in c.modules]
    c.run_move(START, targets()[1], field={"b_c": 40.0}, learn=False, jit=False)
    for m, w in zip(c.modules, W):
        np.testing.assert_array_equal(m.id.W, w)


def test_bad_initial_responsibility_is_rejected():
    with pytest.raises(ValueError, match="sum"):
        make("softmax", lam=[0.7, 0.7])
    with pytest.raises(ValueError, match="unknown gating"):
        make("nope")


@pytest.mark.parametrize("start, goal, pattern", [
    ((0.0, 0.35, 0.1), (0.0, 0.5), r"start must be a hand position \(x, y\), got shape \(3,\)"),
    (START, [[0.0], [0.5]], None),  # a column is a point too
    (START, (0.0, 0.7), r"\[0\.0, 0\.7\] is out of reach"),
    ((np.nan, 0.35), (0.0, 0.5), r"x must be finite"),
    (START, (0.0,), r"goal must be a hand position"),
])
def test_run_move_checks_start_and_goal(start, goal, pattern):
    """The reach checks are cached per point; a bad point is named every time (a failed
    check is never cached)."""
    c = make()
    for _ in range(2):
        if pattern is None:
            c.run_move(start, goal, learn=False, jit=False)
        else:
            with pytest.raises(ValueError, match=pattern):
                c.run_move(start, goal, learn=False, jit=False)
