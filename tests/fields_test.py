"""Force fields and the plant: closed forms, composition, names, AD derivatives, and the
channel clamp under the controller."""
import casadi as ca
import numpy as np
import pytest

from tests.derivcheck import check_derivatives
from symmotor.control.controller import Controller
from symmotor.control.training import perpendicular_error
from symmotor.model.arm import Arm
from symmotor.model.fields import (NO_FIELD, RESERVED, Field, channel_field, curl_field,
                                   viscous_field)
from symmotor.model.params import ArmParams
from symmotor.model.plant import Plant
from symmotor.model.trajectory import targets
from symmotor.recipes import empty_module

START, GOAL = np.array([0.0, 0.35]), np.array([0.14, 0.49])
RNG = np.random.default_rng(20240607)


def force(f, x, xdot, start=START, goal=GOAL, **values):
    """Numeric force of field ``f`` with parameter ``values`` by name."""
    return np.asarray(f.force(x, xdot, f.values(**values), start, goal), float).ravel()


def samples(n=10):
    """Random hand positions in the workspace and velocities up to 1 m/s."""
    return zip(RNG.uniform([-0.2, 0.2], [0.2, 0.5], (n, 2)), RNG.uniform(-1, 1, (n, 2)))


# -- the provided fields against their closed forms --------------------------------------

def test_curl_force_closed_form():
    for (x, xdot), b_c in zip(samples(), RNG.uniform(-50, 50, 10)):
        np.testing.assert_allclose(force(curl_field(), x, xdot, b_c=b_c),
                                   b_c * np.array([-xdot[1], xdot[0]]), rtol=1e-14)


def test_viscous_force_closed_form():
    for (x, xdot), b_v in zip(samples(), RNG.uniform(0, 30, 10)):
        np.testing.assert_allclose(force(viscous_field(), x, xdot, b_v=b_v), -b_v * xdot,
                                   rtol=1e-14)


def _normal(start=START, goal=GOAL):
    d = np.asarray(goal) - np.asarray(start)
    return np.array([-d[1], d[0]]) / np.linalg.norm(d)


def test_channel_is_zero_on_the_path_without_lateral_velocity():
    d = GOAL - START
    ch = dict(k_channel=6000.0, b_channel=150.0)
    for s in (0.0, 0.3, 1.0, 1.4):  # on the line, also beyond the goal
        for speed in (0.0, 0.5, -0.8):  # any velocity along the path
            F = force(channel_field(), START + s * d, speed * d, **ch)
            np.testing.assert_allclose(F, 0.0, atol=1e-12)


@pytest.mark.parametrize("offset", [0.004, -0.01, 0.03])
def test_channel_restores_an_offset_with_minus_k_d_n(offset):
    n, k = _normal(), 6000.0
    x = START + 0.4 * (GOAL - START) + offset * n
    F = force(channel_field(), x, [0.0, 0.0], k_channel=k, b_channel=150.0)
    np.testing.assert_allclose(F, -k * offset * n, rtol=1e-12)
    assert F @ n * offset < 0  # toward the path


def test_channel_damps_lateral_velocity_only():
    n, b = _normal(), 150.0
    x = START + 0.5 * (GOAL - START)
    for xdot in RNG.uniform(-1, 1, (5, 2)):
        F = force(channel_field(), x, xdot, k_channel=6000.0, b_channel=b)
        np.testing.assert_allclose(F, -b * (xdot @ n) * n, rtol=1e-12, atol=1e-13)


def test_channel_follows_the_reach_it_is_given():
    # the same hand state is on the path of one reach and off the path of another
    x, xdot = np.array([0.0, 0.45]), np.zeros(2)
    up = force(channel_field(), x, xdot, START, (0.0, 0.55), k_channel=6000.0)
    right = force(channel_field(), x, xdot, START, (0.2, 0.35), k_channel=6000.0)
    np.testing.assert_allclose(up, 0.0, atol=1e-12)
    np.testing.assert_allclose(right, [0.0, -6000.0 * 0.1], rtol=1e-12)


def test_no_field_and_default_values():
    assert NO_FIELD.names == () and NO_FIELD.values().shape == (0,)
    np.testing.assert_array_equal(force(NO_FIELD, [0.1, 0.4], [0.5, -0.3]), [0.0, 0.0])
    assert channel_field().params == {"k_channel": 0.0, "b_channel": 0.0}
    assert viscous_field(b_v=3.0).values().tolist() == [3.0]
    assert curl_field().values(b_c=40.0).tolist() == [40.0]
    # defaults switch the provided fields off
    for f in (curl_field(), viscous_field(), channel_field()):
        np.testing.assert_array_equal(force(f, [0.05, 0.5], [0.4, -0.2]), [0.0, 0.0])


# -- user fields, sums, names ------------------------------------------------------------

def test_user_field_from_a_lambda():
    spring = Field("spring", lambda x, xdot, p: -p["k"] * (x - p["goal"]), {"k": 10.0})
    x = np.array([0.05, 0.40])
    np.testing.assert_allclose(force(spring, x, [0.0, 0.0]), -10.0 * (x - GOAL), rtol=1e-14)
    np.testing.assert_allclose(force(spring, x, [0.0, 0.0], k=3.0), -3.0 * (x - GOAL),
                               rtol=1e-14)
    assert spring.names == ("k",)


def test_sum_of_fields_adds_forces_and_parameters():
    spring = Field("spring", lambda x, xdot, p: -p["k"] * (x - p["start"]), {"k": 10.0})
    total = curl_field() + viscous_field() + channel_field() + spring
    assert total.names == ("b_c", "b_v", "k_channel", "b_channel", "k")
    assert total.name == "curl + viscous + channel + spring"
    vals = dict(b_c=40.0, b_v=5.0, k_channel=6000.0, b_channel=150.0, k=20.0)
    for x, xdot in samples(5):
        parts = (force(curl_field(), x, xdot, b_c=40.0)
                 + force(viscous_field(), x, xdot, b_v=5.0)
                 + force(channel_field(), x, xdot, k_channel=6000.0, b_channel=150.0)
                 + force(spring, x, xdot, k=20.0))
        np.testing.assert_allclose(force(total, x, xdot, **vals), parts, rtol=1e-12,
                                   atol=1e-12)
    # grouping does not matter
    other = curl_field() + (viscous_field() + (channel_field() + spring))
    assert other.names == total.names
    x, xdot = np.array([0.02, 0.41]), np.array([0.3, 0.6])
    np.testing.assert_allclose(force(other, x, xdot, **vals), force(total, x, xdot, **vals),
                               rtol=1e-14)


def test_sum_with_a_field_returning_a_list():
    lst = Field("lst", lambda x, xdot, p: [p["a"] * xdot[0], 0 * xdot[1]], {"a": 2.0})
    np.testing.assert_allclose(force(lst, [0.0, 0.4], [1.0, 2.0]), [2.0, 0.0])
    total = lst + viscous_field()
    np.testing.assert_allclose(force(total, [0.0, 0.4], [1.0, 2.0], b_v=1.0), [1.0, -2.0])


def test_clashing_parameter_names_raise_naming_them():
    twin = Field("twin", lambda x, xdot, p: p["b_c"] * xdot + p["b_v"] * xdot,
                 {"b_c": 1.0, "b_v": 2.0})
    with pytest.raises(ValueError, match=r"'curl \+ viscous' and 'twin'.*\['b_c', 'b_v'\]"):
        (curl_field() + viscous_field()) + twin
    with pytest.raises(ValueError, match=r"\['b_c'\]"):
        curl_field() + curl_field()


@pytest.mark.parametrize("name", RESERVED)
def test_reserved_names_raise(name):
    assert set(RESERVED) == {"start", "goal"}
    with pytest.raises(ValueError, match=rf"'{name}' is reserved"):
        Field("bad", lambda x, xdot, p: xdot, {name: 1.0})


def test_unknown_parameter_names_in_values_raise_naming_them():
    f = curl_field() + channel_field()
    with pytest.raises(ValueError, match=r"no parameter\(s\) \['bc', 'k'\].*'b_c', "
                                         r"'k_channel', 'b_channel'"):
        f.values(bc=40.0, k=1.0, b_c=40.0)
    with pytest.raises(ValueError, match=r"no parameter\(s\) \['b_c'\]"):
        Plant(field=NO_FIELD).values(b_c=40.0)
    with pytest.raises(ValueError, match=r"b_c must be finite"):
        f.values(b_c=np.nan)


def test_bad_field_definitions_raise():
    with pytest.raises(ValueError, match="non-empty name"):
        Field("", lambda x, xdot, p: xdot)
    with pytest.raises(ValueError, match="callable"):
        Field("f", 3.0)
    with pytest.raises(ValueError, match="identifier"):
        Field("f", lambda x, xdot, p: xdot, {"not a name": 1.0})
    with pytest.raises(ValueError, match=r"f\.k must be finite"):
        Field("f", lambda x, xdot, p: xdot, {"k": np.inf})
    with pytest.raises(ValueError, match="field must be a Field"):
        Plant(field=lambda x, xdot, p: xdot)
    with pytest.raises(ValueError, match="arm must be an ArmParams"):
        Plant(arm="arm")


# -- the plant ---------------------------------------------------------------------------

FULL = Plant(field=curl_field() + viscous_field() + channel_field())
FULL_VALUES = dict(b_c=40.0, b_v=3.0, k_channel=6000.0, b_channel=150.0)


def test_plant_rhs_is_arm_accel_with_the_field_force():
    arm = Arm()
    n = _normal()
    for _ in range(8):
        q = np.r_[RNG.uniform(-0.5, 1.5), RNG.uniform(0.5, 2.5)]
        dq, q_eq = RNG.uniform(-2, 2, 2), q + RNG.normal(0, 0.2, 2)
        s = np.r_[q, dq]
        x, xdot = arm.fk(q), arm.jacobian(q) @ dq
        F = (40.0 * np.array([-xdot[1], xdot[0]]) - 3.0 * xdot
             - (6000.0 * ((x - START) @ n) + 150.0 * (xdot @ n)) * n)
        sdot, x_out, xdot_out = FULL.rhs(ca.DM(s), ca.DM(q_eq), FULL.values(**FULL_VALUES),
                                         START, GOAL)
        np.testing.assert_allclose(np.asarray(x_out).ravel(), x, rtol=1e-13)
        np.testing.assert_allclose(np.asarray(xdot_out).ravel(), xdot, rtol=1e-13, atol=1e-15)
        sdot = np.asarray(sdot).ravel()
        np.testing.assert_array_equal(sdot[:2], dq)
        np.testing.assert_allclose(sdot[2:], arm.accel(q, dq, q_eq, F), rtol=1e-10,
                                   atol=1e-10)
        free = np.asarray(Plant(field=NO_FIELD).rhs(ca.DM(s), ca.DM(q_eq), [], START,
                                                    GOAL)[0]).ravel()
        np.testing.assert_allclose(free[2:], arm.accel(q, dq, q_eq, [0.0, 0.0]), rtol=1e-10,
                                   atol=1e-10)
        assert np.abs(free[2:] - sdot[2:]).max() > 1.0  # the field matters here


def test_plant_rhs_uses_its_own_arm():
    params = ArmParams(m2=2.0)
    heavy, arm = Plant(arm=params), Arm(params)
    q, dq, q_eq = np.array([0.3, 1.5]), np.array([0.5, -0.4]), np.array([0.35, 1.45])
    F = force(curl_field(), arm.fk(q), arm.jacobian(q) @ dq, b_c=40.0)
    b = np.asarray(heavy.rhs(ca.DM(np.r_[q, dq]), ca.DM(q_eq), [40.0], START, GOAL)[0])
    np.testing.assert_allclose(b.ravel()[2:], arm.accel(q, dq, q_eq, F), rtol=1e-10)
    a = np.asarray(Plant().rhs(ca.DM(np.r_[q, dq]), ca.DM(q_eq), [40.0], START, GOAL)[0])
    assert np.abs(a - b).max() > 1e-2


def test_plant_rhs_derivatives():
    s, q_eq = ca.MX.sym("s", 4), ca.MX.sym("q_eq", 2)
    p, start, goal = ca.MX.sym("p", FULL.n_p), ca.MX.sym("start", 2), ca.MX.sym("goal", 2)
    sdot, x, xdot = FULL.rhs(s, q_eq, p, start, goal)
    f = ca.Function("plant_rhs", [s, q_eq, p, start, goal], [sdot, x, xdot])
    # mid-reach, 2 mm off the path, moving: every field contributes a moderate force
    q = Arm().ik(START + 0.4 * (GOAL - START) + 0.002 * _normal())
    point = [np.r_[q, 0.4, -0.6], q + [0.05, -0.1], FULL.values(**FULL_VALUES), START, GOAL]
    check_derivatives(f, point, rtol=1e-6, atol=1e-7)


# -- the channel clamp under the controller ----------------------------------------------

CHANNEL = {"k_channel": 6000.0, "b_channel": 150.0, "b_c": 40.0}


@pytest.fixture(scope="module")
def channel_ctrl():
    plant = Plant(field=curl_field() + channel_field())
    return Controller([empty_module(2, 2)], strategy="fixed", lam=[1.0], plant=plant)


def _lateral_mm(ctrl, goal, field):
    r = ctrl.run_move(START, goal, field=field, learn=False)
    return 1e3 * np.abs(perpendicular_error(r["x"], START, goal)).max(), r


@pytest.mark.slow
def test_channel_trial_keeps_the_hand_within_1_mm_of_the_path(channel_ctrl):
    # A channel trial replaces the field by the clamp (the curl field is off, as in error-
    # clamp trials): every target, an untrained controller, deviation below 1 mm.
    trial = {"k_channel": 6000.0, "b_channel": 150.0, "b_c": 0.0}
    for goal in targets():
        dev, _ = _lateral_mm(channel_ctrl, goal, trial)
        assert dev < 1.0, f"lateral deviation {dev:.3f} mm to {goal.tolist()}"


def test_channel_balances_the_curl_force(channel_ctrl):
    # Quasi-statically the clamp's restoring force k d balances the curl force b_c |xdot|
    # across the path; without the clamp the curl field deviates the hand by centimetres.
    for goal in targets()[[0, 2, 5]]:
        dev, r = _lateral_mm(channel_ctrl, goal, CHANNEL)
        free, _ = _lateral_mm(channel_ctrl, goal, {"b_c": 40.0})
        static = 1e3 * 40.0 * np.linalg.norm(r["xdot"], axis=1).max() / 6000.0
        assert 0.7 * static < dev < 1.05 * static, (dev, static)
        assert free > 10 * dev and free > 20.0
        off, _ = _lateral_mm(channel_ctrl, goal, {"k_channel": 6000.0, "b_channel": 150.0,
                                                  "b_c": 0.0})
        assert off < 0.5
