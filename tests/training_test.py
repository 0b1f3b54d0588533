"""Training on blocks: checkpoints resume bit for bit; validation and state save/load."""
import numpy as np
import pytest

from symmotor.control.controller import Controller
from symmotor.control.gating import Softmax
from symmotor.control.protocol import Block
from symmotor.control.state import ControllerState
from symmotor.control.training import train, validate
from symmotor.model.params import MoveParams, TargetParams
from symmotor.recipes import empty_module

MOVE = MoveParams(duration=0.3, sim_time=0.3)


def make():
    return Controller([empty_module(2, 2, "a"), empty_module(2, 2, "b")], move=MOVE,
                      lam=[0.9, 0.1], sig2=[0.3, 10.0])


@pytest.mark.slow
def test_interrupted_task_resumes_bit_for_bit(tmp_path):
    block = Block("t", reaches=32, field={"b_c": 40.0}, seed=3, record_every=2)
    ref = make()
    h_ref = train(ref, block)
    part = make()
    h_part = train(part, block, checkpoint=tmp_path, stop_after_sets=1)  # interrupted
    assert h_part["sets_done"] == 1 and not h_part["complete"]
    resumed = make()                                                    # a fresh process
    h = train(resumed, block, checkpoint=tmp_path)
    for a, b in zip(ref.modules, resumed.modules):
        np.testing.assert_array_equal(a.id.W, b.id.W)
        np.testing.assert_array_equal(a.fd.W, b.fd.W)
    np.testing.assert_array_equal(ref.lam, resumed.lam)
    np.testing.assert_array_equal(ref.sig2, resumed.sig2)
    assert h["recorded"] == h_ref["recorded"]
    assert h["sets_done"] == block.n_sets == 4 and h["complete"]
    assert not np.array_equal(ref.modules[0].id.W, make().modules[0].id.W)  # it learned


def _stats(ctrl):
    return [getattr(m, k).stats.to_dict() for m in ctrl.modules for k in ("fd", "id")]


def test_domain_statistics_are_the_same_fresh_resumed_and_loaded(tmp_path):
    # the curl field pushes the hand out of D_id: some inputs fall outside the domains
    block = Block("t", reaches=24, field={"b_c": 40.0}, seed=3, record_every=1,
                  targets=TargetParams(n=8, radius=0.2))
    fresh = make()
    fresh.modules[0].fd.predict(np.full((3, 6), 1e3))   # counted before: not this run's
    train(fresh, block)
    expected = _stats(fresh)
    assert expected[0]["evaluated"] == 24 * MOVE.n_steps
    assert any(s["outside"] > 0 for s in expected)
    train(make(), block, checkpoint=tmp_path, stop_after_sets=1)
    resumed = make()                                    # a fresh process resumes
    train(resumed, block, checkpoint=tmp_path)
    assert _stats(resumed) == expected
    loaded = make()                                     # the finished block is loaded
    h = train(loaded, block, checkpoint=tmp_path)
    assert h["complete"] and _stats(loaded) == expected
    validate(loaded, field={"b_c": 40.0})               # validation does not count
    validate(loaded, field={"b_c": 40.0}, only=1)
    assert _stats(loaded) == expected


def test_divergence_names_the_gating_constant_that_set_it():
    c = Controller([empty_module(2, 2), empty_module(2, 2)], move=MOVE, lam=[0.5, 0.5],
                   sig2=[1.0, 10.0], strategy=Softmax(tau_sigma=1e-6))
    before = c.state
    with pytest.raises(FloatingPointError, match=r"sigma\^2 (reached|became).* at step "
                                                 r"\d+ .*tau_sigma=1e-06") as exc:
        c.run_move((0.0, 0.35), (0.0, 0.55), field={"b_c": 40.0}, jit=False)
    cause = str(exc.value).split("; it is set by")[1]
    assert "alpha_id" not in cause and "alpha_fd" not in cause
    assert c.state == before                            # nothing of the move was kept


def test_divergence_names_the_step_size_that_set_it():
    from symmotor.control.controller import ControllerParams
    c = Controller([empty_module(2, 2)], move=MOVE, strategy="fixed", lam=[1.0],
                   params=ControllerParams(alpha_fd=1e6))
    with pytest.raises(FloatingPointError, match=r"(xdd_hat|V0) .*alpha_fd=1000000.0"):
        c.run_move((0.0, 0.35), (0.0, 0.55), field={"b_c": 40.0}, jit=False)
    c = Controller([empty_module(2, 2)], move=MOVE, strategy="fixed", lam=[1.0])
    with pytest.raises(FloatingPointError, match=r"arm state .*field values b_c=1e\+06"):
        c.run_move((0.0, 0.35), (0.0, 0.55), field={"b_c": 1e6}, jit=False)


def test_save_load_round_trip_and_shape_check(tmp_path):
    c = make()
    train(c, Block("t", reaches=8))
    c.state.save(tmp_path / "c.npz", note="trained")
    d = make()
    assert not np.array_equal(c.modules[1].fd.W, d.modules[1].fd.W)
    state, meta = ControllerState.load(tmp_path / "c.npz")
    d.state = state
    assert meta["note"] == "trained" and d.state == c.state
    np.testing.assert_array_equal(c.modules[1].fd.W, d.modules[1].fd.W)
    wrong = Controller([empty_module(3, 2)], move=MOVE, lam=[1.0], sig2=[1.0])
    with pytest.raises(ValueError, match="modules"):
        wrong.state = state


def test_validation_with_one_module_alone_does_not_change_state():
    c = make()
    before = c.state
    v = validate(c, field={"b_c": 40.0}, targets=[(0.0, 0.55)], only=1)
    assert c.state == before
    np.testing.assert_array_equal(c.lam, [0.9, 0.1])
    assert v["lambda_mean"] == pytest.approx([0.0, 1.0])
    assert v["rms_mm"]["total"] > 0
    with pytest.raises(ValueError, match="only"):
        validate(c, only=2)


def test_validate_takes_a_block_or_keywords_not_both():
    c = make()
    b = Block("probe", reaches=1, field={"b_c": 40.0}, targets=[(0.0, 0.55)])
    v = validate(c, b)
    w = validate(c, field={"b_c": 40.0}, targets=[(0.0, 0.55)])
    assert v["rms_mm"] == w["rms_mm"]
    assert validate(c, field={"b_c": 0.0}, targets=[(0.0, 0.55)])["rms_mm"] != v["rms_mm"]
    with pytest.raises(ValueError, match="not both"):
        validate(c, b, field={"b_c": 0.0})


def test_checkpoint_from_other_settings_is_not_resumed(tmp_path):
    block = Block("t", reaches=16, seed=3)
    train(make(), block, checkpoint=tmp_path)
    other = make()
    other.state = other.state.copy(lam=[0.5, 0.5])   # a different starting state
    h = train(other, block, checkpoint=tmp_path, stop_after_sets=1)
    assert h["sets_done"] == 1                       # trained afresh, not loaded as finished
    assert len(list(tmp_path.glob("t-*.npz"))) == 2  # each setting has its own file


def test_checkpoint_must_be_a_folder(tmp_path):
    with pytest.raises(ValueError, match="folder"):
        train(make(), Block("t", reaches=8), checkpoint=tmp_path / "t.npz")


def test_one_block_needed_at_once_is_trained_once(tmp_path):
    """Two trainings of the same block into one checkpoint folder at once (as two
    sections side by side, or two sweep jobs): one trains, the other waits for the lock
    and loads, and both end in the same state as a training alone."""
    import threading
    block = Block("t", reaches=16, field={"b_c": 40.0}, seed=3, record_every=2)
    alone = make()
    train(alone, block)
    sets = []
    ctrls = [make(), make()]

    def run(c):
        train(c, block, checkpoint=tmp_path, on_set=lambda *a: sets.append(a[2]))
    threads = [threading.Thread(target=run, args=(c,)) for c in ctrls]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(sets) == list(range(block.n_sets))  # every set ran once, not twice
    for c in ctrls:
        for a, b in zip(alone.modules, c.modules):
            np.testing.assert_array_equal(a.fd.W, b.fd.W)
            np.testing.assert_array_equal(a.id.W, b.id.W)
        np.testing.assert_array_equal(alone.lam, c.lam)
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".npz"] == [
        next(tmp_path.glob("t-*.npz")).name]
