"""Motor-adaptation paradigms: catch and channel trials, the adaptation index, protocol
builders, the criteria, the two-state fit, and the ``paradigms`` section in quick form."""
import json
import math

import numpy as np
import pytest

from symmotor.analysis import twostate
from symmotor.control import paradigms as pd
from symmotor.control.controller import Controller
from symmotor.control.protocol import Block
from symmotor.control.training import train
from symmotor.model.fields import channel_field
from symmotor.model.params import MoveParams, TargetParams
from symmotor.model.trajectory import targets
from symmotor.recipes import empty_module

START = np.array(TargetParams().center)


@pytest.fixture(scope="module")
def unadapted():
    """An empty-module controller (exact inverse kinematics) on the paradigm plant."""
    return Controller([empty_module(2, 2)], strategy="fixed", lam=[1.0],
                      plant=pd.paradigm_plant())


def _channel_trials(ctrl, **field):
    f = {**pd.channel_values(), **field}
    out = []
    for goal in targets():
        r = ctrl.run_move(START, goal, field=f, learn=False)
        out.append(pd.trial_metrics(r, START, goal, f))
    return out


def test_channel_trial_clamps_the_hand_within_1_mm(unadapted):
    # No field: the controller's own lateral force; the curl field on as well: ~15 N
    # pushed into the wall, what a fully adapted controller pushes in a channel trial.
    for field in ({}, {"b_c": 40.0}, {"b_c": -40.0}):
        dev = [abs(m["max_perp_mm"]) for m in _channel_trials(unadapted, **field)]
        assert max(dev) < 1.0, (field, dev)
    free = unadapted.run_move(START, targets()[0], field={"b_c": 40.0}, learn=False)
    m = pd.trial_metrics(free, START, targets()[0], {"b_c": 40.0})
    assert abs(m["max_perp_mm"]) > 10 and math.isnan(m["adaptation_index"])


def test_adaptation_index_of_an_unadapted_controller_is_about_zero(unadapted):
    ai = np.array([m["adaptation_index"] for m in _channel_trials(unadapted)])
    assert np.all(np.abs(ai) < 0.1) and abs(ai.mean()) < 0.05, ai


def test_adaptation_index_of_an_ideal_compensator_is_one(unadapted):
    # Synthetic: the lateral force equals the ideal force (and scales with it).
    xdot = unadapted.run_move(START, targets()[2], learn=False)["xdot"]
    ideal = pd.ideal_force(xdot, START, targets()[2])
    assert pd.adaptation_index(ideal, ideal) == pytest.approx(1.0, abs=1e-12)
    assert pd.adaptation_index(0.4 * ideal, ideal) == pytest.approx(0.4, abs=1e-12)
    assert pd.adaptation_index(-ideal, ideal) == pytest.approx(-1.0, abs=1e-12)
    # On the plant: the field -b_c pushes the hand with exactly the force that cancels
    # +b_c (the field's own force fed forward), so the wall measures index ~1.
    ai = np.array([m["adaptation_index"] for m in _channel_trials(unadapted, b_c=-40.0)])
    assert abs(ai.mean() - 1.0) < 0.05 and np.all(np.abs(ai - 1.0) < 0.1), ai
    with pytest.raises(ValueError, match="did not move"):
        pd.adaptation_index([1.0, 2.0], [0.0, 0.0])


def test_lateral_force_is_minus_the_wall_force():
    x = np.array([[0.0, 0.35], [0.001, 0.40], [-0.002, 0.45]])
    xdot = np.array([[0.0, 0.1], [0.01, 0.2], [-0.02, 0.1]])
    goal = (0.0, 0.55)
    f = pd.lateral_force(x, xdot, START, goal, 1000.0, 10.0)
    n = pd.path_normal(START, goal)
    ch = channel_field()
    for k in range(3):
        wall = np.asarray(ch.force(x[k], xdot[k], ch.values(k_channel=1000.0, b_channel=10.0),
                                   START, goal)).ravel()
        assert f[k] == pytest.approx(-(wall @ n), abs=1e-12)
        assert np.allclose(wall, (wall @ n) * n)


def test_with_trials_keeps_the_schedule_and_marks_the_trials():
    host = Block("adapt", reaches=24, field={"b_c": 40.0}, seed=3, cue=1.0)
    p = pd.with_trials(host, {0: "catch", 9: "channel", 23: {"b_c": 20.0}})
    pairs = np.concatenate([pd.expand(b) for b in p.blocks])
    np.testing.assert_array_equal(pairs, pd.expand(host))
    kinds = [pd.trial_kind(b) for b in p.blocks]
    assert [b.name for b in p.blocks] == ["adapt.catch0", "adapt.0", "adapt.channel0",
                                          "adapt.1", "adapt.trial0"]
    assert kinds == ["catch", "field", "channel", "field", "field"]
    assert {pd.phase_of(b) for b in p.blocks} == {"adapt"}
    assert p.blocks[0].field == {"b_c": 0.0} and p.blocks[2].field["k_channel"] > 0
    assert p.blocks[2].field["b_c"] == 0.0 and p.blocks[4].field == {"b_c": 20.0}
    assert all(b.cue == 1.0 for b in p.blocks)          # no warning: the cue is kept
    with pytest.raises(ValueError, match="outside"):
        pd.with_trials(host, {24: "catch"})
    with pytest.raises(ValueError, match="kind"):
        pd.with_trials(host, {2: "clamp"})
    pos = pd.spaced_positions(160, 6, 40, seed=1)
    assert len(pos) == 6 and pos == sorted(pos) and pos[0] >= 40 and pos[-1] < 160
    assert min(np.diff(pos)) > 1


def test_protocol_builders():
    sz = pd.QUICK_SIZES
    a = pd.adaptation_protocol(sz, seed=2)
    phases = [pd.phase_of(b) for b in a.blocks]
    assert list(dict.fromkeys(phases)) == ["baseline", "adapt", "washout", "readapt"]
    first = np.concatenate([pd.expand(b) for b in a.blocks if pd.phase_of(b) == "adapt"])
    second = np.concatenate([pd.expand(b) for b in a.blocks if pd.phase_of(b) == "readapt"])
    np.testing.assert_array_equal(first, second)        # the same exposure twice
    assert sum(pd.trial_kind(b) == "catch" for b in a.blocks) == 2 * sz.catches
    i = pd.interference_protocol(sz, seed=2)
    assert [b.field["b_c"] for b in i.blocks] == [0.0, sz.b_c, -sz.b_c, sz.b_c]
    assert [b.cue for b in i.blocks] == [0.0, 1.0, -1.0, 1.0]
    naive = pd.exposure_protocol(-sz.b_c, sz, seed=2)
    np.testing.assert_array_equal(pd.expand(naive.blocks[1]), pd.expand(i.blocks[2]))
    base, rest = pd.recovery_protocol(sz, seed=2)
    assert [b.name for b in rest.blocks] == ["A", "B", "clamp"]
    assert pd.trial_kind(rest.blocks[2]) == "channel" and rest.blocks[2].cue == 0.0
    ev, ctl = pd.evoked_protocols(sz, seed=2)
    assert [b.field["b_c"] for b in ev.blocks] == [sz.b_c, 0.0]
    assert [pd.trial_kind(b) for b in ctl.blocks] == ["channel", "channel"]
    np.testing.assert_array_equal(pd.expand(ev.blocks[0]), pd.expand(ctl.blocks[0]))


def test_run_protocol_records_what_train_records_and_stops_a_phase():
    move = MoveParams(duration=0.3, sim_time=0.3)

    def make():
        return Controller([empty_module(2, 2)], strategy="fixed", lam=[1.0], move=move,
                          plant=pd.paradigm_plant())

    three = TargetParams(n=3, radius=0.1)
    block = Block("adapt", reaches=6, field={"b_c": 40.0}, targets=three, seed=1)
    a, b = make(), make()
    rec = pd.run_protocol(a, block)
    hist = train(b, block)
    assert rec["rms_mm"] == pytest.approx(hist["trials"]["rms_mm"], rel=1e-12)
    assert rec["max_perp_mm"] == pytest.approx(hist["trials"]["max_perp_mm"], rel=1e-12)
    assert a.state == b.state
    c = make()
    before = c.state
    rec = pd.run_protocol(c, pd.with_trials(block, {2: "channel"})
                          + Block("after", reaches=3, targets=three, seed=2),
                          probe=lambda blk, n: "next" if pd.phase_of(blk) == "adapt" else n == 1,
                          stop={"adapt": lambda r: len(r["phase"]) == 4})
    assert rec["phase"] == ["adapt"] * 4 + ["after"] * 3
    assert rec["kind"][2] == "channel" and np.isfinite(rec["adaptation_index"][2])
    pr = np.array(rec["probe_index"])
    assert np.all(np.isfinite(pr[:4])) and np.isnan(pr[[4, 6]]).all() and np.isfinite(pr[5])
    assert c.state != before
    # "all": the mean over the block's targets, from the state after that reach
    e = make()
    rec = pd.run_protocol(e, Block("p", reaches=3, targets=three, seed=1), probe="all")
    pairs = np.stack(Block("p", reaches=3, targets=three).pairs(), axis=1)
    assert rec["probe_index"][-1] == pytest.approx(pd.probe_mean(e, pairs), rel=1e-12)
    json.dumps(rec)
    # a probe leaves the controller as it was
    d = make()
    s0 = d.state
    pd.probe_index(d, START, (0.0, 0.45))
    assert d.state == s0


def _record(phases):
    """A synthetic trial record: (phase, kind, b_c, errors) runs; goals cycle over 8."""
    rec = {k: [] for k in ("phase", "kind", "b_c", "goal", "max_perp_mm", "early_perp_mm",
                           "adaptation_index", "probe_index")}
    goals = [list(g) for g in targets()]
    for phase, kind, b_c, err, ai, probe in phases:
        for k, e in enumerate(err):
            rec["phase"].append(phase)
            rec["kind"].append(kind)
            rec["b_c"].append(b_c)
            rec["goal"].append(goals[k % 8])
            rec["max_perp_mm"].append(float(e))
            rec["early_perp_mm"].append(float(e) / 3)
            rec["adaptation_index"].append(float(ai[k]) if ai is not None else math.nan)
            rec["probe_index"].append(float(probe[k]) if probe is not None else math.nan)
    return rec


def _curve(n, tau, e0=30.0):
    return e0 * np.exp(-np.arange(n) / tau)


def test_criteria_on_synthetic_series():
    fast, slow = _curve(40, 3.0), _curve(40, 10.0)
    rec = _record([("baseline", "field", 0.0, np.zeros(8), None, None),
                   ("adapt", "field", 40.0, slow, None, None),
                   ("adapt", "catch", 0.0, [-25.0, -28.0], None, None),
                   ("washout", "field", 0.0, -_curve(16, 3.0, 27.0), None, None),
                   ("readapt", "field", 40.0, fast, None, None)])
    s = {"trials": rec}
    assert pd.evaluate("adaptation", s) == (pytest.approx(slow[-8:].mean() / slow[:8].mean()),
                                            True)
    eff, shown = pd.evaluate("after_effects", s)
    assert shown and eff == pytest.approx(min(26.5, _curve(16, 3.0, 27.0)[:8].mean())
                                          / slow[:8].mean())
    goals = rec["goal"][8:48]
    n1 = pd.trials_to_criterion(pd.normalised_adaptation(slow, goals, slow, goals))
    n2 = pd.trials_to_criterion(pd.normalised_adaptation(fast, goals, slow, goals))
    assert n1 > n2 > 0 and pd.evaluate("savings", s) == (pytest.approx(n1 / n2), True)
    same = {"trials": _record([("adapt", "field", 40.0, slow, None, None),
                               ("readapt", "field", 40.0, slow, None, None)])}
    assert pd.evaluate("savings", same) == (1.0, False)
    # anterograde: B after A starts at twice the naive error and learns as fast
    naive = _record([("naive", "field", -40.0, -slow, None, None)])
    after = _record([("B", "field", -40.0, -2 * slow, None, None)])
    eff, shown = pd.evaluate("anterograde", {"naive": naive, "interference": after})
    assert shown and eff > 1
    # retrograde: the re-test starts where A started -> nothing kept
    rec = _record([("A", "field", 40.0, slow, None, None),
                   ("B", "field", -40.0, -slow, None, None),
                   ("retest", "field", 40.0, slow[:8], None, None)])
    assert pd.evaluate("retrograde", {"trials": rec}) == (pytest.approx(0.0, abs=1e-12), True)
    rec["early_perp_mm"][-8:] = list(slow[-8:] / 3)               # everything kept
    assert pd.evaluate("retrograde", {"trials": rec}) == (pytest.approx(1.0), False)
    with pytest.raises(ValueError, match="unknown phenomenon"):
        pd.evaluate("habituation", s)


def test_recovery_criteria_on_synthetic_series():
    def rec(clamp_ai):
        return _record([("baseline", "field", 0.0, np.zeros(8), None, np.zeros(8)),
                        ("A", "field", 40.0, np.zeros(16), None, np.full(16, 0.8)),
                        ("B", "field", -40.0, np.zeros(2), None, [0.3, -0.01]),
                        ("clamp", "channel", 0.0, np.zeros(8), clamp_ai, None)])
    up = rec(np.linspace(0.0, 0.3, 8))
    assert pd.evaluate("spontaneous_recovery", {"trials": up}) == \
        (pytest.approx(0.15 / 0.8), True)
    flat = rec(np.zeros(8))
    assert pd.evaluate("spontaneous_recovery", {"trials": flat})[1] is False

    def branch(pair_ai, after_ai):
        return _record([("pair", "channel" if pair_ai is not None else "field", 0.0,
                         np.zeros(2), pair_ai, None),
                        ("after", "channel", 0.0, np.zeros(8), after_ai, None)])
    series = {"trials": up, "evoked": branch(None, np.full(8, 0.5)),
              "control": branch(np.zeros(2), np.full(8, 0.1)),
              "naive_evoked": branch(None, np.full(8, 0.15)),
              "naive_control": branch(np.zeros(2), np.zeros(8))}
    assert pd.evaluate("evoked_recovery", series) == (pytest.approx((0.4 - 0.15) / 0.8), True)
    series["evoked"] = branch(None, np.full(8, 0.25))             # only relearning
    assert pd.evaluate("evoked_recovery", series)[1] is False


def test_two_state_fit_recovers_parameters_with_intervals():
    f = np.r_[np.zeros(10), np.ones(200), -np.ones(15), np.zeros(60)]
    clamp = np.r_[np.zeros(225, bool), np.ones(60, bool)]
    x = twostate.simulate(twostate.PUBLISHED, f, clamp)
    # spontaneous recovery: the output rises from ~0 after B during the clamp
    assert x["x"][225] < 0.1 and x["x"][225:].max() > x["x"][225] + 0.1
    assert np.all(x["e"][clamp] == 0)
    rng = np.random.default_rng(0)
    obs = np.arange(1, len(f) + 1)
    y = x["x"][obs] + rng.normal(0, 0.02, obs.size)
    res = twostate.fit(y, f, clamp, obs)
    for k in twostate.NAMES:
        assert abs(res.params[k] - twostate.PUBLISHED[k]) < max(3 * res.ci95[k], 0.02), k
    assert res.params["A_f"] < res.params["A_s"] and 0.01 < res.rmse < 0.03
    assert twostate.fit_single(y, f, clamp, obs)["rmse"] > res.rmse
    json.dumps(res.to_dict())
    with pytest.raises(ValueError, match="same length"):
        twostate.simulate(twostate.PUBLISHED, f, clamp[:-1])


@pytest.mark.slow
def test_quick_section_contract_and_verdicts(tmp_path):
    from symmotor.reproduce import sections  # noqa: F401  (registers the sections)
    from symmotor.reproduce.report import run_sections
    results, _ = run_sections(["paradigms"], tmp_path, quick=True)
    res = json.loads((tmp_path / "results.json").read_text())["paradigms"]
    assert "error" not in results["paradigms"], results["paradigms"]
    from symmotor.reproduce.sections.paradigms import ORDER, POOL
    strategies = ("fixed", "softmax", "bayes", "consolidating", "pooled", "cued", "contextual")
    assert ORDER == strategies
    for ph in pd.CRITERIA:
        assert set(res[ph]) == set(strategies)
        for name in strategies:
            cell = res[ph][name]
            assert set(cell) == {"series", "effect", "shown"}
            effect, shown = pd.evaluate(ph, cell["series"])   # recomputed from the series
            assert effect == pytest.approx(cell["effect"], rel=1e-12, abs=1e-12)
            assert shown is cell["shown"]
            assert shown == pd.CRITERIA[ph].shown(cell["effect"])
    for name in strategies:
        fit = res["two_state_fit"][name]
        assert {"A_f", "B_f", "A_s", "B_s", "rmse"} <= set(fit)
        assert all(0 <= fit[k] <= 1 for k in twostate.NAMES) and fit["rmse"] >= 0
        for ph in ("spontaneous_recovery", "evoked_recovery"):
            m = res["diagnostics"][name]["mechanism"][ph]
            assert {"lambda_A_start", "lambda_A_end", "weight_change",
                    "carried_by"} <= set(m)
            n = {"fixed": 1, "contextual": 1 + POOL}.get(name, 2)
            assert len(m["weight_change"]["W"]) == len(m["weight_change"]["V"]) == n
            again = pd.mechanism(m["lambda_start"], m["lambda_end"], m["index_start"],
                                 m["index_end"], m["module_index_start"],
                                 m["module_index_end"], m["a_module"])
            assert again["carried_by"] == m["carried_by"]
        env = res["diagnostics"][name]["consistency"]
        assert [env[p]["positive"] for p in pd.CONSISTENCY_PHASES] == \
            [pd.QUICK_SIZES.consistency // 2] * 2
        ser = res["consistency"][name]["series"]
        assert all(len(pd.single_trial_adaptation(ser[p], p)) == pd.QUICK_SIZES.triplets
                   for p in pd.CONSISTENCY_PHASES)
    report = (tmp_path / "report.md").read_text()
    assert report.index("Criteria (fixed before the runs") < report.index("Effect x strategy")
    assert "mechanism of evoked_recovery" in report
    for fig in ("paradigms_adaptation", "paradigms_learning_curves", "paradigms_recovery",
                "paradigms_consistency"):
        assert (tmp_path / "figures" / f"{fig}.png").is_file()


def _environment_signs(protocol, phase):
    """Signs of the environment's own field trials (triplets left out), and the index
    (in those trials) before which each triplet comes, with the triplet's blocks."""
    signs, before, triplets = [], [], []
    blocks = [b for b in protocol.blocks if pd.phase_of(b) == phase]
    for k, b in enumerate(blocks):
        tail = b.name.split(".", 1)[1]
        if tail.startswith("channel") or tail.startswith("triplet"):
            if tail.startswith("channel") and int(tail[7:]) % 2 == 0:
                before.append(len(signs))
                triplets.append(blocks[k:k + 3])
            continue
        signs += [np.sign(b.field["b_c"])] * b.reaches
    return np.array(signs), before, triplets


def test_switching_signs_have_the_mix_and_switch_rate_of_their_chain():
    for p in (0.1, 0.9):
        s = pd.switching_signs(400, p, seed=3)
        assert set(np.unique(s)) == {-1, 1} and np.sum(s > 0) == 200
        assert abs(np.mean(s[1:] != s[:-1]) - p) < 0.06
        np.testing.assert_array_equal(s, pd.switching_signs(400, p, seed=3))
    assert not np.array_equal(pd.switching_signs(400, 0.1, seed=3),
                              pd.switching_signs(400, 0.1, seed=4))
    assert np.sum(pd.switching_signs(30, 0.5, seed=1, n_plus=10) > 0) == 10
    np.testing.assert_array_equal(np.abs(np.diff(pd.switching_signs(9, 1.0))), 2)
    with pytest.raises(ValueError, match="positive trials"):
        pd.switching_signs(10, 0.0, n_plus=5, tries=50)      # never switches: 0 or 10


@pytest.mark.parametrize("sz", [pd.QUICK_SIZES, pd.PARADIGM_SIZES])
def test_consistency_protocols(sz):
    cons, rand = pd.consistency_protocols(sz, seed=2)
    base, _ = pd.recovery_protocol(sz, seed=2)
    envs = {}
    for phase, prot in zip(pd.CONSISTENCY_PHASES, (cons, rand)):
        assert prot.blocks[0].describe() == base.blocks[0].describe()   # same baseline
        assert {pd.phase_of(b) for b in prot.blocks[1:]} == {phase}
        envs[phase] = _environment_signs(prot, phase)
        signs, before, triplets = envs[phase]
        assert len(signs) == sz.consistency and np.sum(signs > 0) == sz.consistency // 2
        assert len(triplets) == sz.triplets and min(before) >= sz.triplet_from
        assert min(np.diff(before), default=2) > 1
        for k, (c0, f, c1) in enumerate(triplets):
            assert [b.name for b in (c0, f, c1)] == [f"{phase}.channel{2 * k}",
                                                      f"{phase}.triplet{k}",
                                                      f"{phase}.channel{2 * k + 1}"]
            kinds = [pd.trial_kind(b) for b in (c0, f, c1)]
            assert kinds == ["channel", "field", "channel"]
            assert f.field == {"b_c": sz.b_c} and f.cue == 1.0 and f.observed
            assert not c0.observed and not c1.observed and c0.cue == c1.cue == 0.0
            assert c0.learn and c1.learn
            pairs = [pd.expand(b) for b in (c0, f, c1)]
            assert all(len(p) == 1 for p in pairs)
            np.testing.assert_array_equal(pairs[0], pairs[1])           # one target
            np.testing.assert_array_equal(pairs[0], pairs[2])
        # every field trial of the environment is +-b_c and cued by its sign
        for b in prot.blocks[1:]:
            if pd.trial_kind(b) == "field":
                assert abs(b.field["b_c"]) == sz.b_c and b.cue == np.sign(b.field["b_c"])
    (sc, bc, tc), (sr, br, tr) = envs["consistent"], envs["random"]
    assert bc == br                                  # the same triplet positions ...
    for a, b in zip(tc, tr):                         # ... and targets
        np.testing.assert_array_equal(pd.expand(a[0]), pd.expand(b[0]))
    targets_c = np.concatenate([pd.expand(b) for b in cons.blocks[1:]
                                if pd.trial_kind(b) == "field" and "triplet" not in b.name])
    targets_r = np.concatenate([pd.expand(b) for b in rand.blocks[1:]
                                if pd.trial_kind(b) == "field" and "triplet" not in b.name])
    np.testing.assert_array_equal(targets_c, targets_r)    # the same order of targets
    rate_c, rate_r = np.mean(sc[1:] != sc[:-1]), np.mean(sr[1:] != sr[:-1])
    assert rate_c < 0.3 and rate_r > 0.7
    if sz is pd.PARADIGM_SIZES:      # the seed's chains: long runs against alternation
        assert abs(rate_c - sz.switch_consistent) < 0.06
        assert abs(rate_r - sz.switch_random) < 0.06
        assert not np.array_equal(sc, _environment_signs(         # drawn from the seed
            pd.consistency_protocols(sz, seed=3)[0], "consistent")[0])


def _triplet_record(phase, before, after, fill=3):
    """A synthetic environment record: ``fill`` field trials of alternating sign, then per
    triplet channel (index ``before[k]``), +40 field trial, channel (``after[k]``)."""
    rec = {k: [] for k in ("phase", "kind", "b_c", "adaptation_index")}

    def add(kind, b_c, ai=math.nan):
        rec["phase"].append(phase)
        rec["kind"].append(kind)
        rec["b_c"].append(b_c)
        rec["adaptation_index"].append(ai)
    for a, b in zip(before, after):
        for j in range(fill):
            add("field", 40.0 * (-1) ** j)
        add("channel", 0.0, a)
        add("field", 40.0)
        add("channel", 0.0, b)
    return rec


def test_consistency_criterion_on_synthetic_series():
    cons = _triplet_record("consistent", [0.1, 0.2, -0.3], [0.4, 0.5, 0.0])    # 0.3 each
    rand = _triplet_record("random", [0.0, 0.1], [0.1, 0.2])                  # 0.1 each
    np.testing.assert_allclose(pd.single_trial_adaptation(cons, "consistent"), [0.3] * 3)
    eff, shown = pd.evaluate("consistency", {"consistent": cons, "random": rand})
    assert eff == pytest.approx((0.3 - 0.1) / 0.4) and shown
    # a ratio of 1.2 is not enough (contrast 0.0909 < 0.1); 1.25 is
    same = _triplet_record("random", [0.0], [0.25])
    for s_c, expect in ((0.3, False), (0.3125, True)):
        c = _triplet_record("consistent", [0.0], [s_c])
        assert pd.evaluate("consistency", {"consistent": c, "random": same})[1] is expect
    # larger in the random environment, a negative one, both zero
    assert pd.evaluate("consistency", {"consistent": rand | {"phase": ["consistent"] * 12},
                                       "random": cons | {"phase": ["random"] * 18}}) \
        == (pytest.approx(-0.5), False)
    neg = _triplet_record("random", [0.2], [0.1])
    assert pd.evaluate("consistency", {"consistent": same | {"phase": ["consistent"] * 6},
                                       "random": neg}) == (pytest.approx(1.0), True)
    zero = _triplet_record("random", [0.2], [0.2])
    assert pd.evaluate("consistency", {"consistent": zero | {"phase": ["consistent"] * 6},
                                       "random": zero}) == (0.0, False)
    # only the triplets stored: the same numbers
    keep = [i for i, k in enumerate(cons["kind"]) if k == "channel" or
            (i and cons["kind"][i - 1] == "channel" and cons["b_c"][i] > 0
             and i + 1 < len(cons["kind"]) and cons["kind"][i + 1] == "channel")]
    short = {k: [v[i] for i in keep] for k, v in cons.items()}
    np.testing.assert_allclose(pd.single_trial_adaptation(short, "consistent"), [0.3] * 3)
    bad = {k: list(v) for k, v in cons.items()}
    bad["b_c"][4] = -40.0                     # the middle trial of the first triplet
    with pytest.raises(ValueError, match="not a triplet"):
        pd.single_trial_adaptation(bad, "consistent")
    with pytest.raises(ValueError, match="not triplets"):
        pd.single_trial_adaptation({k: v[:-1] for k, v in cons.items()}, "consistent")


def test_mechanism_classifier_on_hand_made_numbers():
    # Spontaneous recovery by a switch: module 1 holds A (index 0.9), module 2 B (-0.8);
    # lambda moves from module 2 to module 1, the weights stay.
    m = pd.mechanism([0.1, 0.9], [0.5, 0.5], -0.63, 0.05, [0.9, -0.8], [0.9, -0.8],
                     a_module=0)
    assert m["lambda_A_start"] == 0.1 and m["lambda_A_end"] == 0.5 and m["a_module"] == 0
    assert m["expression_change"] == pytest.approx(0.4 * 0.9 + 0.4 * 0.8)
    assert m["weights_change"] == 0.0 and m["index_change"] == pytest.approx(0.68)
    assert m["explained"] == pytest.approx(1.0) and m["carried_by"] == "expression"
    # The same index change by relearning inside the expressed module: weights.
    m = pd.mechanism([0.0, 1.0], [0.0, 1.0], -0.63, 0.05, [0.9, -0.63], [0.9, 0.05], 0)
    assert m["expression_change"] == 0.0 and m["weights_change"] == pytest.approx(0.68)
    assert m["carried_by"] == "weights" and m["explained"] == 0.0
    # Expression accounts for less than half: weights; for more than half: expression.
    for shift, carried in ((0.1, "weights"), (0.3, "expression")):
        m = pd.mechanism([0.5, 0.5], [0.5 + shift, 0.5 - shift], 0.0, 0.4, [1.0, 0.0],
                         [1.0, 0.0], 0)
        assert m["explained"] == pytest.approx(shift / 0.4) and m["carried_by"] == carried
    # Expression moving against the observed change does not explain it.
    m = pd.mechanism([0.5, 0.5], [0.2, 0.8], 0.0, 0.4, [1.0, 0.0], [1.0, 0.0], 0)
    assert m["explained"] < 0 and m["carried_by"] == "weights"
    # Nothing changed: nothing to explain.
    m = pd.mechanism([1.0], [1.0], 0.3, 0.31, [0.3], [0.31], 0)
    assert m["carried_by"] == "none"
    with pytest.raises(ValueError, match="one length"):
        pd.mechanism([1.0], [0.5, 0.5], 0.0, 0.1, [0.0], [0.0], 0)
    with pytest.raises(ValueError, match="a_module"):
        pd.mechanism([1.0], [1.0], 0.0, 0.1, [0.0], [0.0], 1)
    assert pd.relative_change(np.ones((2, 2)), 1.5 * np.ones((2, 2))) == pytest.approx(0.5)
    assert pd.relative_change(np.zeros(3), [3.0, 4.0, 0.0]) == pytest.approx(5.0)
    from symmotor.control.state import ControllerState
    a = ControllerState(W=(np.ones((2, 3)), np.ones((2, 3))), V=(np.ones((2, 4)),) * 2,
                        lam=[0.5, 0.5], sig2=[1.0, 1.0], z=[])
    b = ControllerState(W=(np.ones((2, 3)), 2 * np.ones((2, 3))), V=a.V, lam=[1.0, 0.0],
                        sig2=[1.0, 1.0], z=[])
    assert pd.weight_changes(a, b) == {"W": [0.0, 1.0], "V": [0.0, 0.0]}
