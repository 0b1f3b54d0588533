"""GRBF networks (3.3), their gradients, online training (3.5)-(3.6) and persistence."""
import json
import re

import casadi as ca
import numpy as np
import pytest

from tests.derivcheck import check_derivatives
from symmotor.networks.rbf import (CompiledPass, DomainStats, Grid, RBFNet, step_size,
                                   train_pass_with)
from symmotor.kernel.build import jit_available
from symmotor.util.io import read_checked_npz, write_checked_npz

GRID = Grid((-1.0, 0.0), (2.0, 3.0), (4, 5))


def _direct_activations(grid, u):
    """exp(-||z - c||^2 / width) over Grid.centres(), in normalised coordinates."""
    z = (np.atleast_2d(u) - np.array(grid.lower)) / grid.delta
    c = (grid.centres() - np.array(grid.lower)) / grid.delta
    return np.exp(-((z[:, None, :] - c[None, :, :]) ** 2).sum(-1) / grid.width)


def _inside(grid, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(grid.lower, grid.upper, (n, grid.n_in))


def test_lstsq_reproduces_a_function_in_its_span():
    rng = np.random.default_rng(0)
    W = rng.standard_normal((3, GRID.n_nodes))
    u = _inside(GRID, 300, 1)
    targets = _direct_activations(GRID, u) @ W.T
    net = RBFNet(GRID, 3).fit_lstsq(u, targets)
    np.testing.assert_allclose(net.W, W, atol=1e-7)
    v = _inside(GRID, 50, 2)
    np.testing.assert_allclose(net.predict(v), _direct_activations(GRID, v) @ W.T,
                               atol=1e-9)


def test_separable_kron_activation_equals_direct_formula():
    grid = Grid((-0.5, 0.1, 2.0), (0.5, 0.6, 3.0), (3, 4, 2), width=0.7)
    u = _inside(grid, 20, 3)
    net = RBFNet(grid, 1)
    np.testing.assert_allclose(net.activations(u), _direct_activations(grid, u),
                               rtol=1e-13, atol=1e-15)
    # first input varies slowest in the node numbering
    c = grid.centres()
    assert c.shape == (24, 3) and np.all(np.diff(c[:, 0]) >= 0)
    np.testing.assert_allclose(c[0:8:2, 1], np.linspace(0.1, 0.6, 4))


def test_ad_input_and_weight_jacobians_match_finite_differences():
    net = RBFNet(GRID, 2)
    rng = np.random.default_rng(4)
    W = rng.standard_normal((2, GRID.n_nodes))
    check_derivatives(net.function, [np.array([0.3, 1.7]), W], rtol=1e-6, atol=1e-8)
    # the training step too (alpha, tol = 0, no ramp): d W_next / d (W, u, target)
    check_derivatives(net.step_function, [W, np.array([0.9, 0.4]), np.array([0.2, -0.1]),
                                          0.5, 0.0, 0.0], rtol=1e-6, atol=1e-8)


def test_step_is_the_gradient_step_of_3_6():
    net = RBFNet(GRID, 2)
    rng = np.random.default_rng(5)
    W, u, t = rng.standard_normal((2, GRID.n_nodes)), np.array([0.1, 2.2]), np.array([1., 2.])
    g = _direct_activations(GRID, u)[0]
    err = t - W @ g
    W_next, e = net.step_function(W, u, t, 0.3, 0.0, 0.0)
    np.testing.assert_allclose(np.asarray(e).ravel(), err, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(W_next), W + 0.3 * np.outer(err, g), rtol=1e-12)


@pytest.mark.slow
def test_train_pass_is_the_online_rule_in_order_and_lowers_validation_error():
    net = RBFNet(GRID, 2)
    u = _inside(GRID, 1500, 6)
    f = lambda q: np.column_stack([np.cos(q[:, 0]) + 0.3 * q[:, 1], np.sin(q[:, 1])])
    # identical to stepping the symbolic rule sample by sample (chunk boundary crossed)
    W = np.zeros_like(net.W)
    ref = []
    for k in range(1030):
        W, e = (np.asarray(a) for a in net.step_function(W, u[k], f(u[k:k + 1])[0], 1.0, 0, 0))
        ref.append(e.ravel())
    errs = net.train_pass(u[:1030], f(u[:1030]), 1.0)
    np.testing.assert_allclose(net.W, W, atol=1e-12)
    np.testing.assert_allclose(errs, np.array(ref), atol=1e-12)
    # and training lowers the error at fresh points
    v = _inside(GRID, 400, 7)
    net.W[:] = 0
    rms0 = np.sqrt(np.mean((f(v) - net.predict(v)) ** 2))
    rng = np.random.default_rng(8)
    history = []
    for _ in range(4):
        idx = rng.permutation(len(u))
        net.train_pass(u[idx], f(u[idx]), 1.0)
        history.append(np.sqrt(np.mean((f(v) - net.predict(v)) ** 2)))
    assert history[-1] < 0.1 * rms0 and history[-1] <= history[0]


def test_boundary_layer_no_update_below_tolerance():
    rng = np.random.default_rng(9)
    W0 = rng.standard_normal((2, GRID.n_nodes))
    net = RBFNet(GRID, 2, W0)
    u = _inside(GRID, 40, 10)
    t = net.predict(u) + rng.uniform(-0.05, 0.05, (40, 2))
    errs = net.train_pass(u, t, 1.0, tol=0.1)  # every |err| <= 0.05 sqrt(2) < 0.1
    assert np.all(np.linalg.norm(errs, axis=1) < 0.1)
    np.testing.assert_array_equal(net.W, W0)
    # one sample above the tolerance moves the weights; one below does not
    W_next, _ = net.step_function(W0, u[0], net.predict(u[0]) + [0.2, 0], 1.0, 0.1, 0.0)
    assert not np.allclose(np.asarray(W_next), W0)
    W_next, _ = net.step_function(W0, u[0], net.predict(u[0]) + [0.09, 0], 1.0, 0.1, 0.0)
    np.testing.assert_array_equal(np.asarray(W_next), W0)


def test_shaped_step_ramp_values():
    alpha, tol, ramp = 2.0, 1.0, 0.2
    vals = {0.5: 0.0, 1.0: 0.0, 1.05: alpha * 0.25**2 * (3 - 0.5), 1.1: alpha / 2,
            1.2: alpha, 5.0: alpha}
    for e, want in vals.items():
        assert float(step_size(e, alpha, tol, ramp)) == pytest.approx(want, abs=1e-14)
    # hard step (ramp 0): the plain boundary layer
    assert float(step_size(0.99, alpha, tol)) == 0 and float(step_size(1.0, alpha, tol)) == alpha
    # monotone, and the compiled step uses the same rate: W' - W = rate * err g^T
    es = np.linspace(0, 2, 201)
    rates = np.array([float(step_size(e, alpha, tol, ramp)) for e in es])
    assert np.all(np.diff(rates) >= 0)
    net = RBFNet(GRID, 2)
    u = np.array([0.5, 1.5])
    g = _direct_activations(GRID, u)[0]
    for e, want in vals.items():
        t = np.array([e, 0.0])  # W = 0: err = t
        W_next, _ = net.step_function(np.zeros((2, GRID.n_nodes)), u, t, alpha, tol, ramp)
        np.testing.assert_allclose(np.asarray(W_next), want * np.outer(t, g), atol=1e-14)


def test_out_of_domain_inputs_are_counted_and_not_clipped():
    rng = np.random.default_rng(11)
    W = rng.standard_normal((2, GRID.n_nodes))
    net = RBFNet(GRID, 2, W)
    outside = np.array([[2.6, -0.4], [-1.5, 1.0]])
    inside = np.array([[0.0, 1.0]])
    y = net.predict(np.vstack([inside, outside]))
    assert net.stats.evaluated == 3 and net.stats.outside == 2
    np.testing.assert_allclose(net.stats.worst, outside)
    np.testing.assert_allclose(y[1:], _direct_activations(GRID, outside) @ W.T, rtol=1e-12)
    clipped = np.clip(outside, GRID.lower, GRID.upper)
    assert not np.allclose(y[1:], _direct_activations(GRID, clipped) @ W.T)
    assert net.stats.to_dict()["fraction_outside"] == pytest.approx(2 / 3)
    net.train_pass(outside, np.zeros((2, 2)), 0.1)
    assert net.stats.outside == 4
    before = net.stats.to_dict()   # an analysis that only reads the net counts nothing
    np.testing.assert_allclose(net.predict(outside, record=False),
                               _direct_activations(GRID, outside) @ net.W.T, rtol=1e-12)
    assert net.stats.to_dict() == before


def test_non_finite_weights_raise_naming_alpha():
    net = RBFNet(GRID, 2)
    u = _inside(GRID, 30, 12)
    net.train_pass(u, np.ones((30, 2)), 1.0)
    W = net.W.copy()
    with pytest.raises(ValueError, match="alpha=1e\\+300"):
        net.train_pass(u, np.full((30, 2), 1e10), 1e300)
    np.testing.assert_array_equal(net.W, W)  # weights left as they were
    with pytest.raises(ValueError, match="alpha=nan"):
        net.train_pass(u, np.ones((30, 2)), float("nan"))


@pytest.mark.slow
def test_compiled_pass_with_two_states_and_padding():
    # a generic fold: two accumulators, a per-sample input, a shared parameter
    s1, s2, x, p = ca.SX.sym("s1", 2), ca.SX.sym("s2"), ca.SX.sym("x", 2), ca.SX.sym("p")
    step = ca.Function("acc2", [s1, s2, x, p], [s1 + p * x, s2 * 0.5 + ca.sum1(x), s1[0] * x])
    run = CompiledPass(step, n_state=2, n_sample=1, chunk=8)
    xs = np.arange(42.0).reshape(21, 2)
    (S1, S2), (y,) = run([np.zeros(2), 1.0], [xs], [0.5])
    a, b, ys = np.zeros(2), 1.0, []
    for row in xs:
        ys.append(a[0] * row)
        a, b = a + 0.5 * row, b * 0.5 + row.sum()
    np.testing.assert_allclose(S1.ravel(), a)
    np.testing.assert_allclose(np.ravel(S2), [b])
    np.testing.assert_allclose(y, np.array(ys))
    (T1, T2), _ = train_pass_with(step, [np.zeros(2), 1.0], [xs], [0.5], n_state=2)
    np.testing.assert_allclose(T1.ravel(), a)
    with pytest.raises(ValueError, match="columns"):
        run([np.zeros(2), 1.0], [xs[:, :1]], [0.5])


def test_save_load_round_trip_and_mismatch(tmp_path):
    rng = np.random.default_rng(13)
    net = RBFNet(GRID, 2, rng.standard_normal((2, GRID.n_nodes)), name="fk")
    path = tmp_path / "models" / "fk.npz"
    net.save(path, passes=np.int64(3), note="x")
    back, meta = RBFNet.load(path, GRID, 2)
    np.testing.assert_array_equal(back.W, net.W)
    assert back.grid == GRID and back.name == "fk" and meta["passes"] == 3
    with pytest.raises(ValueError, match="differs from expected"):
        RBFNet.load(path, Grid((-1.0, 0.0), (2.0, 3.0), (5, 5)))
    with pytest.raises(ValueError, match="n_out=2, expected 3"):
        RBFNet.load(path, n_out=3)
    bad = tmp_path / "bad.npz"
    write_checked_npz(bad, {"W": np.zeros((2, 7))},
                      {"name": "fk", "n_out": 2, "grid": GRID.to_dict()})
    with pytest.raises(ValueError, match=r"shape \(2, 7\), grid needs \(2, 20\)"):
        RBFNet.load(bad)


def _model_contents(path):
    with np.load(path) as d:
        arrays = {k: d[k].copy() for k in d.files}
    return arrays, json.loads(str(arrays.pop("meta")))


def _resigned(change):
    def damage(path):
        arrays, meta = _model_contents(path)
        meta.pop("sha256")
        change(arrays, meta)
        write_checked_npz(path, arrays, meta)
    return damage


def _unsigned(change):
    def damage(path):
        arrays, meta = _model_contents(path)
        change(arrays, meta)
        np.savez(path, **arrays, meta=json.dumps(meta) if isinstance(meta, dict) else meta)
    return damage


@pytest.mark.parametrize("damage,detail", [
    (lambda p: p.write_bytes(p.read_bytes()[:300]), "unreadable model file"),
    (lambda p: p.write_bytes(np.random.default_rng(2).bytes(3000)), "not an .npz archive"),
    (lambda p: p.write_bytes(b""), "not an .npz archive \\(empty\\)"),
    (_unsigned(lambda a, m: a.update(W=np.full_like(a["W"], np.nan))), "checksum mismatch"),
    (_unsigned(lambda a, m: m.pop("sha256")), "no checksum"),
    (_unsigned(lambda a, m: a.update(W=np.array([None, 1.0], dtype=object))),
     "allow_pickle=False"),
    (lambda p: np.savez(p, W=np.zeros((2, 20)), meta='{"name": "fk", "n_out":'),
     "JSONDecodeError"),
    (lambda p: np.savez(p, W=np.zeros((2, 20)), meta="[1, 2]"), "not an object"),
    (lambda p: np.savez(p, W=np.zeros((2, 20))), "KeyError"),
    (_resigned(lambda a, m: a["W"].__setitem__((1, 3), np.inf)), "W must be finite"),
    (_resigned(lambda a, m: m.pop("grid")), "incomplete model file"),
    (_resigned(lambda a, m: m.update(n_out="2")), "incomplete model file"),
    (_resigned(lambda a, m: m["grid"].update(nodes=[4, 1])), "incomplete model file"),
    (_resigned(lambda a, m: a.update(W=a["W"].astype(np.complex128))), "dtype complex"),
])
def test_damaged_model_file_is_one_error_naming_it(tmp_path, damage, detail):
    path = tmp_path / "fk.npz"
    RBFNet(GRID, 2, np.random.default_rng(3).standard_normal((2, 20)), "fk").save(path)
    damage(path)
    with pytest.raises(ValueError, match=detail) as exc:
        RBFNet.load(path, GRID, 2)
    assert str(exc.value).startswith(f"{path}: ") and "\n" not in str(exc.value)


def test_checked_npz_round_trip_and_missing_file(tmp_path):
    path = tmp_path / "x.npz"
    write_checked_npz(path, {"a": np.arange(3.0)}, {"k": np.float64(1.5), "s": "t"})
    arrays, meta = read_checked_npz(path)
    np.testing.assert_array_equal(arrays["a"], np.arange(3.0))
    assert meta == {"k": 1.5, "s": "t"}
    with pytest.raises(ValueError, match="no such file"):
        read_checked_npz(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="reserved"):
        write_checked_npz(path, {"meta": np.zeros(1)}, {})


def test_domain_stats_round_trip():
    net = RBFNet(GRID, 2)
    net.predict(np.array([[0.0, 1.0], [5.0, 1.0], [0.5, -2.0]]))
    d = net.stats.to_dict()
    back = DomainStats.from_dict(json.loads(json.dumps(d)))
    assert back == net.stats and back.to_dict() == d
    for broken in ({**d, "outside": 4}, {**d, "evaluated": -1}, {**d, "outside": 1.5},
                   {"evaluated": 3}, {**d, "examples": [[1, 2]] * 3}):
        with pytest.raises(ValueError, match="domain statistics"):
            DomainStats.from_dict(broken)


@pytest.mark.parametrize("kwargs,message", [
    (dict(alpha=-1), "alpha=-1 must be a finite number >= 0"),
    (dict(alpha=float("inf")), "alpha=inf must be"),
    (dict(alpha="fast"), "alpha='fast' must be"),
    (dict(alpha=[0.1, 0.2]), r"alpha=\[0.1, 0.2\] must be"),
    (dict(alpha=0.1, tol=-0.5), "tol=-0.5 must be"),
    (dict(alpha=0.1, ramp=float("nan")), "ramp=nan must be"),
])
def test_train_pass_rejects_bad_step_sizes(kwargs, message):
    net = RBFNet(GRID, 2)
    u = _inside(GRID, 4, 5)
    with pytest.raises(ValueError, match=message):
        net.train_pass(u, np.zeros((4, 2)), **kwargs)
    assert net.stats.evaluated == 0 and not net.W.any()   # nothing counted or learned


@pytest.mark.parametrize("shape", [(2, 4), (8,), (4, 2, 1), (1, 8)])
def test_targets_of_the_right_size_but_wrong_shape_are_rejected(shape):
    net = RBFNet(GRID, 2)
    u = _inside(GRID, 4, 6)
    with pytest.raises(ValueError, match=rf"targets must have shape \(4, 2\), got "
                                         rf"{re.escape(str(shape))}"):
        net.train_pass(u, np.zeros(shape), 0.1)
    with pytest.raises(ValueError, match=r"targets must have shape \(4, 2\)"):
        net.fit_lstsq(u, np.zeros(shape))
    assert net.stats.evaluated == 0
    # one sample may give its target as (n_out,); a one-output net takes (N,)
    assert net.train_pass(u[0], np.ones(2), 0.1).shape == (1, 2)
    assert RBFNet(GRID, 1).train_pass(u, np.ones(4), 0.1).shape == (4, 1)


@pytest.mark.parametrize("kwargs,message", [
    (dict(lower=(0.0, 1.0), upper=(1.0, 1.0), nodes=(3, 3)), r"upper\[1\]=1.0 must be > lower\[1\]=1.0"),
    (dict(lower=(0.0,), upper=(1.0,), nodes=(1,)), r"nodes\[0\] must be an integer >= 2, got 1"),
    (dict(lower=(0.0,), upper=(1.0,), nodes=(2.5,)), r"nodes\[0\] must be an integer >= 2, got 2.5"),
    (dict(lower=(0.0,), upper=(1.0,), nodes=(3,), width=0.0), r"width must be > 0, got 0.0"),
    (dict(lower=(0.0,), upper=(1.0,), nodes=(3,), width=-1), r"width must be > 0, got -1"),
    (dict(lower=(np.nan,), upper=(1.0,), nodes=(3,)), r"lower must be finite"),
    (dict(lower=(0.0, 0.0), upper=(1.0,), nodes=(3,)), r"must be 1-D sequences of one length"),
    (dict(lower=(0.0,), upper=(1.0,), nodes=3), r"must be 1-D sequences of one length"),
])
def test_bad_grid_input_names_value_and_limit(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Grid(**kwargs)


def test_bad_net_input():
    with pytest.raises(ValueError, match="n_out must be an integer >= 1, got 0"):
        RBFNet(GRID, 0)
    with pytest.raises(ValueError, match=r"weights must have shape \(2, 20\)"):
        RBFNet(GRID, 2, np.zeros((2, 3)))
    net = RBFNet(GRID, 2)
    with pytest.raises(ValueError, match="2 columns"):
        net.predict(np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"targets must have shape \(4, 2\)"):
        net.train_pass(np.zeros((4, 2)), np.zeros((4, 3)), 1.0)


def test_an_empty_batch_gives_an_empty_batch():
    net = RBFNet(GRID, 2, np.ones((2, GRID.n_nodes)))
    none = np.zeros((0, 2))
    assert net.predict(none).shape == (0, 2)
    assert net.activations(none).shape == (0, GRID.n_nodes)
    assert net.train_pass(none, np.zeros((0, 2)), 0.1).shape == (0, 2)
    assert (net.W == 1).all() and net.stats.evaluated == 0
    with pytest.raises(ValueError, match="at least one sample"):
        net.fit_lstsq(none, np.zeros((0, 2)))


def _chunked(run):
    """The same pass through the chunked mapaccum fold (the no-compiler path)."""
    twin = CompiledPass(run.step, run.n_state, run.n_sample, chunk=run.chunk)
    twin.__dict__["fold"] = None
    return twin


@pytest.mark.skipif(not jit_available(), reason="needs a C compiler")
@pytest.mark.parametrize("which", ["fk", "distal", "joint"])
def test_c_fold_equals_chunked_fold_bit_for_bit(which):
    from symmotor.model.arm import Arm
    from symmotor.networks.kinematics import (KinematicParams, distal_step_function,
                                              init_ik, joint_step_function, new_fk_net,
                                              new_ik_net, workspace_mesh)
    kp = KinematicParams(mesh=0.02)
    fk, ik = new_fk_net(kp), init_ik(new_ik_net(kp), kp)
    rng = np.random.default_rng(5)
    fk.W = 0.1 * rng.standard_normal(fk.W.shape)
    X = workspace_mesh(kp)[rng.permutation(len(workspace_mesh(kp)))]
    Q = Arm().ik(X)
    if which == "fk":
        run = CompiledPass(fk.step_function, 1, 2, chunk=64)
        args = ([fk.W], [Q, X], [1.0, 0.0, 0.0])
    elif which == "distal":
        run = CompiledPass(distal_step_function(fk, ik, None, "arm"), 1, 1, chunk=64)
        args = ([ik.W], [X], [fk.W, 1.0])
    else:
        run = CompiledPass(joint_step_function(fk, ik, None, "arm", "mesh"), 2, 2, chunk=64)
        args = ([fk.W, ik.W], [X, Q], [1.0, 1.0])
    assert run.fold is not None and len(X) % run.chunk  # a padded last chunk
    state, outs = run(*args)
    state0, outs0 = _chunked(run)(*args)
    for a, b in zip(state + outs, state0 + outs0):
        assert a.shape == b.shape and a.flags.f_contiguous == b.flags.f_contiguous
        np.testing.assert_array_equal(a, b)


@pytest.mark.skipif(not jit_available(), reason="needs a C compiler")
def test_c_fold_divergence_names_the_same_samples():
    net = RBFNet(GRID, 2)
    u = _inside(GRID, 300, 12)
    t = np.full((300, 2), 1e10)
    run = CompiledPass(net.step_function, 1, 2, chunk=16)
    messages = []
    for r in (run, _chunked(run)):
        with pytest.raises(ValueError) as info:
            r([net.W], [u, t], [1e300, 0.0, 0.0], {"alpha": 1e300})
        messages.append(str(info.value))
    assert messages[0] == messages[1] and "samples 0..15" in messages[0]
