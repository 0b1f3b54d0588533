"""The ``bifurcation`` section and the library maps it calls
(symmotor.analysis.restpoint, regimes, armlinear): the quick section's result contract,
the learning-loop boundary against the bisection of the spectral radius, the rest point's
Hopf frequency against the arm block of the coupled system, and the responsibility
summary on an S-shaped branch with a closed form."""
import json

import casadi as ca
import numpy as np
import pytest

from symmotor.analysis import restspectrum
from symmotor.analysis.armlinear import learning_loop_map
from symmotor.analysis.continuation import continue_equilibria, continue_fixed_points
from symmotor.analysis.regimes import GatingCycle, responsibility_regimes
from symmotor.analysis.restpoint import confirm_hopf, rest_function, rest_start
from symmotor.control.controller import Controller
from symmotor.model.arm import Arm
from symmotor.recipes import empty_module, home_loop_limit, random_pair, sizes
from symmotor.reproduce.sections import bifurcation as bf

HOME = np.array([0.0, 0.35])


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    import symmotor.reproduce.sections  # noqa: F401  (registers the sections)
    from symmotor.reproduce.report import run_sections
    out = tmp_path_factory.mktemp("bifurcation")
    _, text = run_sections(["bifurcation"], out, quick=True)
    return json.loads(text)["bifurcation"], out


@pytest.mark.slow
def test_quick_section_returns_the_keys(quick):
    r, out = quick
    home = r["home"]
    assert isinstance(home["hopf"], list)
    for h in home["hopf"]:
        assert isinstance(h["s"], float) and isinstance(h["frequency_hz"], float)
    for key in ("module1", "module2"):
        assert isinstance(home["b_c"][key]["hopf"], list)
        assert home["b_c"][key]["branch"]["b_c"][-1] == pytest.approx(60.0)
    assert set(r["responsibility_vs_field"]) == set(bf.MAP_STRATEGIES)
    for res in r["responsibility_vs_field"].values():
        assert isinstance(res["folds_b_c"], list) and isinstance(res["hysteresis"], bool)
        rm = res["responsible_module"]
        assert len(rm["b_c"]) == len(rm["module"]) and rm["b_c"][0] == 0.0
        assert rm["b_c"][-1] == 60.0
        assert len(res["ramp"]["b_c"]) == len(res["ramp"]["module"])
    limit = r["learning_limit"]
    assert len(limit["b_c"]) == len(limit["alpha_id"]) > 3
    assert limit["b_c"][0] == 0.0 and limit["b_c"][-1] == 60.0
    for name in ("bifurcation_home", "bifurcation_responsibility",
                 "bifurcation_learning_limit"):
        assert (out / "figures" / f"{name}.png").exists()


@pytest.mark.slow
def test_quick_section_learning_limit_is_the_bisection_limit(quick):
    limit = quick[0]["learning_limit"]
    b, alpha = np.array(limit["b_c"]), np.array(limit["alpha_id"])
    for b_c in (0.0, 40.0):
        j = int(np.argmin(np.abs(b - b_c)))
        assert b[j] == b_c  # the curve is continued in pieces that land on these values
        ref = home_loop_limit(b_c, sizes(quick=True).id_nodes).alpha_limit
        assert abs(alpha[j] - ref) <= 1e-6 * ref
    assert limit["largest_other_modulus"] < 1  # the continued multipliers are the largest


@pytest.mark.slow
def test_learning_limit_curve_passes_through_the_bisection_limit():
    """The loop's Neimark-Sacker curve in (b_c, alpha_id), from the map itself."""
    g2 = home_loop_limit(0.0).g_norm2
    q = Arm().ik(HOME)
    P = learning_loop_map(g2, posture_q=q)
    xi, a = ca.SX.sym("xi", 6), ca.SX.sym("a")
    at_0 = ca.Function("P0", [xi, a], [P(xi, a, 0.0)])
    branch = continue_fixed_points(at_0, np.zeros(6), 0.1, 5.0)
    point = [sp for sp in branch.special if sp.kind != "fold"][0]
    assert point.kind == "neimark_sacker"
    ref0 = home_loop_limit(0.0).alpha_limit
    assert abs(bf.ALPHA_UNIT * point.p - ref0) <= 1e-6 * ref0
    from symmotor.analysis.continuation import continue_special_point
    curve = continue_special_point(P, point, 0.0, 40.0 / bf.B_UNIT, map=True)
    assert curve.stop == "p_stop" and curve.p2[-1] == 40.0 / bf.B_UNIT
    ref40 = home_loop_limit(40.0).alpha_limit
    assert abs(bf.ALPHA_UNIT * curve.p1[-1] - ref40) <= 1e-6 * ref40
    assert np.allclose(np.abs(curve.eigenvalue), 1.0)


def velocity_feedback_pair(c=0.2):
    """Two small modules: module 1 empty (the arm alone: stable), module 2 an inverse
    model whose linearisation at home is a velocity feedback ``u = c D J^-1 xdot`` (with
    ``D = diag(1, 0.2)``, so that the two pairs do not cross together): blending them,
    lambda = (1 - s, s), undamps the arm at one s, a Hopf point."""
    mods = [empty_module(2, 2, name=str(i)) for i in range(2)]
    net = mods[1].id
    z = ca.MX.sym("z", 6)
    g = net.activation_function(z)
    g0, dg = (np.asarray(v, float) for v in
              ca.Function("G", [z], [g, ca.jacobian(g, z)])(np.r_[HOME, 0, 0, HOME]))
    arm = Arm()
    J = np.asarray(arm.jacobian(arm.ik(HOME)), float)
    T = np.zeros((2, 5))
    T[:, 3:5] = c * np.diag([1.0, 0.2]) @ np.linalg.inv(J)
    net.W = T @ np.linalg.pinv(np.column_stack([g0.ravel(), dg[:, :4]]))
    return Controller(mods, lam=[0.5, 0.5])


def test_hopf_frequency_is_the_arm_block_eigenvalue_at_the_located_s():
    ctrl = velocity_feedback_pair()
    F = rest_function(ctrl)
    branch = continue_equilibria(F, rest_start(ctrl), 0.0, 1.0)
    hopf = [sp for sp in branch.special if sp.kind == "hopf"]
    assert len(hopf) == 1 and 0.0 < hopf[0].p < 1.0
    s = hopf[0].p
    assert branch.stable[0] and not branch.stable[-1]
    # The coupled system's own route: every block but the arm frozen.
    ab = restspectrum.arm_block_spectrum(ctrl, [1 - s, s])
    ev = np.array([complex(*z) for z in ab["eigenvalues"]])
    crit = ev[np.argmin(np.abs(ev.real))]
    assert abs(crit.real) < 1e-6
    assert hopf[0].data["frequency"] == pytest.approx(abs(crit.imag), rel=1e-8)
    assert hopf[0].data["frequency_hz"] == pytest.approx(abs(crit.imag) / (2 * np.pi),
                                                         rel=1e-8)
    # The rest point is the one atrest finds (the same equilibrium).
    q = branch.x[hopf[0].index, :2]
    err = np.linalg.norm(np.asarray(Arm().fk(q)).ravel() - HOME)
    assert err == pytest.approx(ab["hand_error"], abs=1e-9)


@pytest.mark.slow
def test_hopf_point_is_confirmed_by_integration():
    ctrl = velocity_feedback_pair()
    F = rest_function(ctrl)
    # Small steps: the neighbours of the Hopf point, where the kicked arm is integrated,
    # grow or decay slowly enough to stay in the linear range over T.
    branch = continue_equilibria(F, rest_start(ctrl), 0.0, 1.0, step=0.01,
                                 max_step=0.02)
    hopf = [sp for sp in branch.special if sp.kind == "hopf"][0]
    conf = confirm_hopf(F, branch, hopf, T=6.0)
    assert conf["confirmed"]
    for side in ("below", "above"):
        assert conf[side]["measured_rate"] == pytest.approx(conf[side]["predicted_rate"],
                                                            rel=0.05, abs=0.02)


def test_responsibility_regimes_on_an_s_shaped_branch():
    """``x' = a + x - x**3`` as the log-odds of lambda_1 against ``b_c = B_UNIT a``
    (a shifted so that the S spans [0, 60] N s/m): folds at ``a = +-2 / sqrt(27)``, two
    stable regimes between them, hysteresis."""
    a0 = 3.0  # centre of the S in units of B_UNIT
    x, a = ca.SX.sym("x"), ca.SX.sym("a")
    F = ca.Function("F", [x, a], [(a - a0) + x - x**3])
    branch = continue_equilibria(F, [-1.7], 0.0, 6.0, max_points=400)
    folds = [sp.p for sp in branch.special if sp.kind == "fold"]
    w = 2 / np.sqrt(27)
    assert np.allclose(sorted(folds), [a0 - w, a0 + w], atol=1e-8)
    grid = np.linspace(0, 60, 61)
    reg = responsibility_regimes([branch], grid, 2, scale=bf.B_UNIT)
    assert reg["hysteresis"]
    assert reg["folds_b_c"] == pytest.approx(sorted(bf.B_UNIT * np.array(folds)))
    lo, hi = bf.B_UNIT * (a0 - w), bf.B_UNIT * (a0 + w)
    for b, st, u, d in zip(grid, reg["stable"], reg["up"], reg["down"]):
        if b < lo:
            assert st == [2] and u == d == 2  # x < 0: lambda_1 < 1/2
        elif b > hi:
            assert st == [1] and u == d == 1
        else:
            assert st == [1, 2] and (u, d) == (2, 1)


@pytest.mark.parametrize("strategy", ["consolidating", "softmax", "cued"])
def test_gating_cycle_ad_jacobian_matches_central_differences(strategy):
    # The AD Jacobian of map 2 (coordinates and the curl gain) against central
    # differences of the map itself; cued carries its predictor state z in y.
    ctrl = random_pair(strategy, lam=[0.7, 0.3])
    gc = GatingCycle(ctrl, "b_c", bf.B_UNIT)
    assert gc.active_z == (strategy == "cued")
    y = gc.pack([0.7, 0.3], ctrl.sig2, ctrl.z)
    Ja, Jpa = gc.jacobian_ad(y, 1.0)
    h = 1e-5
    Jc = np.column_stack([(gc(y + h * e, 1.0) - gc(y - h * e, 1.0)) / (2 * h)
                          for e in np.eye(gc.n)])
    Jpc = (gc(y, 1.0 + h) - gc(y, 1.0 - h)) / (2 * h)
    np.testing.assert_allclose(Ja, Jc, rtol=0, atol=1e-7)
    np.testing.assert_allclose(Jpa, Jpc, rtol=0, atol=1e-7)
    assert np.abs(Jpa).max() > 1e-2   # the field gain moves the map
