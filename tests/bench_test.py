"""The in-place kernel, the numpy reference and the distal gradient agree with the
controller's own CasADi path (small nets; speed is reported by ``symmotor bench``, never
asserted here)."""
import json
import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from symmotor.reproduce import bench
from symmotor.kernel import build, helpers, inplace
from symmotor.model.fields import channel_field, curl_field
from symmotor.model.plant import Plant
from symmotor.recipes import empty_module
from tests.reference_controllers import CONFIGS, MOVE, START, assert_same_runs, make
from symmotor.model.trajectory import targets

jit = pytest.mark.skipif(not build.jit_available(), reason="needs a C compiler")


@jit
@pytest.mark.parametrize("strategy,params", CONFIGS)
@pytest.mark.slow
def test_kernel_and_interpreted_paths_agree(strategy, params):
    a, b = make(strategy, params), make(strategy, params)
    assert_same_runs(a, b, "kernel")
    kernel = b.move_function(jit="kernel")
    assert isinstance(kernel, inplace.InplaceKernel)
    assert len(kernel.weights) == 4  # every weight matrix updated in place


@pytest.mark.slow
@jit
def test_kernel_and_interpreted_paths_agree_in_a_channel_field():
    plant = Plant(field=curl_field() + channel_field())
    a, b = make(plant=plant), make(plant=plant)
    field = {"b_c": 40.0, "k_channel": 6000.0, "b_channel": 150.0}
    assert_same_runs(a, b, "kernel", field=field)
    # the clamp acts: the same reaches without it end elsewhere
    c = make(plant=plant)
    r_on = make(plant=plant).run_move(START, targets()[0], field=field, jit=False)
    r_off = c.run_move(START, targets()[0], field={"b_c": 40.0}, jit=False)
    assert np.abs(r_on["x"] - r_off["x"]).max() > 1e-3


def test_numpy_reference_refuses_a_field_it_does_not_implement():
    with pytest.raises(ValueError, match="curl field only"):
        bench.NumpyReference(make(plant=Plant(field=curl_field() + channel_field())))


@pytest.mark.slow
@jit
def test_kernel_with_learned_ik_net_frozen_and_zero_responsibility():
    ik = bench.ik_net()
    a, b = make("fixed", lam=(1.0, 0.0), ik=ik), make("fixed", lam=(1.0, 0.0), ik=ik)
    W1, V1 = b.modules[1].id.W.copy(), b.modules[1].fd.W.copy()
    assert_same_runs(a, b, "kernel")
    np.testing.assert_array_equal(b.modules[1].id.W, W1)  # lambda = 0: never applied
    np.testing.assert_array_equal(b.modules[1].fd.W, V1)
    kernel = b.move_function(jit="kernel")
    assert kernel.applied[1] == 0 and kernel.applied[3] == 0
    assert_same_runs(a, b, "kernel", learn=False)
    assert not np.any(kernel.applied)


@pytest.mark.slow
@jit
def test_tuned_helpers_are_bit_identical():
    c = make()
    move = c.move_function(jit=False)
    args = [np.r_[0.3, 1.5, 0.0, 0.0], *[m.id.W for m in c.modules],
            *[m.fd.W for m in c.modules], c.lam, c.sig2, c.z, np.r_[START, targets()[1]],
            np.zeros((0, 0)), c.hyper({"b_c": 40.0})]
    plain = build.compiled(move, tuned=False)(*args)
    tuned = build.compiled(move, tuned=True)(*args)
    for p, t in zip(plain, tuned):
        np.testing.assert_array_equal(np.asarray(t), np.asarray(p))
    src = "void casadi_copy(const casadi_real* x, casadi_int n, casadi_real* y) {\n}\n"
    assert "memmove" in helpers.tuned_helpers(src)


@jit
def test_numpy_reference_matches_the_compiled_controller():
    res = bench.bench_controller(2, 2, moves=2, repeats=1, numpy_repeats=1, move=MOVE,
                                 other_paths=False)
    assert res["max_state_diff"] <= bench.STATE_TOL
    assert res["details"]["agree"]


def test_numpy_reference_step_matches_the_step_function():
    c = make(ik=bench.ik_net())
    ref = bench.NumpyReference(c)
    s = np.array([0.3, 1.6, 0.4, -0.3])
    Ws = [m.id.W.copy() for m in c.modules]
    Vs = [m.fd.W.copy() for m in c.modules]
    target, hyper = np.r_[START, targets()[2]], c.hyper({"b_c": 40.0})
    out = c.step_function()(s, *Ws, *Vs, c.lam, c.sig2, c.z, 0.05, target, c.ik.W, hyper)
    h = dict(zip(c.hyper_names, hyper))
    s2, lam2, sig2_2, diag = ref.step(10, s, Ws, Vs, c.lam.copy(), c.sig2.copy(), target,
                                      c.ik.W, h)
    np.testing.assert_allclose(s2, np.asarray(out[0]).ravel(), rtol=0, atol=1e-12)
    for W, o in zip(Ws + Vs, out[1:5]):
        np.testing.assert_allclose(W, np.asarray(o), rtol=0, atol=1e-12)
    np.testing.assert_allclose(lam2, np.asarray(out[5]).ravel(), rtol=0, atol=1e-14)
    np.testing.assert_allclose(sig2_2, np.asarray(out[6]).ravel(), rtol=0, atol=1e-12)
    d = np.asarray(out[-1]).ravel()  # rows x, x_d, xdd, xdd_hat, u first; lambda last
    np.testing.assert_allclose(diag[:10], d[:10], rtol=0, atol=1e-12)
    np.testing.assert_allclose(diag[-2:], d[-2:], rtol=0, atol=1e-14)


def _explicit_chain_rule(m, p, W, V):
    """dE/dW of E = 1/2 |xdd_d - V g_fd(x, xdot, W g_id)|^2 by hand: the Gaussian
    derivative dg_k/du = g_k * (-2 (z - c_k) / width) / delta, then the chain rule."""
    x, xdot, xd, xdd_d = p[0:2], p[2:4], p[4:6], p[6:8]
    g_id = np.asarray(m.id.activation_function(np.r_[x, xdot, xd])).ravel()
    u = W @ g_id
    fd_in = np.r_[x, xdot, u]
    grid = m.fd.grid
    g_fd = np.asarray(m.fd.activation_function(fd_in)).ravel()
    c = grid.centres()
    z = grid.normalise(fd_in)
    cz = (c - np.array(grid.lower)) / grid.delta
    dg_du = g_fd[:, None] * (-2 * (z[None, 4:6] - cz[:, 4:6]) / grid.width) / grid.delta[4:6]
    e = xdd_d - V @ g_fd
    dxhat_du = V @ dg_du                    # 2 x 2
    return -np.outer(dxhat_du.T @ e, g_id)  # dE/dW = -(dxhat/du)^T e g_id^T


def test_ad_distal_gradient_equals_the_explicit_chain_rule():
    rng = np.random.default_rng(5)
    f_eval, f_grad, f_naive = bench.distal_functions(3, 2)
    m = empty_module(3, 2)
    W = 0.3 * rng.standard_normal((2, m.id.grid.n_nodes))
    V = 0.5 * rng.standard_normal((2, m.fd.grid.n_nodes))
    for p in bench.gradient._samples(3, rng).T:
        E, g_ad = f_grad(p, W, V)
        E2, g_naive = f_naive(p, W, V)
        hand = _explicit_chain_rule(m, p, W, V)
        np.testing.assert_allclose(float(E), float(f_eval(p, W, V)), rtol=1e-14)
        np.testing.assert_allclose(float(E2), float(E), rtol=1e-14)
        np.testing.assert_allclose(np.asarray(g_ad), hand, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(np.asarray(g_naive), hand, rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_bench_quick_json_prints_only_json():
    env = dict(os.environ)
    proc = subprocess.run([sys.executable, "-m", "symmotor", "bench", "--quick", "--json"],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(proc.stdout)
    assert set(res["controller"]) >= {"modules", "fd_nodes", "id_nodes", "sim_s", "wall_s",
                                      "realtime_factor", "numpy_realtime_factor",
                                      "speedup_vs_numpy", "max_state_diff", "peak_rss_mb"}
    assert set(res["distal"]) >= {"eval_s", "grad_s", "grad_over_eval", "naive_jacobian_s"}
    assert isinstance(res["machine"], dict) and res["machine"]["cores"] >= 1
    assert res["growth"] and res["controller"]["modules"] == 2
    fast, batch = res["controller"]["fast"], res["controller"]["batch"]
    assert set(fast) >= {"us_per_step", "realtime_factor", "speedup_vs_reference",
                         "max_rel_diff", "fraction_of_bound"}
    assert set(batch) >= {"size", "us_per_controller_step", "throughput_vs_fast"}
    assert batch["identical"] and batch["size"] >= 2 and batch["throughput_vs_fast"] > 0
