"""Coupled state equations: layout, consistency with the 5 ms controller, AD Jacobians."""
import numpy as np
import pytest

from tests.derivcheck import check_derivatives
from symmotor.control.coupled import StateLayout, coupled_function
from symmotor.model.fields import channel_field, curl_field
from symmotor.model.params import MoveParams
from symmotor.model.plant import Plant
from symmotor.recipes import random_pair


def make(plant=None):
    return random_pair(lam=[0.6, 0.4], sig2=[0.3, 1.0], fd_scale=1.0, id_scale=0.02,
                       move=MoveParams(duration=0.3, sim_time=0.3), plant=plant)


def test_layout_blocks_tile_the_state():
    c = make()
    lay = StateLayout.of(c)
    covered = np.concatenate([np.arange(lay.size)[s] for s in lay.blocks.values()])
    np.testing.assert_array_equal(covered, np.arange(lay.size))
    assert list(lay.blocks)[:3] == ["arm", "w1", "w2"]
    X = lay.pack(c, [0.3, 1.5, 0.1, -0.2])
    s, W, V, lam, sig2, z = lay.unpack(X, c)
    np.testing.assert_array_equal(np.asarray(V[1]), c.modules[1].fd.W)


def test_euler_step_of_coupled_rates_is_the_controller_update():
    c = make()
    F, lay = coupled_function(c)
    s0 = np.array([0.3, 1.5, 0.1, -0.2])
    X = lay.pack(c, s0)
    start, goal, t = np.array([0.0, 0.35]), np.array([0.0, 0.55]), 0.1
    from symmotor.model.trajectory import min_jerk
    xd = min_jerk([t], start, goal, c.move.duration)[0][0]
    hyper = c.hyper({"b_c": 40.0})
    Xdot = np.asarray(F(X, xd, [0, 0], np.zeros((0, 0)), hyper, np.r_[start, goal])).ravel()
    out = c.step_function()(s0, *[m.id.W for m in c.modules], *[m.fd.W for m in c.modules],
                            c.lam, c.sig2, c.z, t, np.r_[start, goal], np.zeros((0, 0)),
                            hyper)
    dt = c.move.dt
    b = lay.blocks
    np.testing.assert_allclose(X[b["w1"]] + dt * Xdot[b["w1"]],
                               np.asarray(out[1]).ravel(order="F"), atol=1e-12)
    np.testing.assert_allclose(X[b["v2"]] + dt * Xdot[b["v2"]],
                               np.asarray(out[4]).ravel(order="F"), atol=1e-12)
    np.testing.assert_allclose(X[b["lambda"]] + dt * Xdot[b["lambda"]],
                               np.asarray(out[5]).ravel(), atol=1e-12)


def test_frozen_blocks_have_zero_rate_and_unknown_block_rejected():
    c = make()
    F, lay = coupled_function(c, frozen=("w1", "w2", "v1", "v2"))
    X = lay.pack(c, [0.3, 1.5, 0.1, -0.2])
    Xdot = np.asarray(F(X, [0.0, 0.5], [0, 0], np.zeros((0, 0)), c.hyper({"b_c": 0.0}),
                        [0.0, 0.35, 0.0, 0.55])).ravel()
    for name in ("w1", "w2", "v1", "v2"):
        assert not Xdot[lay.blocks[name]].any()
    assert Xdot[lay.blocks["arm"]].any()
    with pytest.raises(ValueError, match="unknown block"):
        coupled_function(c, frozen=("nope",))


@pytest.mark.slow
def test_coupled_jacobian_matches_finite_differences():
    # Smooth continuous form (no boundary layers) so finite differences are meaningful.
    import casadi as ca
    from dataclasses import replace
    c = make()
    c = c.replace(params=replace(c.params, tol_id=0.0, tol_fd=0.0, ramp_id=0.0))
    F, lay = coupled_function(c)
    X = ca.MX.sym("X", lay.size)
    G = ca.Function("G", [X], [F(X, ca.DM([0.05, 0.5]), ca.DM([0.1, -0.2]), ca.DM.zeros(0, 0),
                                   ca.DM(c.hyper({"b_c": 40.0})),
                                   ca.DM([0.0, 0.35, 0.0, 0.55]))])
    check_derivatives(G, [lay.pack(c, [0.3, 1.5, 0.1, -0.2])], rtol=1e-5, atol=1e-6)


def test_target_reaches_a_path_dependent_field_only():
    # The channel clamp depends on the reach's start and goal: with it on, the arm's rate
    # changes with the target input; with it off (or with the curl field alone) it cannot.
    c = make(Plant(field=curl_field() + channel_field()))
    F, lay = coupled_function(c)
    X = lay.pack(c, [0.3, 1.5, 0.1, -0.2])
    arm = lay.blocks["arm"]

    def rate(field, target):
        return np.asarray(F(X, [0.0, 0.5], [0, 0], np.zeros((0, 0)), c.hyper(field),
                            target)).ravel()

    up, right = [0.0, 0.35, 0.0, 0.55], [0.0, 0.35, 0.2, 0.35]
    on = {"b_c": 40.0, "k_channel": 6000.0, "b_channel": 150.0}
    assert c.hyper_names[-3:] == ("b_c", "k_channel", "b_channel")
    assert np.abs(rate(on, up)[arm] - rate(on, right)[arm]).max() > 1.0
    off = {"b_c": 40.0}
    np.testing.assert_array_equal(rate(off, up), rate(off, right))
    plain = make()
    F0, lay0 = coupled_function(plain)
    X0 = lay0.pack(plain, [0.3, 1.5, 0.1, -0.2])
    h0 = plain.hyper({"b_c": 40.0})
    np.testing.assert_allclose(
        np.asarray(F0(X0, [0.0, 0.5], [0, 0], np.zeros((0, 0)), h0, up)).ravel(),
        rate(off, right), rtol=0, atol=1e-12)
