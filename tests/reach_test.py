"""Reach stability (:mod:`symmotor.analysis.reach`) against independent routes: the poles
of :func:`arm_linearisation` (closed form), the AD and finite-difference Jacobians of the
controller's own ``arm_rhs``, the matrix exponential for a constant loop, and loops built
to be destabilised through one input path of the inverse net."""
import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from symmotor.analysis.armlinear import arm_linearisation
from symmotor.analysis.reach import FEEDBACK_PATHS, reach_stability
from symmotor.control.controller import Controller
from symmotor.model.arm import Arm
from symmotor.model.trajectory import min_jerk
from symmotor.recipes import empty_module

START, GOAL = np.array([0.0, 0.35]), np.array([0.1, 0.45])
FIELD = {"b_c": 40.0}
TIMES = np.linspace(0.1, 0.9, 5)


def controller(id_nodes=2):
    return Controller([empty_module(2, id_nodes)], lam=[1.0], strategy="fixed")


def desired_states(ctrl, times):
    arm = Arm(ctrl.arm_params)
    pos, vel, _ = min_jerk(times, START, GOAL, ctrl.move.duration)
    qs = [arm.ik(p) for p in pos]
    return pos, [np.r_[q, np.linalg.solve(arm.jacobian(q), v)] for q, v in zip(qs, vel)]


def sorted_ev(ev):
    ev = np.asarray(ev)
    return ev[np.lexsort((ev.imag, ev.real))]


def test_without_learned_weights_the_loop_is_the_arm_alone():
    ctrl = controller()
    rep = reach_stability(ctrl, START, GOAL, field=FIELD, times=TIMES)
    pos, states = desired_states(ctrl, TIMES)
    for ev, s in zip(rep.eigenvalues, states):
        poles = arm_linearisation(ctrl.plant, posture_q=s[:2], velocity=s[2:],
                                  q_eq=s[:2], field=FIELD).poles()   # u = IK(x_d) = q_d
        np.testing.assert_allclose(sorted_ev(ev), sorted_ev(poles), rtol=1e-10, atol=1e-9)
    assert rep.stable and rep.destabilising == () and set(rep.held) == set(FEEDBACK_PATHS)


def test_the_three_paths_sum_to_the_jacobian_of_arm_rhs():
    ctrl = controller()
    rng = np.random.default_rng(3)
    W = 0.05 * rng.normal(size=ctrl.modules[0].id.W.shape)
    ctrl.modules[0].id.W = W
    rep = reach_stability(ctrl, START, GOAL, field=FIELD, times=TIMES)
    S, XD, TG = ca.SX.sym("s", 4), ca.SX.sym("xd", 2), ca.SX.sym("tg", 4)
    sdot = ctrl.arm_rhs(S, XD, [ca.DM(W)], ca.DM(ctrl.lam), None,
                        ctrl.plant.values(**FIELD), TG)[0]
    f = ca.Function("f", [S, XD, TG], [sdot])
    jac = ca.Function("j", [S, XD, TG], [ca.jacobian(sdot, S)])
    tg = np.r_[START, GOAL]
    pos, states = desired_states(ctrl, TIMES)
    for ev, p, s in zip(rep.eigenvalues, pos, states):
        J = np.asarray(jac(s, p, tg))
        np.testing.assert_allclose(sorted_ev(ev), sorted_ev(np.linalg.eigvals(J)),
                                   rtol=1e-9, atol=1e-8)
        h = 1e-6   # an independent route: central differences of the same equations
        fd = np.column_stack([(np.asarray(f(s + h * e, p, tg)) -
                               np.asarray(f(s - h * e, p, tg))).ravel() / (2 * h)
                              for e in np.eye(4)])
        np.testing.assert_allclose(fd, J, rtol=1e-6, atol=1e-4)


def test_growth_of_a_constant_loop_is_the_matrix_exponential():
    """At rest (start = goal) the linearisation does not vary: Phi = expm(J T)."""
    ctrl = controller()
    rep = reach_stability(ctrl, START, START, field=FIELD, times=[0.2, 0.7])
    s = np.r_[Arm(ctrl.arm_params).ik(START), 0.0, 0.0]
    A = arm_linearisation(ctrl.plant, posture_q=s[:2], q_eq=s[:2], field=FIELD).A
    want = np.linalg.norm(expm(np.asarray(A) * 0.5), 2)
    assert rep.growth == pytest.approx(want, rel=1e-6)
    assert rep.growth_rate == pytest.approx(np.log(want) / 0.5, rel=1e-6)


def _feedback(ctrl, gain, path):
    """Inverse weights fitted (least squares) to ``gain * dq`` (``path="velocity"``: the
    equilibrium point leads the joints, negative damping for a large gain) or to ``gain *
    (q - q_d)`` (``"position"``) around the desired path."""
    arm, rng = Arm(ctrl.arm_params), np.random.default_rng(0)
    pos, vel, _ = min_jerk(np.linspace(0, 1, 41), START, GOAL)
    U, Y = [], []
    for p, v in zip(pos, vel):
        for _ in range(20):
            x, xdot = p + rng.normal(0, 0.01, 2), v + rng.normal(0, 0.05, 2)
            q = arm.ik(x)
            dq = np.linalg.solve(arm.jacobian(q), xdot)
            U.append(np.r_[x, xdot, p])
            Y.append(gain * (dq if path == "velocity" else q - arm.ik(p)))
    ctrl.modules[0].id.fit_lstsq(np.array(U), np.array(Y), ridge=1e-8)
    return ctrl


@pytest.mark.parametrize("path, gain, weak", [("velocity", 0.2, 0.01), ("position", 30.0, 0.3)])
def test_the_destabilising_input_path_is_named(path, gain, weak):
    rep = reach_stability(_feedback(controller(3), gain, path), START, GOAL)
    assert not rep.stable and rep.growth > 1e6
    assert rep.destabilising == (path,), rep.summary()
    other = "position" if path == "velocity" else "velocity"
    assert rep.held[path] < 0 < rep.held[other] and rep.held["inverse_model"] < 0
    weak = reach_stability(_feedback(controller(3), weak, path), START, GOAL)
    assert weak.stable and weak.destabilising == () and weak.growth < 1


@pytest.mark.parametrize("kw, words", [
    ({"start": (0.0, 0.35, 0.0)}, "must have 2 entries"),
    ({"goal": (np.nan, 0.4)}, "goal"),
    ({"times": [0.5, 0.4]}, "times must increase within [0, 1] s"),
    ({"times": [0.5, 1.5]}, "from 0.5 to 1.5"),
])
def test_bad_input_is_named(kw, words):
    args = {"start": START, "goal": GOAL, **kw}
    with pytest.raises(ValueError, match=None) as info:
        reach_stability(controller(), **args)
    assert words in str(info.value)


def test_the_monitor_flags_an_unstable_reach_and_training_records_it(capsys):
    from symmotor.analysis.reach import ReachMonitor
    from symmotor.control.protocol import Block
    from symmotor.control.training import train
    from symmotor.model.params import TargetParams
    unstable = _feedback(controller(3), 0.2, "velocity")
    flag = ReachMonitor()(unstable, START, GOAL, {}, set_index=0)
    assert flag["destabilising"] == ["velocity"] and flag["max_re"] > 0
    assert "through the velocity path" in flag["message"]
    assert ReachMonitor(every=2)(unstable, START, GOAL, {}, set_index=1) is None
    assert ReachMonitor()(controller(), START, GOAL, {}, set_index=0) is None
    # Training records what the monitor says, per reach, and prints it.
    ctrl = controller()
    hist = train(ctrl, Block("demo", reaches=4, targets=TargetParams(n=2)),
                 monitor=ReachMonitor(threshold=-1e9))
    err = capsys.readouterr().err.splitlines()
    assert [(f["set"], f["target"]) for f in hist["flags"]] == \
        list(zip([0, 0, 1, 1], hist["trials"]["target"]))
    assert len(err) == 4 and err[0].startswith("symmotor: demo, set 0, target ")
    assert "flags" not in train(controller(), Block("quiet", reaches=2,
                                                     targets=TargetParams(n=2)))
    with pytest.raises(ValueError, match="every must be an integer >= 1, got 0"):
        ReachMonitor(every=0)
