"""Full-controller analysis (symmotor.analysis.atrest, symmotor.analysis.cyclemap) at
small sizes, and the section.

The AD Jacobian of the coupled right-hand side itself is checked against finite
differences in tests/coupled_test.py; here: the low-rank spectrum against the dense one
(counts, the analytic neutral count, eigenvalues), the boundary-layer case, the cycle
map's derivatives (AD through the moves and the central-difference products) against
finite differences through the shared checker, and the periodic cycle's multipliers.
"""
import json

import casadi as ca
import numpy as np
import pytest

from tests.derivcheck import check_derivatives
from symmotor.analysis import atrest, cyclemap, restspectrum
from symmotor.model.params import MoveParams
from symmotor.recipes import random_pair
from symmotor.kernel.build import jit_available

HOME = np.array([0.0, 0.35])


def make(fd_nodes=2, id_nodes=2, seed=0, move=None):
    return random_pair(seed=seed, fd_nodes=fd_nodes, id_nodes=id_nodes, move=move)


@pytest.fixture(scope="module")
def at_rest():
    ctrl = atrest.continuous_form(make())
    pb = atrest.at_rest_problem(ctrl)
    X, info = atrest.at_rest_equilibrium(pb, lam0=[0.5, 0.5])
    return pb, X, info


def test_at_rest_equilibrium_conditions(at_rest):
    pb, X, info = at_rest
    assert info.residual < 1e-9
    assert info.hand_error < 1e-12  # psi_k(x_d) = psi_k(x)
    # sigma_i^2 = |e_i|^2 / 2 makes every soft-max exponent -2: lambda = 1/N exactly,
    # and the blended estimate is exact only with opposite module errors (mirror pair).
    np.testing.assert_allclose(info.lam, [0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(info.sig2, np.square(info.module_errors) / 2, rtol=1e-9)
    np.testing.assert_allclose(info.module_errors[0], info.module_errors[1], rtol=1e-9)


@pytest.mark.slow
def test_low_rank_spectrum_equals_dense_and_analytic_neutral_count(at_rest):
    pb, X, _ = at_rest
    lr = restspectrum.low_rank_spectrum(pb, X, arnoldi_k=4)
    nc = restspectrum.neutral_count(pb.layout)
    assert lr.n == pb.layout.size == 520 and lr.m == nc["m"] == 14
    assert nc["total"] == 2 * 2 * 64 - 2 + 2 * (2 * 64 - 2)
    dense = restspectrum.dense_spectrum(pb, X, tol=lr.tol)
    assert dense.counts == lr.counts
    assert lr.counts["neutral"] == nc["total"] + lr.neutral_blocks["reduced"]
    big = dense.eigenvalues[np.abs(dense.eigenvalues) > 1e3 * lr.tol]
    ref = lr.reduced[np.abs(lr.reduced) > 1e3 * lr.tol]
    assert big.size == ref.size
    for z in ref:
        assert np.min(np.abs(big - z)) < 1e-7 * max(1, abs(z))
    assert lr.checks["null_residual"] < 1e-13
    assert lr.checks["arnoldi_vs_reduced"] < 1e-8
    assert lr.checks["arnoldi_converged"] and lr.checks["arnoldi_residual"] < 1e-8
    again = restspectrum.low_rank_spectrum(pb, X, arnoldi_k=4)  # seeded: the same digits
    assert again.checks["arnoldi"] == lr.checks["arnoldi"]
    # The structural zeros live in the weight blocks, as counted analytically.
    nb = dense.block_shares("neutral")
    weights = sum(nb[b] for b in ("w1", "w2", "v1", "v2"))
    assert weights == pytest.approx(nc["total"], abs=lr.neutral_blocks["reduced"] + 1e-6)


def test_boundary_layers_on_make_every_weight_row_vanish(at_rest, pair):
    pb, X, _ = at_rest
    on = atrest.at_rest_problem(atrest.continuous_form(pair, boundary_layers=True))
    res = restspectrum.boundary_layer_spectrum(on, X)
    assert res["weight_row_norm"] == 0.0
    assert res["counts"]["neutral"] >= res["n_weight_zeros"] == 4 * 128


@pytest.fixture(scope="module")
def cycle():
    move = MoveParams(duration=0.15, sim_time=0.15)
    ctrl = atrest.continuous_form(make(move=move))
    goals = HOME + 0.2 * np.array([[0.0, 1.0], [1.0, 0.0]])
    return cyclemap.CycleMap(ctrl, goals=goals)


@pytest.mark.skipif(not jit_available(), reason="needs a C compiler")
@pytest.mark.parametrize("mode", ["reference", "fast"])
def test_cycle_reaches_in_the_kernel_equal_the_compiled_move(mode, monkeypatch):
    """Reference kernel: the compiled unrolled move bit for bit; fast kernel (the
    default): within the agreement tolerance of the fast kernel (states 1e-10
    relative)."""
    monkeypatch.setenv("SYMMOTOR_KERNEL", mode)
    move = MoveParams(duration=0.15, sim_time=0.15)
    cycle = cyclemap.CycleMap(atrest.continuous_form(make(move=move)),
                              goals=HOME + 0.2 * np.array([[0.0, 1.0], [1.0, 0.0]]))
    assert cycle.move == cycle._kernel_reach
    y = cycle.with_state(cycle.pack(), lam=[0.6, 0.4])
    compiled_move = cycle._functions("move")
    for g in cycle.goals:
        target = np.r_[cycle.start, g]
        ref = np.asarray(compiled_move(y, target, cycle.Wk, cycle.hyper), float).ravel()
        got = cycle.move(y, target, cycle.Wk, cycle.hyper)
        if mode == "reference":
            np.testing.assert_array_equal(got, ref)
        else:
            np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)
        assert not np.array_equal(got, y)
        y = ref


@pytest.mark.slow
def test_cycle_map_derivatives_match_finite_differences(cycle):
    rng = np.random.default_rng(1)
    y0 = cycle.pack()
    B = np.linalg.qr(rng.standard_normal((cycle.dim, 3)))[0]
    B[cycle.indices(["lambda"]), 0] = [0.7, -0.7]  # a responsibility direction too
    Phi = cycle.function()
    a = ca.MX.sym("a", 3)
    G = ca.Function("G", [a], [Phi(ca.DM(y0) + ca.mtimes(ca.DM(B), a), cycle.Wk,
                                   cycle.hyper)])
    check_derivatives(G, [np.zeros(3)], rtol=1e-5, atol=1e-7, h=1e-6)
    # The operator products (AD tangent and central differences) agree with AD.
    J = np.asarray(ca.Function("J", [a], [ca.jacobian(G(a), a)])(np.zeros(3)))
    for method in ("ad", "fd"):
        op = cycle.jacobian_operator(y0, method=method)
        got = np.column_stack([op @ B[:, k] for k in range(3)])
        np.testing.assert_allclose(got, J, rtol=1e-5, atol=1e-7, err_msg=method)


@pytest.mark.slow
def test_cycle_spectrum_matches_dense_monodromy(cycle):
    y0 = cycle.pack()
    M = cycle.jacobian_operator(y0, method="ad").matmat(np.eye(cycle.dim))
    mu = np.linalg.eigvals(M)
    mu = mu[np.argsort(-np.abs(mu))]
    sp = cyclemap.cycle_spectrum(cycle, y0, k=3, method="ad", tol=1e-10, maxiter=200)
    for z in sp.multipliers:
        assert np.min(np.abs(mu - z)) < 1e-6
    np.testing.assert_allclose(np.abs(sp.multipliers), np.abs(mu[:3]), rtol=1e-6)
    np.testing.assert_allclose(sp.averaged, np.log(sp.multipliers) / cycle.period)
    assert sp.arnoldi_converged and sp.converged == 3 and sp.seed == 0
    assert sp.arnoldi_note == "" and sp.to_dict()["arnoldi_note"] == ""
    assert sp.residuals.shape == (3,) and sp.residuals.max() < 1e-6
    # Seeded start vector: a second run repeats every digit.
    again = cyclemap.cycle_spectrum(cycle, y0, k=3, method="ad", tol=1e-10, maxiter=200)
    np.testing.assert_array_equal(again.multipliers, sp.multipliers)
    np.testing.assert_array_equal(again.shares, sp.shares)
    assert again.products == sp.products


def test_cycle_spectrum_out_of_budget_reports_instead_of_raising(cycle):
    y0 = cycle.pack()
    sp = cyclemap.cycle_spectrum(cycle, y0, k=4, method="ad", tol=1e-14, maxiter=1,
                                 ncv=9)
    assert not sp.arnoldi_converged and sp.converged < 4
    assert len(sp.multipliers) == sp.converged == len(sp.residuals)
    d = json.loads(json.dumps(sp.to_dict()))
    assert d["arnoldi_converged"] is False and d["converged"] == sp.converged
    # Every report row built from these multipliers carries the marker.
    assert d["arnoldi_note"].startswith(" [Arnoldi not converged: "
                                        f"{sp.converged} multiplier(s) converged")


def test_periodic_gating_cycle_multipliers(cycle):
    frozen = cyclemap.CycleMap(cycle.ctrl, goals=cycle.goals, learn=False)
    pc = cyclemap.periodic_cycle(frozen, frozen.pack(), warm=2, method="ad")
    assert pc.residual < 1e-9
    # lambda_1 + lambda_2 - 1 decays by (1 - dt / tau_lambda) per 5 ms step of (5.5):
    # an exact multiplier of the cycle (the accuracy check of a known multiplier).
    ctrl = cycle.ctrl
    steps = len(cycle.goals) * ctrl.move.n_steps
    known = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** steps
    assert np.min(np.abs(pc.multipliers - known)) < 1e-9
    fd = frozen.block_jacobian(pc.y, ["lambda", "sigma2"], method="fd")
    np.testing.assert_allclose(fd, pc.matrix, rtol=1e-5, atol=1e-8)


@pytest.mark.slow
def test_section_runs_quick_and_returns_the_keys(tmp_path):
    import symmotor.reproduce.sections  # noqa: F401  (registers the sections)
    from symmotor.reproduce.report import run_sections
    res, text = run_sections(["full_controller"], tmp_path, quick=True)
    r = json.loads(text)["full_controller"]
    for key in ("state_dim", "blocks", "eigen", "along_motion", "verdict", "wall_s"):
        assert key in r
    assert r["blocks"]["arm"]["size"] == 4
    assert r["state_dim"] == sum(b["size"] for b in r["blocks"].values())
    for key in ("n_stable", "n_neutral", "n_unstable", "leading", "lambda_block"):
        assert key in r["eigen"]
    assert r["eigen"]["n_stable"] + r["eigen"]["n_neutral"] + r["eigen"]["n_unstable"] \
        == r["state_dim"]
    for key in ("averaged_eigenvalues", "floquet_multipliers"):
        assert isinstance(r["along_motion"][key], list)
    assert (tmp_path / "figures" / "full_controller_spectrum.png").exists()
