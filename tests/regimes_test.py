"""Library maps of the bifurcation analysis on systems with closed forms: the gating
regimes (symmotor.analysis.regimes) of the two-context toy with a known fold, the
learning-loop boundary (symmotor.analysis.armlinear) against the bisection of the
spectral radius, and the lambda map of N identical modules (symmotor.analysis.lambdamap,
regimes.GatingCycle) against its exact Jacobian."""
import threading

import casadi as ca
import numpy as np
import pytest

from symmotor.analysis.armlinear import feedback_error_step_limit, learning_loop_boundary
from symmotor.analysis.lambdamap import (alr, alr_inverse, alr_tangent, lambda_cycle_multiplier,
                                         lambda_fixed_point)
from symmotor.analysis.regimes import GatingCycle, gating_regimes
from symmotor.control.controller import Controller
from symmotor.control.gating import Softmax
from symmotor.control.toy import W_A, W_B
from symmotor.model.arm import Arm
from symmotor.model.params import MoveParams
from symmotor.recipes import empty_module

X0 = 1.0  # posture of the toy: module features g(x) of symmotor/control/toy.py


class ToyCycle(GatingCycle):
    """The toy's modules (``W_A``, ``W_B``, features ``g`` of symmotor.control.toy) at a
    fixed posture, in a context ``c`` whose true weights are ``W_A + c (W_B - W_A)``, with
    a plant that follows the blended prediction by the gain ``k``:
    ``y = (w_c + k (lambda_1 W_A + lambda_2 W_B - w_c)) . g``. The variances are frozen at
    ``(d.g)^2 / s`` and only lambda is a coordinate (its log-odds). With ``u = 2 lambda_1
    - 1`` the soft-max target of (5.5) is ``1 / (1 + exp(-(beta u + gamma)))``,
    ``beta = s k``, ``gamma = -s (2 c (1 - k) + k - 1)``: a fixed point solves
    ``u = tanh((beta u + gamma) / 2)``, and the folds lie where ``1 - u^2 = 2 / beta``."""

    def __init__(self, k=0.5, s=8.0, steps=200, dt=0.005):
        g = np.array([np.exp(-(X0 - 1) ** 2), np.exp(-(X0 + 1) ** 2)])
        self.dg = float((W_B - W_A) @ g)
        self.k, self.s = k, s
        self.n_modules, self.parameter, self.scale, self.field = 2, "c", 1.0, {}
        self.sig2_0 = np.full(2, self.dg ** 2 / s)
        self.z0, self.active_z, self.n = np.zeros(0), False, 1
        self.cycles, self._count = 0, threading.Lock()
        strategy = Softmax(tau_lambda=0.5, tau_sigma=1e300)
        ell, c = ca.SX.sym("ell"), ca.SX.sym("c")
        lam = ca.vertcat(1 / (1 + ca.exp(-ell)), 1 / (1 + ca.exp(ell)))
        sig2 = ca.DM(self.sig2_0)
        d = W_B - W_A
        for _ in range(steps):
            w_c = ca.DM(W_A) + c * ca.DM(d)
            blend = ca.DM(W_A) + lam[1] * ca.DM(d)
            y = ca.dot(w_c + k * (blend - w_c), ca.DM(g))
            sq = ca.vertcat((y - float(W_A @ g)) ** 2, (y - float(W_B @ g)) ** 2)
            lam, sig2, _ = strategy.step(lam, sig2, sq, ca.SX(0, 1), 0.0, dt)
        out = ca.log(lam[0]) - ca.log(lam[1])
        self._map = ca.Function("toy", [ell, c], [out, ca.jacobian(out, ell),
                                                  ca.jacobian(out, c)])

    @property
    def coordinates(self):
        return "log-odds of lambda"

    def pack(self, lam, sig2=None, z=None):
        return alr(lam)

    def unpack(self, y):
        return alr_inverse(y), self.sig2_0, self.z0

    def cycle(self, lam, sig2, z, value):
        with self._count:
            self.cycles += 1
        return alr_inverse(float(self._map(alr(lam)[0], value)[0])), sig2, z

    def jacobian_ad(self, y, p):
        _, jy, jp = self._map(float(np.ravel(y)[0]), p)
        return np.array([[float(jy)]]), np.array([float(jp)])

    def folds(self):
        """The closed-form folds in c."""
        beta = self.s * self.k
        u = np.sqrt(1 - 2 / beta)
        gamma = 2 * np.arctanh(u) - beta * u
        return sorted((-g / self.s - self.k + 1) / (2 * (1 - self.k))
                      for g in (gamma, -gamma))


def test_gating_regimes_of_the_toy_find_its_known_folds_and_hysteresis():
    toy = ToyCycle()
    lo, hi = toy.folds()
    assert 0.3 < lo < hi < 0.7
    reg = gating_regimes(None, p_range=(0.0, 1.0), cycle=toy, warm=20, newton=8, grid=21,
                         hold_cycles=300, hold_offset=0.05, step=0.1, max_step=0.2,
                         max_points=200)
    s = reg.summary
    assert s["errors"] == []
    np.testing.assert_allclose(s["folds_c"], [lo, hi], rtol=0, atol=1e-5)
    assert s["hysteresis"]
    grid = np.array(s["responsible_module"]["c"])
    up, down = s["responsible_module"]["module"], s["responsible_module"]["module_ramp_down"]
    for c, stable, u, d in zip(grid, s["responsible_module"]["stable_modules"], up, down):
        if c < lo:
            assert stable == [1] and u == d == 1
        elif c > hi:
            assert stable == [2] and u == d == 2
        else:
            assert stable == [1, 2] and (u, d) == (1, 2)
    # Every continued point is a fixed point of the closed form, stable where |mu| < 1.
    beta, k, sc = toy.s * toy.k, toy.k, toy.s
    for br in s["branches"]:
        c = np.array(br["c"])
        u = 2 * np.array(br["lambda"])[:, 0] - 1
        gamma = -sc * (2 * c * (1 - k) + k - 1)
        np.testing.assert_allclose(u, np.tanh((beta * u + gamma) / 2), rtol=0, atol=1e-6)
        slope = beta / 2 * (1 - u ** 2)          # d target / d lambda_1 at the fixed point
        inside = np.abs(slope - 1) > 1e-3
        assert np.all(np.array(br["stable"])[inside] == (slope < 1)[inside])
    assert s["hold_confirms_folds"] and len(s["hold"]) == 4
    assert s["reliable"] and s["slowest_multiplier"] < 1


def test_learning_loop_boundary_is_the_bisection_limit():
    q = Arm().ik([0.05, 0.4])      # another posture than home
    g2 = 3.0
    b = learning_loop_boundary(g2, posture_q=q, values=(0.0, 15.0, 30.0)).summary
    assert b["kind"] == "neimark_sacker"
    assert [c["b_c"] for c in b["checks"]] == [0.0, 15.0, 30.0]
    for c in b["checks"]:
        ref = feedback_error_step_limit(g2, posture_q=q, field={"b_c": c["b_c"]}).alpha_limit
        assert c["bisection"] == ref
        assert abs(c["continued"] - ref) <= 1e-6 * ref
    assert b["largest_other_modulus"] < 1
    # Halving ||g||^2 doubles the limit (the loop depends on alpha ||g||^2 only).
    assert "error" in learning_loop_boundary(g2 / 4, posture_q=q, values=(0.0, 15.0)).summary
    half = learning_loop_boundary(g2 / 2, posture_q=q, values=(0.0, 15.0),
                                  alpha_p=(0.1, 10.0)).summary
    assert half["alpha_id"][-1] == pytest.approx(2 * b["checks"][1]["continued"], rel=1e-6)
    with pytest.raises(ValueError, match="increasing"):
        learning_loop_boundary(g2, posture_q=q, values=(30.0, 0.0))


def identical(n, lam, seed=0, strategy=None):
    """n modules with the same weights, variances frozen: the soft-max target is the
    simplex's centre, and each 5 ms Euler step maps lambda - 1/n to r (lambda - 1/n)."""
    rng = np.random.default_rng(seed)
    mods = [empty_module(2, 2, name=str(i)) for i in range(n)]
    mods[0].fd.W = 0.05 * rng.standard_normal(mods[0].fd.W.shape)
    mods[0].id.W = 0.01 * rng.standard_normal(mods[0].id.W.shape)
    for m in mods[1:]:
        m.fd.W, m.id.W = mods[0].fd.W.copy(), mods[0].id.W.copy()
    strategy = Softmax(tau_sigma=1e300) if strategy is None else strategy
    return Controller(mods, lam=lam, sig2=[1.0] * n, strategy=strategy,
                      move=MoveParams(duration=0.15, sim_time=0.15))


GOALS = [[0.0, 0.45], [0.1, 0.35]]


def exact_jacobian(lam, rK):
    """``d alr(P) / d alr(lam)`` of ``P(lam) = 1/n + rK (lam - 1/n)``: ``rK R(P) T(lam)``
    (T = d lam / d alr, R = d alr / d lam), i.e. ``J_ij = rK (lam_i (delta_ij - lam_j) /
    P_i + lam_N lam_j / P_N)``; for n = 2, ``rK lam_1 lam_2 / (P_1 P_2)``."""
    lam = np.asarray(lam, float)
    n = lam.size
    after = 1 / n + rK * (lam - 1 / n)
    T = alr_tangent(lam)
    R = np.hstack([np.diag(1 / after[:-1]), -np.ones((n - 1, 1)) / after[-1]])
    return rK * R @ T, after


@pytest.mark.parametrize("lam", [[0.6, 0.3, 0.1], [0.25, 0.25, 0.25, 0.25],
                                 [0.05, 0.15, 0.3, 0.5]])
def test_n_module_multipliers_match_the_closed_form(lam):
    n = len(lam)
    ctrl = identical(n, lam)
    rK = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** (len(GOALS)
                                                                  * ctrl.move.n_steps)
    J, after = exact_jacobian(lam, rK)
    out = lambda_cycle_multiplier(ctrl, lam, targets=GOALS)
    np.testing.assert_allclose(out["lambda_after"], after, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["jacobian"], J, rtol=0, atol=1e-10)
    mu = np.linalg.eigvals(J)
    got = np.array([complex(*m) for m in out["multipliers"]])
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(mu), rtol=0, atol=1e-10)
    assert out["multiplier"] == pytest.approx(mu[np.argmax(np.abs(mu))].real, abs=1e-10)
    # The gating cycle map (variances as coordinates too) has the same lambda block; the
    # frozen variances contribute an identity block.
    gc = GatingCycle(ctrl, "b_c", 10.0, goals=GOALS, start=[0.0, 0.35])
    Jy, Jp = gc.jacobian_ad(gc.pack(lam, ctrl.sig2), 1.0)
    np.testing.assert_allclose(Jy[:n - 1, :n - 1], J, rtol=0, atol=1e-10)
    np.testing.assert_allclose(Jy[n - 1:, n - 1:], np.eye(n), rtol=0, atol=1e-12)
    np.testing.assert_allclose(Jp[:n - 1], 0.0, atol=1e-10)  # identical modules: no field


def test_n_module_fixed_point_is_the_centre_with_the_exact_multipliers():
    ctrl = identical(3, [0.7, 0.2, 0.1])
    rK = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** (len(GOALS)
                                                                  * ctrl.move.n_steps)
    fp = lambda_fixed_point(ctrl, targets=GOALS, tol=1e-12, max_cycles=300)
    assert fp["converged"] and fp["reliable"] and fp["multiplier_method"] == "ad"
    np.testing.assert_allclose(fp["lambda"], 1 / 3, atol=1e-10)
    np.testing.assert_allclose(np.array(fp["multipliers"]), [[rK, 0.0], [rK, 0.0]],
                               atol=1e-9)
    assert fp["contraction"] == pytest.approx(rK, rel=1e-3)
    assert fp["multiplier_error"] < 1e-5
    with pytest.raises(ValueError, match="simplex"):
        lambda_cycle_multiplier(ctrl, [0.7, 0.2, 0.2], targets=GOALS)
    with pytest.raises(ValueError, match="3 modules"):
        lambda_cycle_multiplier(ctrl, [0.5, 0.5], targets=GOALS)


def test_gating_regimes_of_three_identical_modules_is_the_centre():
    ctrl = identical(3, [1 / 3] * 3, strategy=Softmax())  # variances filtered: stable
    reg = gating_regimes(ctrl, "b_c", (0.0, 20.0), 10.0, goals=GOALS[:1],
                         start=[0.0, 0.35], warm=40, newton=15, grid=3, max_points=8)
    s = reg.summary
    # (at the centre the responsible module is a tie, so up and down are not compared)
    assert s["branches"] and s["folds_b_c"] == [] and s["other_special_points"] == []
    assert s["branches"][0]["b_c"][0] == 0.0 and s["branches"][0]["b_c"][-1] == 20.0
    assert s["state"]["coordinates"] == "log-ratios of lambda, log sigma^2"
    for br in s["branches"]:
        np.testing.assert_allclose(br["lambda"], 1 / 3, atol=1e-6)
        assert all(br["stable"])
    with pytest.raises(ValueError, match="field parameter"):
        gating_regimes(ctrl, "b_q", (0.0, 1.0))
    with pytest.raises(ValueError, match="low < high"):
        gating_regimes(ctrl, "b_c", (2.0, 1.0))


def test_newton_fixed_point_limits_and_halves_its_steps():
    from symmotor.analysis.fixedpoint import newton_fixed_point
    P = lambda y: y / 2 + 1                    # noqa: E731  fixed point 2, dP/dy = 1/2
    J = lambda y, f: np.array([[0.5]])         # noqa: E731
    full = newton_fixed_point(P, J, [0.0], max_iter=5, tol=1e-12)
    assert full.converged and full.iterations == 2 and full.y[0] == pytest.approx(2.0)
    limited = newton_fixed_point(P, J, [0.0], max_iter=10, tol=1e-12, max_step=0.5)
    assert limited.converged and limited.iterations == 5   # four steps of 0.5, then done
    short = newton_fixed_point(P, J, [0.0], max_iter=2, tol=1e-12, max_step=0.5)
    assert not short.converged and short.residual == pytest.approx(0.5)  # at y = 1
    # Not finite beyond y = 1.2: the step from 0 to 2 is halved to 1; from there no step
    Q = lambda y: np.where(y > 1.2, np.nan, y / 2 + 1)   # noqa: E731
    halved = newton_fixed_point(Q, J, [0.0], max_iter=1, tol=1e-12, halvings=2)
    assert halved.y[0] == 1.0 and not halved.converged
    failed = newton_fixed_point(Q, J, [0.0], max_iter=3, tol=1e-12, halvings=1)
    assert not failed.converged and failed.residual == float("inf")  # (1 and 0.5 fail)
    with_jac = newton_fixed_point(P, J, [2.0], jacobian_at_solution=True)
    assert with_jac.converged and with_jac.iterations == 1 and with_jac.jacobian[0, 0] == 0.5
