"""The inverse nets' velocity input (``ControllerParams.id_velocity``): the option's checks,
the desired velocity reaching the command at every RK4 stage (against a hand-built RK4 of
``arm_rhs``), no dependence of the command on the measured velocity (AD and finite
differences), the analyses that build the loop (reach stability, the coupled system at
rest) honouring it, the kernels agreeing on it, and the fingerprints and options that
carry it. The default's numbers are those of the rest of the suite."""
import casadi as ca
import numpy as np
import pytest

from symmotor.analysis.reach import reach_stability
from symmotor.control.controller import DIAG, ID_VELOCITY, Controller, ControllerParams
from symmotor.control.protocol import Block
from symmotor.control.training import _ParamsKey, checkpoint_fingerprint
from symmotor.model.arm import Arm
from symmotor.model.params import MoveParams, TargetParams
from symmotor.model.simulate import rk4
from symmotor.model.trajectory import min_jerk
from symmotor.recipes import empty_module, random_modules

START, GOAL = np.array([0.0, 0.35]), np.array([0.1, 0.45])
FIELD = {"b_c": 40.0}
MOVE = MoveParams(duration=0.2, sim_time=0.2)


def make(id_velocity="measured", substeps=1, seed=3, id_scale=0.3, move=MOVE):
    """One module with seeded non-zero inverse weights (so the command depends on the
    nets' inputs), fixed lambda."""
    mods = random_modules(1, 2, 3, seed=seed, id_scale=id_scale)
    return Controller(mods, strategy="fixed", lam=[1.0], move=move,
                      params=ControllerParams(id_velocity=id_velocity, substeps=substeps))


def step_inputs(c, t=0.07):
    """A moving arm off the desired path at time ``t`` of the reach (the inputs of the step
    Function), learning off."""
    arm = Arm(c.arm_params)
    pos, vel, _ = min_jerk([t], START, GOAL, c.move.duration)
    q = arm.ik(pos[0] + [0.004, -0.003])
    s = np.r_[q, np.linalg.solve(arm.jacobian(q), vel[0] + [0.05, -0.08])]
    Ws = [m.id.W for m in c.modules]
    Vs = [m.fd.W for m in c.modules]
    hyper = c.hyper(FIELD, learn=False)
    return [s, *Ws, *Vs, c.lam, c.sig2, c.z, t, np.r_[START, GOAL], np.zeros((0, 0)), hyper]


# -- the option -------------------------------------------------------------------------

def test_the_option_validates_its_value():
    assert ControllerParams().id_velocity == "measured" == ID_VELOCITY[0]
    assert ControllerParams(id_velocity="desired").id_velocity == "desired"
    for bad in ("planned", "Desired", None, 1):
        with pytest.raises(ValueError) as info:
            ControllerParams(id_velocity=bad)
        assert repr(bad) in str(info.value) and "'measured', 'desired'" in str(info.value)


def test_desired_needs_the_desired_velocity():
    c = make("desired")
    q, dq, xd = ca.DM([0.2, 1.4]), ca.DM([0.1, 0.0]), ca.DM([0.0, 0.4])
    W = [ca.DM(m.id.W) for m in c.modules]
    with pytest.raises(ValueError, match="pass xd_dot"):
        c.command(q, dq, xd, W, ca.DM(c.lam), None)
    # measured ignores it: the same command with or without
    m = make("measured")
    a = m.command(q, dq, xd, W, ca.DM(m.lam), None)[0]
    b = m.command(q, dq, xd, W, ca.DM(m.lam), None, ca.DM([5.0, 5.0]))[0]
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# -- the inverse nets see the desired velocity ----------------------------------------------

@pytest.mark.parametrize("id_velocity", ID_VELOCITY)
def test_the_command_depends_on_the_measured_velocity_only_when_measured(id_velocity):
    """d u / d (measured dq) of the step's command, by AD and by central differences: zero
    with "desired", not with "measured"."""
    c = make(id_velocity)
    step = c.step_function()
    args = step_inputs(c)
    S = ca.MX.sym("s", 4)
    u = step(S, *args[1:])[-1][DIAG["u"]]
    jac = ca.Function("du_ds", [S], [ca.jacobian(u, S)])(args[0])
    du_ddq = np.asarray(jac)[:, 2:]
    h, fd = 1e-6, []
    for k in (2, 3):
        e = np.zeros(4)
        e[k] = h
        up = np.asarray(step(args[0] + e, *args[1:])[-1])[DIAG["u"]]
        dn = np.asarray(step(args[0] - e, *args[1:])[-1])[DIAG["u"]]
        fd.append(((up - dn) / (2 * h)).ravel())
    fd = np.column_stack(fd)
    np.testing.assert_allclose(fd, du_ddq, atol=1e-7)
    if id_velocity == "desired":
        assert np.abs(du_ddq).max() == 0.0 and np.abs(fd).max() == 0.0
    else:
        assert np.abs(du_ddq).max() > 1e-3


@pytest.mark.parametrize("substeps", [1, 2])
def test_every_rk4_stage_sees_the_desired_velocity_of_its_own_time(substeps):
    """The step's next arm state against an RK4 built here from ``arm_rhs`` with the
    minimum-jerk velocity at each stage's time (learning off: the weights do not move),
    and not equal to the RK4 that holds the step's initial desired velocity."""
    c = make("desired", substeps=substeps)
    args = step_inputs(c)
    s, t = args[0], args[-4]
    out = np.asarray(c.step_function()(*args)[0]).ravel()
    W = [ca.DM(m.id.W) for m in c.modules]
    pf, tg = c.plant.values(**FIELD), ca.DM(np.r_[START, GOAL])

    def desired(tt):
        pos, vel, _ = min_jerk([tt], START, GOAL, c.move.duration)
        return ca.DM(pos[0]), ca.DM(vel[0])

    def rhs(ss, tt, hold=None):
        xd, v = desired(tt)
        return c.arm_rhs(ca.DM(ss), xd, W, ca.DM(c.lam), None, pf, tg,
                         desired(hold)[1] if hold is not None else v)[0]

    h = c.move.dt / substeps
    want = np.asarray(rk4(rhs, ca.DM(s), t, h, substeps)).ravel()
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-14)
    held = np.asarray(rk4(lambda ss, tt: rhs(ss, tt, hold=t), ca.DM(s), t, h,
                          substeps)).ravel()
    assert np.abs(held - out).max() > 1e-12


def test_domain_statistics_count_the_velocity_the_inverse_nets_saw():
    """With "desired" the inverse net's recorded inputs are (x, desired velocity, x_d):
    the first examples outside its domain carry the minimum-jerk velocity of their step,
    and the count is that of those inputs (the forward net's, of the measured ones)."""
    c = make("desired", move=MoveParams())
    r = c.run_move(START, GOAL, field=FIELD, learn=False)
    vel = min_jerk(r["t"], START, GOAL, c.move.duration)[1]
    want = np.hstack([r["x"], vel, r["xd"]])
    net = c.modules[0].id
    mask = net.grid.outside(want)
    assert 0 < mask.sum() and net.stats.outside == mask.sum()
    np.testing.assert_array_equal(np.array(net.stats.worst), want[mask][:5])
    measured = np.hstack([r["x"], r["xdot"], r["xd"]])
    assert not np.array_equal(want, measured)
    fd = c.modules[0].fd
    assert fd.stats.outside == fd.grid.outside(np.hstack([r["x"], r["xdot"], r["u"]])).sum()


# -- the analyses that build the loop ----------------------------------------------------

def test_reach_stability_has_no_velocity_path_with_desired():
    """The desired-velocity loop is the measured loop with its velocity input cut (at the
    desired state both inputs are equal), and cutting the velocity changes nothing."""
    times = np.linspace(0.1, 0.9, 5)
    kw = dict(field=FIELD, times=times)
    m = reach_stability(make("measured", move=MoveParams()), START, GOAL, **kw)
    d = reach_stability(make("desired", move=MoveParams()), START, GOAL, **kw)
    assert d.held["velocity"] == d.max_re
    assert d.max_re == pytest.approx(m.held["velocity"], abs=1e-12)
    assert m.held["velocity"] != m.max_re
    assert d.held["inverse_model"] == pytest.approx(m.held["inverse_model"], abs=1e-12)
    assert "velocity" not in d.destabilising


def test_the_coupled_system_takes_the_desired_velocity():
    from symmotor.analysis import atrest
    from symmotor.control.coupled import coupled_function
    Fm, _ = coupled_function(make("measured"))
    Fd, layout = coupled_function(make("desired"))
    assert Fm.n_in() == 6 and Fd.n_in() == 7 and Fd.name_in(6) == "xd_dot"
    # At rest (zero velocity, constant x_d) both forms give the same rates; the arm rows'
    # dependence on the joint velocity differs by the velocity path.
    pm = atrest.at_rest_problem(atrest.continuous_form(make("measured")))
    pd = atrest.at_rest_problem(atrest.continuous_form(make("desired")))
    X = pm.state()
    np.testing.assert_allclose(pd.rate(X), pm.rate(X), rtol=0, atol=1e-12)
    Xs = ca.MX.sym("X", layout.size)
    arm = layout.blocks["arm"]
    jm, jd = (np.asarray(ca.Function("j", [Xs], [ca.jacobian(p.F(Xs, *p.args)[arm],
                                                             Xs)])(X))[:, arm]
              for p in (pm, pd))
    assert np.abs(jm[:, 2:] - jd[:, 2:]).max() > 1e-6
    np.testing.assert_allclose(jd[:, :2], jm[:, :2], rtol=1e-12, atol=1e-12)


def test_the_numpy_reference_refuses_it():
    from symmotor.reproduce.bench.reference import NumpyReference
    with pytest.raises(ValueError, match="id_velocity='desired'"):
        NumpyReference(make("desired"))


# -- kernels -----------------------------------------------------------------------------

def test_the_kernels_agree_on_the_option():
    from symmotor.kernel.build import jit_available
    from tests.reference_controllers import assert_same_runs
    if not jit_available():
        pytest.skip("no C compiler")
    a, b, f = make("desired"), make("desired"), make("desired")
    assert_same_runs(a, b, "kernel")                    # the reference: bit for bit
    assert_same_runs(make("desired"), f, "fast", atol=1e-9)
    m = make("measured")
    m.run_move(START, GOAL, field=FIELD, jit="kernel")
    d = make("desired")
    d.run_move(START, GOAL, field=FIELD, jit="kernel")
    assert np.abs(m.modules[0].id.W - d.modules[0].id.W).max() > 0   # it does matter


# -- identity -----------------------------------------------------------------------------

def test_the_fingerprints_carry_the_option_and_keep_the_default():
    block = Block("demo", reaches=8, targets=TargetParams(n=8))
    fps = {v: checkpoint_fingerprint(Controller([empty_module(2, 2)], strategy="fixed",
                                                lam=[1.0],
                                                params=ControllerParams(id_velocity=v)),
                                     block) for v in ID_VELOCITY}
    assert fps["measured"] != fps["desired"]
    # the default enters as the constants did before the option existed
    assert repr(_ParamsKey(ControllerParams())) == (
        "ControllerParams(alpha_id=0.01, alpha_fd=0.2, tol_id=0.004, ramp_id=0.004, "
        "tol_fd=0.2, ramp_fd=0.0, fd_error='blended', id_rule='feedback', substeps=1)")
    assert "id_velocity='desired'" in repr(_ParamsKey(ControllerParams(id_velocity="desired")))


def test_the_sections_take_the_option_and_the_sweep_job_identity_has_it():
    import symmotor.reproduce.sections.tasks  # noqa: F401  (registers the sections)
    from symmotor.reproduce.report import PlanError, check_plan
    from symmotor.reproduce.sweep import parse_sweep
    assert check_plan(["task1"], {"id_velocity": "desired"}) == ["task1"]
    with pytest.raises(PlanError, match="refuses value 'planned'.*measured, desired"):
        check_plan(["task1"], {"id_velocity": "planned"})
    with pytest.raises(PlanError, match="accepted by none"):
        check_plan(["inverse_dynamics"], {"id_velocity": "desired"})
    plans = [parse_sweep("task1", "0", options={"id_velocity": v} if v else None)
             for v in (None, "desired")]
    fps = [p.jobs("/tmp/never-written")[0]["fingerprint"] for p in plans]
    assert fps[0] != fps[1]
