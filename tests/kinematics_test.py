"""Kinematic nets of section 7.3: training, the distal gradient (3.9), the section."""
import json
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from tests.derivcheck import check_derivatives
from symmotor import Arm
from symmotor.networks.kinematics import (KinematicParams, distal_step_function, fk_errors,
                                 ik_errors, init_ik, joint_step_function, load_models,
                                 load_or_train, new_fk_net, new_ik_net, presentation_order,
                                 quick_params, rms_mm, save_models, train_both, train_fk,
                                 train_ik, validation_mesh, workspace_mesh)
from symmotor.networks.rbf import Grid, RBFNet

QUICK = quick_params()


def _norm(e):
    return np.hypot(e["x"], e["y"])


def _gauss(grid, u):
    """Activations and their input Jacobian, written out by hand: (n,), (n, n_in)."""
    z = (np.asarray(u) - np.array(grid.lower)) / grid.delta
    c = (grid.centres() - np.array(grid.lower)) / grid.delta
    g = np.exp(-((z - c) ** 2).sum(1) / grid.width)
    dg = g[:, None] * (-2 * (z - c) / grid.width) / grid.delta
    return g, dg


@pytest.fixture(scope="module")
def trained_fk():
    fk = new_fk_net(QUICK)
    hist = train_fk(fk, QUICK)
    return fk, hist


def test_training_lowers_fk_and_ik_error(trained_fk):
    V = validation_mesh(QUICK)
    fk, hist = trained_fk
    before = rms_mm(fk_errors(new_fk_net(QUICK), V))
    after = rms_mm(fk_errors(fk, V))
    assert _norm(after) < 0.02 * _norm(before)
    assert hist.shape == (QUICK.passes, 2) and np.all(hist[-1] < hist[0])
    ik = init_ik(new_ik_net(QUICK), QUICK)
    ik_before = rms_mm(ik_errors(ik, V))
    h = train_ik(ik, fk, QUICK, passes=2)
    ik_mid = rms_mm(ik_errors(ik, V))
    train_ik(ik, fk, QUICK, passes=3)
    ik_after = rms_mm(ik_errors(ik, V))
    assert _norm(ik_after) < _norm(ik_mid) < 0.2 * _norm(ik_before)
    assert h["outside_fk"].max() == 0 and h["min_elbow"].min() > 0


@pytest.mark.parametrize("outcome", ["arm", "model"])
def test_distal_gradient_equals_hand_chain_rule(outcome):
    rng = np.random.default_rng(1)
    fk = RBFNet(Grid((-1.0, 0.0), (2.0, 3.0), (3, 3)), 2, rng.normal(0, 0.2, (2, 9)), "fk")
    ik = RBFNet(Grid((-0.25, 0.1), (0.25, 0.6), (3, 3)), 2,
                np.array([[0.4], [1.5]]) + rng.normal(0, 0.1, (2, 9)), "ik")
    xd, alpha = np.array([0.07, 0.31]), 0.7
    step = distal_step_function(fk, ik, outcome=outcome)
    W_next, err, theta = (np.asarray(a) for a in step(ik.W, xd, fk.W, alpha))
    # by hand: theta = W_ik g_ik, x_hat = W_fk g_fk(theta), J_fk = W_fk dg_fk/dtheta
    g_ik, _ = _gauss(ik.grid, xd)
    th = ik.W @ g_ik
    g_fk, dg_fk = _gauss(fk.grid, th)
    J_fk = fk.W @ dg_fk
    x = Arm().fk(th) if outcome == "arm" else fk.W @ g_fk
    e = xd - x
    dpsi_dW = np.kron(g_ik[None, :], np.eye(2))  # d theta / d vec(W_ik), column-major vec
    grad = -dpsi_dW.T @ J_fk.T @ e  # (3.9)
    np.testing.assert_allclose(theta.ravel(), th, rtol=1e-12)
    np.testing.assert_allclose(err.ravel(), e, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(W_next, ik.W - alpha * grad.reshape(2, 9, order="F"),
                               rtol=1e-10, atol=1e-14)
    # the hand-made Jacobian of the forward net agrees with AD (checked against FD)
    check_derivatives(fk.function, [th, fk.W])
    u = ca.SX.sym("u", 2)
    J_ad = ca.Function("J", [u], [ca.jacobian(fk.output(u, fk.W), u)])(th)
    np.testing.assert_allclose(np.asarray(J_ad), J_fk, rtol=1e-10, atol=1e-14)
    if outcome == "model":
        # the step is -alpha times the gradient of E = 1/2 ||x_d - phi_fk(psi_ik(x_d, W))||^2
        W = ca.SX.sym("W", 2, 9)
        r = xd - fk.output(ik.output(ca.DM(xd), W), fk.W)
        E = ca.Function("E", [W], [0.5 * ca.dot(r, r)])
        check_derivatives(E, [ik.W])
        dE = ca.Function("dE", [W], [ca.gradient(E(W), W)])(ik.W)
        np.testing.assert_allclose(W_next, ik.W - alpha * np.asarray(dE), rtol=1e-10,
                                   atol=1e-14)


def test_joint_step_is_the_two_steps_side_by_side():
    rng = np.random.default_rng(2)
    fk = RBFNet(Grid((-1.0, 0.0), (2.0, 3.0), (3, 3)), 2, rng.normal(0, 0.2, (2, 9)), "fk")
    ik = RBFNet(Grid((-0.25, 0.1), (0.25, 0.6), (3, 3)), 2,
                np.array([[0.4], [1.5]]) + rng.normal(0, 0.1, (2, 9)), "ik")
    xd = np.array([-0.05, 0.4])
    th = Arm().ik(xd)
    joint = joint_step_function(fk, ik)
    Wf, Wi, e_fk, e_ik, th_hat = (np.asarray(a) for a in joint(fk.W, ik.W, xd, th, 0.9, 0.6))
    Wi_ref, e_ref, _ = (np.asarray(a) for a in distal_step_function(fk, ik)(ik.W, xd, fk.W, 0.6))
    Wf_ref, ef_ref = (np.asarray(a) for a in fk.step_function(fk.W, th, xd, 0.9, 0, 0))
    np.testing.assert_allclose(Wi, Wi_ref, rtol=1e-12)
    np.testing.assert_allclose(Wf, Wf_ref, rtol=1e-12)
    np.testing.assert_allclose(e_fk, ef_ref, rtol=1e-12)


@pytest.mark.slow
def test_both_untrained_learn_together():
    kp = replace(QUICK, passes=3)
    V = validation_mesh(kp)
    fk, ik = new_fk_net(kp), init_ik(new_ik_net(kp), kp)
    ik0 = rms_mm(ik_errors(ik, V))
    h = train_both(fk, ik, kp)
    assert h["fk_rms_mm"].shape == (3, 2) and np.all(h["fk_rms_mm"][-1] < h["fk_rms_mm"][0])
    assert _norm(rms_mm(ik_errors(ik, V))) < 0.2 * _norm(ik0)
    assert _norm(rms_mm(fk_errors(fk, V))) < 10


def test_zero_start_runs_away_to_a_negative_elbow(trained_fk):
    # Kept visible: from zero weights the distal teacher leaves D_fk.
    fk, _ = trained_fk
    ik = init_ik(new_ik_net(QUICK), QUICK, how="zero")
    h = train_ik(ik, fk, QUICK, passes=3)
    assert h["min_elbow"].min() < 0 and h["outside_fk"].max() > 0.5
    assert fk.stats.outside > 0


def test_mesh_and_presentation_order():
    kp = KinematicParams(mesh=0.1)
    X = workspace_mesh(kp)
    assert X.shape == (25, 2)
    np.testing.assert_allclose(X[[0, -1]], [[-0.2, 0.15], [0.2, 0.55]])
    V = validation_mesh(kp)
    assert V.shape == (16, 2) and np.allclose(V[0], [-0.15, 0.2])
    rows = X[presentation_order(X, "mesh_x", None)]
    assert np.all(np.diff(rows[:5, 0]) > 0) and np.all(rows[:5, 1] == 0.15)
    cols = X[presentation_order(X, "mesh_y", None)]
    assert np.all(np.diff(cols[:5, 1]) > 0) and np.all(cols[:5, 0] == -0.2)
    a = presentation_order(X, "shuffle", np.random.default_rng(3))
    b = presentation_order(X, "shuffle", np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert sorted(a) == list(range(25))
    with pytest.raises(ValueError, match="order must be one of"):
        presentation_order(X, "spiral", None)


@pytest.mark.parametrize("kwargs,message", [
    (dict(order="spiral"), "order must be one of"),
    (dict(outcome="teacher"), "outcome must be one of"),
    (dict(ik_init="random"), "ik_init must be one of"),
    (dict(mesh=-0.002), "mesh must be > 0, got -0.002"),
    (dict(mesh=1.0), "mesh=1.0 must be <= the workspace size"),
    (dict(fk_nodes=(7, 1)), r"fk_nodes must be two integers >= 2, got \(7, 1\)"),
    (dict(passes=-1), "passes must be an integer >= 0, got -1"),
    (dict(alpha_fk=0), "alpha_fk must be > 0, got 0"),
    (dict(workspace_upper=(0.2, 0.1)), "workspace_upper"),
])
def test_params_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        KinematicParams(**kwargs)


def test_thesis_defaults():
    kp = KinematicParams()
    assert kp.fk_nodes == kp.ik_nodes == (7, 7) and kp.alpha_fk == 1 and kp.passes == 300
    assert (kp.fk_lower, kp.fk_upper) == ((-1.0, 0.0), (2.0, 3.0))
    assert (kp.ik_lower, kp.ik_upper) == ((-0.25, 0.10), (0.25, 0.60))
    assert kp.mesh == 0.002 and workspace_mesh(kp).shape == (201 * 201, 2)


@pytest.mark.slow
def test_load_or_train_saves_then_reloads(tmp_path):
    kp = replace(QUICK, passes=1, ik_passes=1, mesh=0.04)
    first = load_or_train(tmp_path, kp)
    assert (tmp_path / "fk.npz").exists() and (tmp_path / "ik.npz").exists()
    assert "loaded_from" not in first.info
    again = load_or_train(tmp_path, kp)
    assert again.info["loaded_from"] == str(tmp_path)
    np.testing.assert_array_equal(again[1].W, first.ik.W)
    other = load_or_train(tmp_path, replace(kp, seed=5))  # other parameters: retrain
    assert "loaded_from" not in other.info


def test_load_models_names_a_damaged_file_and_checks_the_pair(tmp_path):
    kp = replace(QUICK, passes=1, ik_passes=1, mesh=0.04)
    fk, ik = new_fk_net(kp), init_ik(new_ik_net(kp), kp)
    save_models(tmp_path / "a", fk, ik, kp)
    assert load_models(tmp_path / "a", kp).ik.W.tolist() == ik.W.tolist()
    assert load_models(tmp_path / "a", replace(kp, seed=9)) is None  # other parameters
    assert load_models(tmp_path / "nothing", kp) is None
    ik2 = RBFNet(ik.grid, 2, ik.W + 1.0, "ik")
    save_models(tmp_path / "b", fk, ik2, kp)
    (tmp_path / "b" / "ik.npz").replace(tmp_path / "a" / "ik.npz")  # one of another pair
    with pytest.raises(ValueError, match="not one trained pair"):
        load_models(tmp_path / "a", kp)
    (tmp_path / "a" / "ik.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ValueError, match=r"ik\.npz: unreadable model file") as exc:
        load_models(tmp_path / "a", kp)
    assert "\n" not in str(exc.value)


@pytest.mark.slow
def test_section_runs_quick_and_returns_keys(tmp_path):
    import symmotor.reproduce.sections.kinematics  # noqa: F401  (registers the section)
    from symmotor.reproduce.report import run_sections
    results, _ = run_sections(["kinematics"], tmp_path, quick=True)
    r = results["kinematics"]
    for key in ("fk_rms_mm", "ik_rms_mm", "both_untrained", "passes", "wall_s", "sim_s"):
        assert key in r
    for key in ("fk_rms_mm", "ik_rms_mm"):
        assert set(r[key]) == {"x", "y"} and set(r["both_untrained"][key]) == {"x", "y"}
    assert r["sim_s"] == 0 and r["passes"] == QUICK.passes
    assert (tmp_path / "figures" / "fig7-1_fk_error_vectors.png").exists()
    assert (tmp_path / "figures" / "fig7-2_ik_error_vectors.png").exists()
    json.loads((tmp_path / "results.json").read_text())
    # the saved nets are what load_or_train hands to later tasks in quick mode
    models = load_or_train(tmp_path / "models", quick=True)
    assert models.info["loaded_from"] == str(tmp_path / "models")
