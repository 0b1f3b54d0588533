"""Tests of symmotor.arm: kinematics (4.1)-(4.3), dynamics (4.4)/(A.1)-(A.2), (4.11)."""
import casadi as ca
import numpy as np
import pytest

from tests.derivcheck import check_derivatives
from symmotor.model import arm as arm_mod
from symmotor.model.arm import Arm
from symmotor.model.params import ArmParams
from symmotor.model.simulate import make_integrator

P = ArmParams()
ARM = Arm(P)
RNG_SEED = 20240601


def random_states(n, seed=RNG_SEED):
    """Random (q, dq) in D_fk (theta1 in [-1, 2], theta2 in (0, 3]) with |dq| <= 3 rad/s."""
    rng = np.random.default_rng(seed)
    q = np.column_stack([rng.uniform(-1, 2, n), rng.uniform(0.05, 3, n)])
    return q, rng.uniform(-3, 3, (n, 2))


def reachable_grid(n=21):
    """Grid over D_ik (x in [-.25, .25], y in [.10, .60]) kept strictly inside the annulus."""
    xs, ys = np.meshgrid(np.linspace(-0.25, 0.25, n), np.linspace(0.10, 0.60, n))
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    inner, outer = P.reach
    r = np.hypot(*pts.T)
    return pts[(r > inner + 1e-6) & (r < outer - 1e-3)]


# --- inertia and Coriolis, (A.2) ------------------------------------------------------

def test_inertia_symmetric_positive_definite_over_workspace():
    th1, th2 = np.meshgrid(np.linspace(-1, 2, 13), np.linspace(0, 3, 13)[1:])
    for q in np.column_stack([th1.ravel(), th2.ravel()]):
        H = ARM.inertia(q)
        np.testing.assert_array_equal(H, H.T)
        assert np.linalg.eigvalsh(H).min() > 0, f"H not PD at q={q}"


def test_inertia_closed_form_extremes():
    # H22 is constant; H11 is largest at full extension and H12 = H22 + m2 l1 l2cm cos(th2).
    H0, Hpi = ARM.inertia([0.3, 0.0]), ARM.inertia([0.3, np.pi])
    a = P.m2 * P.l1 * P.l2cm
    assert H0[1, 1] == pytest.approx(P.m2 * P.l2cm**2 + P.I2, rel=1e-14)
    assert H0[0, 0] - Hpi[0, 0] == pytest.approx(4 * a, rel=1e-12)
    assert H0[0, 1] - H0[1, 1] == pytest.approx(a, rel=1e-12)


def test_hdot_minus_2c_is_skew_symmetric():
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    Hdot = ca.reshape(ca.jtimes(ca.vec(arm_mod.inertia(q, P)), q, dq), 2, 2)
    N = ca.Function("N", [q, dq], [Hdot - 2 * arm_mod.coriolis(q, dq, P)])
    for qi, dqi in zip(*random_states(20)):
        Ni = np.asarray(N(qi, dqi))
        assert np.abs(Ni).max() > 1e-3  # not trivially zero
        np.testing.assert_allclose(Ni + Ni.T, 0, atol=1e-13)


def test_hdot_by_finite_differences_matches_ad():
    q, dq = random_states(1, seed=3)
    h = 1e-6
    fd = (ARM.inertia(q[0] + h * dq[0]) - ARM.inertia(q[0] - h * dq[0])) / (2 * h)
    qs, dqs = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    Hdot = ca.Function("Hdot", [qs, dqs],
                       [ca.reshape(ca.jtimes(ca.vec(arm_mod.inertia(qs, P)), qs, dqs), 2, 2)])
    np.testing.assert_allclose(np.asarray(Hdot(q[0], dq[0])), fd, atol=1e-8)


def _energy_ode(dissipative):
    """Free arm: H qdd + C dq = -B dq (dissipative) or = 0, from the arm expressions."""
    s = ca.SX.sym("s", 4)
    q, dq = s[:2], s[2:]
    if dissipative:  # K vanishes identically with q_eq = q; B is the thesis's (7.2)
        qdd = arm_mod.accel(q, dq, q, ca.DM.zeros(2), P)
    else:            # K = B = 0, no field: H qdd = -C dq
        qdd = ca.solve(arm_mod.inertia(q, P), -ca.mtimes(arm_mod.coriolis(q, dq, P), dq))
    energy = ca.Function("T", [s], [0.5 * ca.bilin(arm_mod.inertia(q, P), dq, dq)])
    return {"x": s, "ode": ca.vertcat(dq, qdd)}, energy


@pytest.mark.parametrize("method,rtol", [("rk", 1e-9), ("cvodes", 5e-8)])
def test_kinetic_energy_conserved_without_muscles(method, rtol):
    dae, energy = _energy_ode(dissipative=False)
    times = np.linspace(0, 1.0, 201)
    s0 = np.array([0.2, 1.2, 2.0, -3.0])
    F = make_integrator("free", dae, times, method=method)
    traj = np.asarray(F(x0=s0)["xf"])
    e = np.asarray(energy.map(traj.shape[1])(traj)).ravel()
    e0 = float(energy(s0))
    assert np.abs(traj[1, :] - s0[1]).max() > 0.5  # the elbow really moves
    np.testing.assert_allclose(e, e0, rtol=rtol)


def test_viscosity_dissipates_energy_at_rate_dq_B_dq():
    # Energy balance T(t) + int_0^t dq^T B dq = T(0), the dissipated work as an extra state.
    dae, energy = _energy_ode(dissipative=True)
    dq = dae["x"][2:]
    w = ca.SX.sym("w")
    dae = {"x": ca.vertcat(dae["x"], w),
           "ode": ca.vertcat(dae["ode"], ca.bilin(ca.DM(P.B), dq, dq))}
    times = np.linspace(0, 0.2, 201)  # time constant of dq ~ H22/B22 ~ 7 ms
    s0 = np.array([0.2, 1.2, 2.0, -3.0, 0.0])
    traj = np.asarray(make_integrator("damped", dae, times)(x0=s0)["xf"])
    e = np.asarray(energy.map(traj.shape[1])(traj[:4])).ravel()
    e0 = float(energy(s0[:4]))
    assert np.all(np.diff(e) < 0) and e[-1] < 0.01 * e0
    np.testing.assert_allclose(e + traj[4], e0, rtol=1e-7)


# --- equations of motion (4.11) and the curl field --------------------------------------

def test_accel_satisfies_4_11():
    K, B = np.asarray(P.K), np.asarray(P.B)
    rng = np.random.default_rng(1)
    for q, dq in zip(*random_states(10)):
        q_eq, force = q + rng.normal(0, 0.3, 2), rng.normal(0, 5, 2)
        qdd = ARM.accel(q, dq, q_eq, force)
        lhs = ARM.inertia(q) @ qdd + ARM.coriolis(q, dq) @ dq + B @ dq + K @ q
        rhs = K @ q_eq + ARM.jacobian(q).T @ force
        np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12)


def test_curl_field_does_no_work_and_turns_counter_clockwise():
    xdot = ca.DM([0.3, -0.7])
    for b_c in (40.0, 20.0, -40.0):
        F = np.asarray(arm_mod.curl_force(xdot, b_c)).ravel()
        v = np.asarray(xdot).ravel()
        assert F @ v == pytest.approx(0, abs=1e-14)
        assert np.linalg.norm(F) == pytest.approx(abs(b_c) * np.linalg.norm(v), rel=1e-14)
        cross = v[0] * F[1] - v[1] * F[0]   # z of v x F: > 0 means F is CCW of v
        assert np.sign(cross) == np.sign(b_c)
    # moving straight up (+y), a positive (CCW) field pushes the hand left (-x)
    F = np.asarray(arm_mod.curl_force(ca.DM([0, 1]), 40.0)).ravel()
    np.testing.assert_allclose(F, [-40, 0], atol=1e-14)


def test_curl_force_takes_a_symbolic_strength():
    # one compiled function serves every field strength: b_c may be a CasADi symbol
    xdot, b_c = ca.SX.sym("xdot", 2), ca.SX.sym("b_c")
    f = ca.Function("curl", [xdot, b_c], [arm_mod.curl_force(xdot, b_c)])
    for b in (40.0, -20.0):
        np.testing.assert_allclose(np.asarray(f([0.3, -0.7], b)).ravel(),
                                   b * np.array([0.7, 0.3]), rtol=1e-15)


def test_curl_field_joint_power_is_zero_along_any_state():
    for q, dq in zip(*random_states(10)):
        J = ARM.jacobian(q)
        F = np.asarray(arm_mod.curl_force(ca.DM(J @ dq), 40.0)).ravel()
        assert dq @ (J.T @ F) == pytest.approx(0, abs=1e-12)


# --- kinematics (4.1)-(4.3) and inverse kinematics -------------------------------------

def test_fk_of_ik_is_identity_over_d_ik():
    pts = reachable_grid()
    assert len(pts) > 300
    q = ARM.ik(pts)
    assert np.all(q[:, 1] > 0), "elbow must be flexed, theta2 > 0"
    np.testing.assert_allclose(ARM.fk(q), pts, atol=1e-12)


def test_ik_of_fk_is_identity_over_d_fk():
    th1, th2 = np.meshgrid(np.linspace(-1, 2, 11), np.linspace(0.05, 3, 11))
    q = np.column_stack([th1.ravel(), th2.ravel()])
    back = ARM.ik(ARM.fk(q))
    np.testing.assert_allclose(back[:, 1], q[:, 1], atol=1e-7)  # acos near 0 loses digits
    d1 = np.angle(np.exp(1j * (back[:, 0] - q[:, 0])))          # theta1 modulo 2 pi
    np.testing.assert_allclose(d1, 0, atol=1e-7)


def test_fk_closed_form_points():
    np.testing.assert_allclose(ARM.fk([0, 0]), [P.l1 + P.l2, 0], atol=1e-15)
    np.testing.assert_allclose(ARM.fk([np.pi / 2, np.pi / 2]), [-P.l2, P.l1], atol=1e-15)


def test_batch_and_single_point_agree():
    q, _ = random_states(5)
    batch = ARM.fk(q)
    assert batch.shape == (5, 2)
    for qi, xi in zip(q, batch):
        np.testing.assert_array_equal(ARM.fk(qi), xi)
    assert ARM.fk(q[0]).shape == (2,)


def test_empty_batch_gives_an_empty_batch():
    for method in (ARM.fk, ARM.ik):
        out = method(np.zeros((0, 2)))
        assert out.shape == (0, 2) and out.dtype == float
    ARM.check_reach(np.zeros((0, 2)))   # nothing to reject


def test_jacobian_is_dfk_dq_by_ad():
    q = ca.SX.sym("q", 2)
    diff = ca.Function("d", [q], [ca.jacobian(arm_mod.fk(q, P), q) - arm_mod.jacobian(q, P)])
    for qi in random_states(10)[0]:
        np.testing.assert_allclose(np.asarray(diff(qi)), 0, atol=1e-14)


def test_jacobian_dot_is_time_derivative_of_jacobian():
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    Jdot = ca.reshape(ca.jtimes(ca.vec(arm_mod.jacobian(q, P)), q, dq), 2, 2)
    diff = ca.Function("d", [q, dq], [Jdot - arm_mod.jacobian_dot(q, dq, P)])
    for qi, dqi in zip(*random_states(10)):
        np.testing.assert_allclose(np.asarray(diff(qi, dqi)), 0, atol=1e-14)


def test_hand_accel_is_second_derivative_of_fk():
    q, dq, qdd = ca.SX.sym("q", 2), ca.SX.sym("dq", 2), ca.SX.sym("qdd", 2)
    s, ds = ca.vertcat(q, dq), ca.vertcat(dq, qdd)
    xdd = ca.jtimes(ca.jtimes(arm_mod.fk(q, P), q, dq), s, ds)
    diff = ca.Function("d", [q, dq, qdd], [xdd - arm_mod.hand_accel(q, dq, qdd, P)])
    rng = np.random.default_rng(2)
    for qi, dqi in zip(*random_states(10)):
        np.testing.assert_allclose(np.asarray(diff(qi, dqi, rng.normal(size=2))), 0,
                                   atol=1e-13)


@pytest.mark.parametrize("name", sorted(ARM.functions))
def test_derivatives_of_every_arm_function(name):
    f = ARM.functions[name]
    rng = np.random.default_rng(7)
    q, dq = random_states(1, seed=11)
    pool = {"q": q[0], "dq": dq[0], "x": np.array([0.08, 0.41]),
            "q_eq": q[0] + rng.normal(0, 0.2, 2), "force": rng.normal(0, 5, 2),
            "qdd": rng.normal(0, 2, 2)}
    check_derivatives(f, [pool[n] for n in f.name_in()], rtol=1e-6, atol=1e-7)


# --- bad input -------------------------------------------------------------------------

@pytest.mark.parametrize("x", [[0.0, 0.7], [0.5, 0.5], [0.0, 0.0]])
def test_ik_out_of_reach_names_value_and_limit(x):
    inner, outer = P.reach
    with pytest.raises(ValueError, match="out of reach") as exc:
        ARM.ik(x)
    msg = str(exc.value)
    assert str(list(map(float, x))) in msg and f"{outer:.6g}" in msg and f"{inner:.6g}" in msg


def test_ik_batch_reports_the_bad_point():
    with pytest.raises(ValueError, match=r"\[0\.0, 0\.65\]"):
        ARM.ik([[0.0, 0.35], [0.0, 0.65]])


@pytest.mark.parametrize("call", [
    lambda: ARM.fk([np.nan, 0.5]),
    lambda: ARM.ik([0.1, np.inf]),
    lambda: ARM.inertia([0.1, np.nan]),
    lambda: ARM.coriolis([0.1, 1.0], [np.nan, 0.0]),
    lambda: ARM.jacobian_dot([0.1, 1.0], [0.0, np.nan]),
    lambda: ARM.accel([0.1, 1.0], [0, 0], [0.1, 1.0], [np.nan, 0]),
])
def test_nan_input_rejected(call):
    with pytest.raises(ValueError, match=r"must be finite, got .*(nan|inf)"):
        call()


@pytest.mark.parametrize("bad", [[0.1, 0.2, 0.3], [[0.1], [0.2]]])
def test_wrong_shape_rejected(bad):
    with pytest.raises(ValueError, match=r"shape \(2,\) or \(N, 2\)"):
        ARM.fk(bad)


def test_matrix_methods_reject_a_batch():
    q, dq = random_states(3)
    with pytest.raises(ValueError, match="one point"):
        ARM.inertia(q)
    with pytest.raises(ValueError, match="one point"):
        ARM.accel(q, dq, q)
