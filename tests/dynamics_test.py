"""Forward dynamic model (section 7.4.1): step, move, training, boundary layer, section."""
import dataclasses
import json

import casadi as ca
import numpy as np
import pytest

from tests.derivcheck import check_derivatives
from symmotor.networks import dynamics as dyn
from symmotor.model.arm import Arm
from symmotor.model.fields import channel_field, curl_field
from symmotor.model.plant import Plant
from symmotor.networks.rbf import RBFNet
from symmotor.model.simulate import openloop_reaches
from symmotor.kernel.build import jit_available


@pytest.fixture(scope="module")
def small():
    """A 64-node (2 per input) trainer, interpreted and compiled."""
    p = dyn.ForwardDynamicsParams(nodes=2, moves=16)
    return dyn.ForwardDynamicsTrainer(p, compile=False), dyn.ForwardDynamicsTrainer(p)


# -- domains and parameters ----------------------------------------------------------

def test_grids_match_the_thesis_domains():
    g3, g4 = dyn.fd_grid(3), dyn.fd_grid(4)
    assert (g3.n_nodes, g4.n_nodes) == (729, 4096)
    assert g3.lower == (-0.25, 0.10, -0.5, -0.5, -1.0, 0.0)
    assert g3.upper == (0.25, 0.60, 0.5, 0.5, 2.0, 3.0)
    gi = dyn.id_grid()
    assert gi.n_nodes == 729
    assert gi.lower[4:] == (-0.20, 0.15) and gi.upper[4:] == (0.20, 0.55)
    assert gi.lower[:4] == g3.lower[:4] and gi.upper[:4] == g3.upper[:4]
    assert dyn.fd_grid((3, 3, 3, 3, 4, 4)).n_nodes == 81 * 16


def test_params_defaults_and_validation():
    p = dyn.ForwardDynamicsParams()
    assert (p.nodes, p.alpha, p.tol, p.moves, p.n_nodes) == ((3,) * 6, 0.2, 0.17, 800, 729)
    assert p.field == {} and p.plant == Plant()
    np.testing.assert_array_equal(p.p_field, [0.0])  # the curl field's default: b_c = 0
    np.testing.assert_array_equal(dyn.ForwardDynamicsParams(field={"b_c": 40.0}).p_field,
                                  [40.0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.alpha = 1.0
    bad = [dict(nodes=1), dict(nodes=(3, 3)), dict(alpha=0.0), dict(alpha=np.nan),
           dict(tol=-0.1), dict(ramp=-1.0), dict(moves=2.5), dict(moves=-1),
           dict(validate_every=0), dict(substeps=0), dict(field={"b_c": np.inf}),
           dict(field={"bc": 40.0}), dict(field=40.0), dict(keep_best=1),
           dict(plant="plant"), dict(width=0.0)]
    for kw in bad:
        with pytest.raises(ValueError):
            dyn.ForwardDynamicsParams(**kw)


# -- the step and the move -------------------------------------------------------------

@pytest.mark.slow
def test_compiled_and_interpreted_moves_agree(small):
    interp, comp = small
    rng = np.random.default_rng(1)
    W0 = 0.1 * rng.standard_normal((2, interp.net.grid.n_nodes))
    goal = interp.goals[2]
    Wi, ri = interp.run_move(W0, goal, field={"b_c": 40.0}, tol=0.05)
    Wc, rc = comp.run_move(W0, goal, field={"b_c": 40.0}, tol=0.05)
    if jit_available():
        assert comp.kernel is not None and interp.kernel is None
    # the in-place kernel repeats the interpreted move bit for bit
    np.testing.assert_array_equal(np.asarray(Wc), np.asarray(Wi))
    np.testing.assert_array_equal(rc, ri)
    vi, vc = interp.validation_run(Wc), comp.validation_run(Wc)
    for key in ("inputs", "xdd", "xdd_hat"):
        np.testing.assert_array_equal(vc[key], vi[key])
        assert vc[key].strides == vi[key].strides  # same layout, so the same reductions
    assert np.count_nonzero(ri[dyn.REC["rate"]]) > 0  # it did learn


def test_chain_and_mapaccum_forms_agree(small):
    interp, _ = small
    ma = dyn.fd_move_function(interp.step, interp.params.move, form="mapaccum")
    W0 = np.full((2, interp.net.grid.n_nodes), 0.05)
    args = [interp.s0, W0, interp.center, interp.goals[5], [0.0], 0.2, 0.1, 0.0]
    for a, b in zip(interp.move_interpreted(*args), ma(*args)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-13)
    with pytest.raises(ValueError, match="form"):
        dyn.fd_move_function(interp.step, form="loop")


@pytest.mark.parametrize("b_c", [0.0, 40.0])
def test_arm_part_matches_openloop_reaches(small, b_c):
    _, tr = small
    goals = tr.goals[[0, 3]]
    reach = openloop_reaches(goals, field={"b_c": b_c}, start=tr.center)
    u, xdd = tr.reach_samples(goals, field={"b_c": b_c})
    T = u.shape[1]
    arm = Arm()
    np.testing.assert_allclose(u[..., :2], reach.x[:, :T], atol=1e-10)
    for k in range(len(goals)):
        xdot = np.stack([arm.jacobian(q) @ dq for q, dq in
                         zip(reach.q[k, :T], reach.dq[k, :T])])
        np.testing.assert_allclose(u[k, :, 2:4], xdot, atol=1e-8)
        np.testing.assert_allclose(u[k, :, 4:], arm.ik(reach.xd[k, :T]), atol=1e-12)
    # the true acceleration (4.3) is the derivative of the hand velocity
    dt = tr.params.move.dt
    central = (u[:, 2:, 2:4] - u[:, :-2, 2:4]) / (2 * dt)
    np.testing.assert_allclose(xdd[:, 1:-1], central, atol=2e-3 * np.abs(xdd).max())


def test_step_derivatives():
    net = RBFNet(dyn.fd_grid(2), 2, name="tiny")
    step = dyn.fd_step_function(net, substeps=2)
    rng = np.random.default_rng(0)
    s = np.r_[Arm().ik([0.05, 0.40]), 0.1, -0.2]
    W = 0.3 * rng.standard_normal((2, net.grid.n_nodes))
    f = ca.Function("f", step.mx_in(), step.call(step.mx_in()))
    # mid-move, error inside the smooth ramp of the shaped step
    out = step(s, W, 0.4, [0.0, 0.35], [0.14, 0.49], 20.0, 0.2, 0.0, 100.0)
    en = np.linalg.norm(np.asarray(out[2])[6:8] - np.asarray(out[2])[8:10])
    assert 0 < en < 100.0
    check_derivatives(f, [s, W, 0.4, [0.0, 0.35], [0.14, 0.49], 20.0, 0.2, 0.1 * en,
                          100.0], rtol=1e-5, atol=1e-7)


def test_arm_sample_function_takes_the_field_parameter_vector():
    plain = dyn.arm_sample_function(substeps=2)
    chan = dyn.arm_sample_function(Plant(field=curl_field() + channel_field()), substeps=2)
    assert plain.size_in(4) == (1, 1) and chan.size_in(4) == (3, 1)
    s = np.r_[Arm().ik([0.03, 0.42]), 0.2, -0.3]
    x0, xf = [0.0, 0.35], [0.0, 0.55]
    a = plain(s, 0.3, x0, xf, 40.0)
    b = chan(s, 0.3, x0, xf, [40.0, 0.0, 0.0])  # channel off: the curl plant
    for u, v in zip(a, b):
        np.testing.assert_allclose(np.asarray(v), np.asarray(u), rtol=0, atol=1e-14)
    c = chan(s, 0.3, x0, xf, [40.0, 6000.0, 150.0])  # hand 3 cm off the path: pulled back
    assert np.asarray(c[2]).ravel()[0] < np.asarray(a[2]).ravel()[0] - 10.0
    check_derivatives(chan, [s, 0.3, x0, xf, [40.0, 6000.0, 150.0]], rtol=1e-6, atol=1e-6)


# -- learning ----------------------------------------------------------------------

def test_boundary_layer_stops_updates(small):
    _, tr = small
    W0 = np.zeros((2, tr.net.grid.n_nodes))
    W, rec = tr.run_move(W0, tr.goals[1], tol=1e6)
    assert np.all(rec[dyn.REC["rate"]] == 0)
    np.testing.assert_array_equal(np.asarray(W), W0)
    W, rec = tr.run_move(W0, tr.goals[1], tol=0.3)
    err = np.linalg.norm(rec[dyn.REC["xdd"]] - rec[dyn.REC["xdd_hat"]], axis=0)
    rate = rec[dyn.REC["rate"]]
    assert np.all(rate[err < 0.3] == 0) and np.all(rate[err >= 0.3] == 0.2)
    assert 0 < np.count_nonzero(rate) < rate.size
    # shaped step: zero below tol, a smooth ramp above it, alpha beyond tol + ramp
    W, rec = tr.run_move(W0, tr.goals[1], tol=0.1, ramp=0.5)
    err = np.linalg.norm(rec[dyn.REC["xdd"]] - rec[dyn.REC["xdd_hat"]], axis=0)
    rate = rec[dyn.REC["rate"]]
    s = np.clip((err - 0.1) / 0.5, 0, 1)
    np.testing.assert_allclose(rate, 0.2 * s * s * (3 - 2 * s), atol=1e-15)
    assert np.any((rate > 0) & (rate < 0.2))


@pytest.mark.slow
def test_training_lowers_validation_error():
    p = dyn.ForwardDynamicsParams(nodes=3, moves=800, validate_every=80)
    tr = dyn.ForwardDynamicsTrainer(p)
    zero = tr.validate(np.zeros((2, 729)))["score"]
    res = tr.train()
    best = tr.validate(res.net.W)
    assert best["score"] == min(h["score"] for h in res.history)
    assert best["score"] < 0.75 * zero
    assert res.best_moves in [h["moves"] for h in res.history]
    assert res.samples[0].shape == (8 * p.move.n_steps, 6)
    assert res.net.stats.outside == 0  # the reaches stay inside D_fd
    # keep_best=False returns the last weights
    p2 = dataclasses.replace(p, moves=16, validate_every=8, keep_best=False)
    res2 = dyn.ForwardDynamicsTrainer(p2).train()
    np.testing.assert_array_equal(res2.net.W, res2.W_final)


def test_lstsq_fit(small):
    _, tr = small
    res = tr.train(moves=8)
    U, A = res.samples
    net, info = tr.fit_lstsq(res.samples, ridges=(1e-3, 1e-1, 10.0))
    assert info["ridge"] in (1e-3, 1e-1, 10.0) and set(info["cv"]) == {1e-3, 1e-1, 10.0}
    W_ref = np.linalg.solve(tr.activations(U).T @ tr.activations(U)
                            + info["ridge"] * np.eye(64), tr.activations(U).T @ A).T
    np.testing.assert_allclose(net.W, W_ref, rtol=1e-8, atol=1e-10)
    assert tr.validate(net.W)["score"] < tr.validate(np.zeros((2, 64)))["score"]


# -- the section -----------------------------------------------------------------------

@pytest.mark.slow
def test_section_quick(tmp_path):
    from symmotor.reproduce import sections as experiments  # noqa: F401
    from symmotor.reproduce.report import run_sections
    results, text = run_sections(["forward_dynamics"], tmp_path, quick=True)
    r = json.loads(text)["forward_dynamics"]
    assert {"models", "wall_s", "sim_s", "wall_per_sim_s"} <= set(r)
    assert [m["nodes"] for m in r["models"]] == [729, 4096]
    for m in r["models"]:
        for key in ("rms_acc", "rms_acc_rotated", "lstsq_rms_acc"):
            assert set(m[key]) == {"x", "y"} and all(np.isfinite(list(m[key].values())))
        assert isinstance(m["moves"], int) and m["moves"] > 0
    assert r["wall_per_sim_s"] > 0 and r["sim_s"] > 0  # a measurement, not a verdict
    for name in ("fd729", "fd4096", "fd729_curl", "fd4096_curl"):
        net, meta = RBFNet.load(tmp_path / "models" / f"{name}.npz")
        assert net.W.shape == (2, meta["nodes"])
    for fig in ("fig7-7_fd729_x", "fig7-8_fd729_y", "fig7-9_fd4096_x", "fig7-10_fd4096_y"):
        assert (tmp_path / "figures" / f"{fig}.png").exists()
