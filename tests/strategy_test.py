"""Strategy instances: constants, names, the simplex, and a user subclass through the
controller and the checkpoint fingerprint."""
import casadi as ca
import numpy as np
import pytest

from symmotor.control.contextual import Contextual

from symmotor.control import gating
from symmotor.control.controller import Controller
from symmotor.control.gating import GatingParams, Softmax, Strategy, soft_max
from symmotor.control.protocol import Block
from symmotor.control.training import checkpoint_fingerprint
from symmotor.model.params import MoveParams, TargetParams
from symmotor.recipes import random_modules

MOVE = MoveParams(duration=0.2, sim_time=0.2)


class Tempered(Softmax):
    """A user strategy: the soft-max of (5.4) at a temperature of its own."""

    name = "tempered"

    def __init__(self, params=None, temperature=1.0, **constants):
        super().__init__(params, **constants)
        self.temperature = float(temperature)

    def rates(self, lam, sig2, sq_err, z, cue):
        p = self.params
        dlam = (-lam + soft_max(-sq_err / (self.temperature * sig2))) / p.tau_lambda
        dsig2 = lam / p.tau_sigma * (-sig2 + p.variance_alpha * sq_err)
        return dlam, dsig2, z


CLASSES = [gating.STRATEGIES[k] for k in sorted(gating.STRATEGIES)] + [Tempered]
IDS = [c.name for c in CLASSES]


@pytest.fixture
def registered(monkeypatch):
    """Tempered registered for the test only."""
    monkeypatch.setitem(gating.STRATEGIES, Tempered.name, Tempered)
    monkeypatch.delitem(gating.STRATEGIES, Tempered.name)
    gating.register_strategy(Tempered)
    return gating.STRATEGIES


def test_the_registry_holds_the_provided_strategies():
    assert set(gating.STRATEGIES) >= {"softmax", "fixed", "bayes", "consolidating", "cued"}
    for name, cls in gating.STRATEGIES.items():
        assert issubclass(cls, Strategy) and cls.name == name
    assert "tempered" not in gating.STRATEGIES
    with pytest.raises(TypeError, match="Strategy subclass"):
        gating.register_strategy(int)


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_instance_carries_its_constants(cls):
    s = cls(usage_scale=200)
    assert s.params.usage_scale == 200 and s.params.tau_lambda == 2.0
    assert cls().params == GatingParams(**cls.defaults)  # the class's own constants
    assert cls(GatingParams()).params == GatingParams()  # explicit params win
    assert cls(GatingParams(kappa=3.0)).params.kappa == 3.0
    assert cls(GatingParams(kappa=3.0), kappa=4.0).params.kappa == 4.0
    t = s.with_params(tau_lambda=1.0)
    assert type(t) is cls and t.params.tau_lambda == 1.0 and t.params.usage_scale == 200
    assert s.params.tau_lambda == 2.0  # the original unchanged
    assert s == cls(usage_scale=200) and s != t and hash(s) == hash(cls(usage_scale=200))
    with pytest.raises(ValueError, match="kappa must be > 0"):
        cls(kappa=0.0)
    with pytest.raises(TypeError, match="params must be a GatingParams"):
        cls({"kappa": 1.0})


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_unknown_keyword_raises_naming_it(cls):
    with pytest.raises(TypeError, match=rf"{cls.__name__}\(\) got unexpected keyword\(s\) "
                                        r"\['bogus'\]"):
        cls(bogus=1.0)
    with pytest.raises(TypeError):
        cls().with_params(bogus=1.0)


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_repr_shows_every_constant(cls):
    r = repr(cls(usage_scale=200.0))
    assert r.startswith(f"{cls.__name__}(") and "usage_scale=200.0" in r
    assert "tau_sigma=100.0" in r
    if cls is Tempered:
        assert "temperature=3.0" in repr(Tempered(temperature=3.0))
        assert Tempered(temperature=3.0).constants()["temperature"] == 3.0
        assert Tempered(temperature=3.0) != Tempered(temperature=4.0)
        assert Tempered(temperature=3.0).with_params(kappa=1.0).temperature == 3.0


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_get_by_name_class_and_instance(cls, registered):
    by_name = gating.get_strategy(cls.name)
    assert type(by_name) is cls and by_name.params == GatingParams(**cls.defaults)
    assert gating.get_strategy(cls.name, GatingParams(kappa=5.0)).params.kappa == 5.0
    by_cls = gating.get_strategy(cls, GatingParams(tau_sigma=7.0))
    assert type(by_cls) is cls and by_cls.params.tau_sigma == 7.0
    inst = cls(usage_scale=300.0)
    assert gating.get_strategy(inst) is inst
    with pytest.raises(ValueError, match="carries its own"):
        gating.get_strategy(inst, GatingParams())
    with pytest.raises(ValueError, match=r"unknown gating strategy 'nope'.*'tempered'"):
        gating.get_strategy("nope")


def _step_function(s, n):
    lam, sig2, err = ca.SX.sym("lam", n), ca.SX.sym("sig2", n), ca.SX.sym("err", n)
    z, cue = ca.SX.sym("z", s.n_state(n)), ca.SX.sym("cue")
    return ca.Function("step", [lam, sig2, err, z, cue],
                       list(s.step(lam, sig2, err, z, cue, 0.005)))


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_lambda_stays_on_the_simplex_over_many_steps(cls):
    n, rng = 3, np.random.default_rng(11)
    s = cls(tau_lambda=0.2, kappa=20.0) if cls is not Tempered else \
        Tempered(temperature=0.5, tau_lambda=0.2)
    f = _step_function(s, n)
    lam0 = np.array([0.7, 0.2, 0.1])
    lam, sig2, z = lam0.copy(), np.array([0.3, 1.0, 3.0]), s.initial_state(n)
    moved = 0.0
    for k in range(1500):
        err = 10.0 ** rng.uniform(-4, 3, n)   # squared errors over seven decades
        cue = float(rng.integers(0, 2))
        out = f(lam, sig2, err, z, cue)
        lam, sig2, z = (np.asarray(o, float).ravel() for o in out)
        assert np.all(lam >= 0), (k, lam)
        assert abs(lam.sum() - 1.0) < 1e-9, (k, lam)
        assert np.all(sig2 > 0) and np.all(np.isfinite(z)), k
        moved = max(moved, np.abs(lam - lam0).max())
    if cls is gating.Fixed:
        np.testing.assert_array_equal(lam, lam0)
    else:
        assert moved > 0.05  # the responsibilities really moved


def _controller(strategy):
    # modules that predict differently, so the gating has work to do
    mods = random_modules(2, seed=2, fd_scale=0.5, id_scale=0.0)
    return Controller(mods, strategy=strategy, move=MOVE, lam=[0.6, 0.4], sig2=[0.3, 0.3])


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_controller_accepts_the_instance_and_fingerprints_its_constants(cls):
    s = Tempered(temperature=2.0) if cls is Tempered else cls(usage_scale=150.0)
    c = _controller(s)
    assert c.strategy is s and c.z.shape == (s.n_state(2),)
    r = c.run_move((0.0, 0.35), (0.0, 0.55), field={"b_c": 40.0}, jit=False)
    np.testing.assert_allclose(r["lam"].sum(axis=1), 1.0, atol=1e-9)
    assert np.all(np.isfinite(c.state.W[0]))
    block = Block("b", reaches=3, targets=TargetParams(n=3))
    other = (Tempered(temperature=3.0) if cls is Tempered
             else s.with_params(usage_scale=151.0))
    fp = checkpoint_fingerprint(_controller(s), block)
    assert checkpoint_fingerprint(_controller(s), block) == fp  # same set-up, same file
    assert checkpoint_fingerprint(_controller(other), block) != fp


def test_the_user_constant_acts_in_the_controller():
    a, b = _controller(Tempered(temperature=1.0)), _controller(Tempered(temperature=0.1))
    assert a.step_function().serialize() != b.step_function().serialize()
    ra = a.run_move((0.0, 0.35), (0.0, 0.55), field={"b_c": 40.0}, jit=False)
    rb = b.run_move((0.0, 0.35), (0.0, 0.55), field={"b_c": 40.0}, jit=False)
    assert np.abs(ra["lam"] - rb["lam"]).max() > 1e-3
    # temperature 1 is the thesis's soft-max exactly
    c = _controller(Softmax())
    rc = c.run_move((0.0, 0.35), (0.0, 0.55), field={"b_c": 40.0}, jit=False)
    np.testing.assert_allclose(ra["lam"], rc["lam"], rtol=0, atol=1e-12)


def test_a_strategy_without_rates_says_so():
    class Lazy(Strategy):
        name = "lazy"

    with pytest.raises(NotImplementedError, match="Lazy must implement rates"):
        Lazy().rates(ca.DM([1.0]), ca.DM([1.0]), ca.DM([0.0]), ca.DM.zeros(0), 0.0)


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_initial_state_credits_recorded_use_only_where_the_state_is_use(cls):
    # The strategies whose state is each module's competent use (the fixed record and
    # consolidation with its variants) start from the use recorded before; the others
    # keep their own start.
    s = cls()
    z = s.initial_state(3, use=[450.0, 2.5])
    assert z.shape == (s.n_state(3),)
    if issubclass(cls, (gating.Fixed, gating.Consolidating, Contextual)):
        # the use first (contextual inference keeps the recent experience after it)
        np.testing.assert_array_equal(z[:3], [450.0, 2.5, 0.0])
    else:
        np.testing.assert_array_equal(z, s.initial_state(3))
    np.testing.assert_array_equal(s.initial_state(3), np.zeros(s.n_state(3)))


@pytest.mark.parametrize("use,pattern", [
    ([1.0, 2.0, 3.0], r"use has 3 values for 2 modules; at most 2"),
    ([-1.0], r"use must be finite and >= 0, got \[-1\.0\]"),
    ([np.nan], r"use must be finite and >= 0, got \[nan\]")])
def test_initial_state_rejects_bad_use(use, pattern):
    with pytest.raises(ValueError, match=pattern):
        gating.Consolidating().initial_state(2, use=use)
