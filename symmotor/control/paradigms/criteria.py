"""The criteria by which a phenomenon is shown: effect sizes computed from a paradigm's
series, and their thresholds (:data:`CRITERIA`, :func:`evaluate`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["select", "set_means", "normalised_adaptation", "trials_to_criterion",
           "adaptation_effect", "after_effect", "savings_effect", "anterograde_effect",
           "retrograde_effect", "spontaneous_recovery_effect", "evoked_recovery_effect",
           "single_trial_adaptation", "consistency_effect", "PhenomenonCriterion",
           "CRITERIA", "evaluate"]


def select(trials, key, phase=None, kind=None):
    """Values of ``key`` of the trials of ``phase`` (a name or a tuple of names) and
    ``kind``, as a float array.

    Parameters
    ----------
    trials : dict of lists
        :func:`run_protocol` output (or the same keys from stored results).
    key : str
        The metric.
    phase : str or tuple of str, optional
        Phases kept (all by default).
    kind : str or tuple of str, optional
        Trial kinds kept (all by default).
    """
    phases = (phase,) if isinstance(phase, str) else phase
    kinds = (kind,) if isinstance(kind, str) else kind
    keep = [i for i in range(len(trials[key]))
            if (phases is None or trials["phase"][i] in phases)
            and (kinds is None or trials["kind"][i] in kinds)]
    return np.array([trials[key][i] for i in keep], dtype=float)


def set_means(values, size=8):
    """Means over consecutive sets of ``size`` values (the last may be partial).

    Parameters
    ----------
    values : array-like
        Per-trial values.
    size : int
        Set length (8: one reach to every target).
    """
    v = np.asarray(values, float)
    return np.array([v[i:i + size].mean() for i in range(0, len(v), size)])


def normalised_adaptation(errors, targets, reference_errors, reference_targets):
    """Per-trial adaptation ``1 - |e| / |e_0(target)|``, with ``e_0`` the first error of
    the same target in the reference (naive) exposure; targets are compared by goal.

    Parameters
    ----------
    errors : array-like
        Signed maximum perpendicular errors of the exposure.
    targets : list
        Goal of each of those trials.
    reference_errors : array-like
        Errors of the naive exposure.
    reference_targets : list
        Goals of those trials.
    """
    first = {}
    for e, g in zip(reference_errors, reference_targets):
        first.setdefault(tuple(np.round(g, 9)), abs(float(e)))
    out = []
    for e, g in zip(errors, targets):
        e0 = first.get(tuple(np.round(g, 9)))
        if e0 is None or e0 <= 0:
            raise ValueError(f"no naive error for target {list(g)}")
        out.append(1.0 - abs(float(e)) / e0)
    return np.array(out)


def trials_to_criterion(adaptation, level=0.5, window=4):
    """Number of trials until adaptation reaches ``level``: ``n`` such that the mean over
    trials ``n .. n + window - 1`` (1-based) is the first to reach it; ``len + 1`` if it is
    never reached.

    Parameters
    ----------
    adaptation : array-like
        Per-trial adaptation (:func:`normalised_adaptation`).
    level : float
        Criterion level (0.5: half the naive error removed).
    window : int
        Trials averaged (the error depends on the target; 4 is half a set).
    """
    a = np.asarray(adaptation, float)
    for i in range(max(len(a) - window + 1, 0)):
        if a[i:i + window].mean() >= level:
            return i + 1
    return len(a) + 1


def _exposure(trials, phase):
    """Field-trial errors and goals of ``phase``."""
    keep = [i for i in range(len(trials["phase"]))
            if trials["phase"][i] == phase and trials["kind"][i] == "field"]
    return (np.array([trials["max_perp_mm"][i] for i in keep], float),
            [trials["goal"][i] for i in keep])


def adaptation_effect(series):
    """Adaptation: mean |max perpendicular error| of the last set of eight field trials of
    the first curl exposure over that of its first set (catch trials excluded).

    Parameters
    ----------
    series : dict
        ``{"trials": run_protocol record}`` with phase ``adapt``.
    """
    e = np.abs(_exposure(series["trials"], "adapt")[0])
    return float(e[-8:].mean() / e[:8].mean())


def after_effect(series):
    """After-effects: the smaller of two ratios, each minus the mean early signed error
    (``early_perp_mm``) of the after-effect trials over that of the first set of eight
    curl trials: the catch trials of the curl block, and the first set of eight washout
    trials.

    Parameters
    ----------
    series : dict
        ``{"trials": ...}`` with phases ``adapt`` and ``washout``.
    """
    t = series["trials"]
    e0 = select(t, "early_perp_mm", "adapt", "field")[:8].mean()
    catch = select(t, "early_perp_mm", "adapt", "catch")
    wash = select(t, "early_perp_mm", "washout", "field")[:8]
    ratios = [-wash.mean() / e0] + ([-catch.mean() / e0] if catch.size else [])
    return float(min(ratios))


def savings_effect(series):
    """Savings: trials to 50 % adaptation in the first exposure over those in the second
    (:func:`trials_to_criterion` of :func:`normalised_adaptation`, naive errors of the
    first exposure as reference).

    Parameters
    ----------
    series : dict
        ``{"trials": ...}`` with phases ``adapt`` and ``readapt``.
    """
    t = series["trials"]
    e1, g1 = _exposure(t, "adapt")
    e2, g2 = _exposure(t, "readapt")
    n1 = trials_to_criterion(normalised_adaptation(e1, g1, e1, g1))
    n2 = trials_to_criterion(normalised_adaptation(e2, g2, e1, g1))
    return float(n1 / n2)


def anterograde_effect(series):
    """Anterograde interference: trials to 50 % adaptation to B after A over those of a
    naive exposure to B (reference: the naive exposure's first errors).

    Parameters
    ----------
    series : dict
        ``{"naive": record with phase naive (B from baseline), "interference": record
        with phase B (after A)}``.
    """
    e0, g0 = _exposure(series["naive"], "naive")
    e1, g1 = _exposure(series["interference"], "B")
    n0 = trials_to_criterion(normalised_adaptation(e0, g0, e0, g0))
    n1 = trials_to_criterion(normalised_adaptation(e1, g1, e0, g0))
    return float(n1 / n0)


def retrograde_effect(series):
    """Retrograde interference: the fraction of A's learning kept through B,
    ``(E_naive - E_retest) / (E_naive - E_end)`` with ``E`` the mean early signed error
    (``early_perp_mm``) of the first set of eight of the naive exposure to A, of the
    re-exposure after B, and of the last set of A (1: all kept, 0: back to naive, < 0:
    worse than naive).

    Parameters
    ----------
    series : dict
        ``{"trials": record with phases A, B, retest}``.
    """
    t = series["trials"]
    a = select(t, "early_perp_mm", "A", "field")
    e_naive, e_end = a[:8].mean(), a[-8:].mean()
    e_retest = select(t, "early_perp_mm", "retest", "field")[:8].mean()
    return float((e_naive - e_retest) / (e_naive - e_end))


def _a_level(t):
    """The adaptation index at the end of A: its last probe."""
    p = select(t, "probe_index", "A")
    p = p[np.isfinite(p)]
    if not p.size:
        raise ValueError("phase A has no probe of the adaptation index")
    return float(p[-1])


def spontaneous_recovery_effect(series):
    """Spontaneous recovery: mean adaptation index of the channel trials after B, in units
    of the index at the end of A (its last probe).

    Parameters
    ----------
    series : dict
        ``{"trials": record with phases A (probed), B, clamp}``.
    """
    t = series["trials"]
    return float(np.mean(select(t, "adaptation_index", "clamp", "channel")) / _a_level(t))


def evoked_recovery_effect(series):
    """Evoked recovery: the rise of the adaptation index after two A trials among channel
    trials beyond what the same two trials give from baseline:
    ``((E - C) - (E0 - C0)) / index at the end of A``, with ``E`` / ``C`` the mean index of
    the compared channel trials after the pair / after the same reaches as channel trials,
    from the state after the clamp, and ``E0`` / ``C0`` the same from the state after the
    baseline.

    Parameters
    ----------
    series : dict
        ``{"trials": the spontaneous-recovery record (A probed), "evoked", "control",
        "naive_evoked", "naive_control": records of phases pair, after}``.
    """
    m = {k: float(np.mean(select(series[k], "adaptation_index", "after", "channel")))
         for k in ("evoked", "control", "naive_evoked", "naive_control")}
    rise = (m["evoked"] - m["control"]) - (m["naive_evoked"] - m["naive_control"])
    return float(rise / _a_level(series["trials"]))


def single_trial_adaptation(trials, phase):
    """Single-trial adaptation of each triplet of ``phase``: the adaptation index of the
    channel trial after the triplet's field trial minus that of the channel trial before
    it. The channel trials of ``phase`` are taken in consecutive pairs, each pair
    separated by exactly one field trial of positive ``b_c`` (what
    :func:`~symmotor.control.paradigms.protocols.consistency_protocols` builds); any other
    arrangement is an error.

    Parameters
    ----------
    trials : dict of lists
        A record with the keys ``phase``, ``kind``, ``b_c``, ``adaptation_index`` (the
        whole environment, or only its triplets).
    phase : str
        The environment.

    Returns
    -------
    array (n_triplets,)
    """
    idx = [i for i in range(len(trials["phase"]))
           if trials["phase"][i] == phase and trials["kind"][i] == "channel"]
    if not idx or len(idx) % 2:
        raise ValueError(f"phase {phase!r} has {len(idx)} channel trials, not triplets")
    for a, b in zip(idx[::2], idx[1::2]):
        if b != a + 2 or trials["kind"][a + 1] != "field" or not trials["b_c"][a + 1] > 0:
            raise ValueError(f"channel trials {a} and {b} of phase {phase!r} are not a "
                             "triplet around one field trial of positive b_c")
    ai = np.array([trials["adaptation_index"][i] for i in idx], float).reshape(-1, 2)
    return ai[:, 1] - ai[:, 0]


def consistency_effect(series):
    """Environmental consistency: the contrast of the mean single-trial adaptation in the
    consistent environment, ``S_c``, with that in the random one, ``S_r``
    (:func:`single_trial_adaptation`), ``(S_c - S_r) / (|S_c| + |S_r|)``, in [-1, 1]
    (0 when both are 0).

    Herzfeld, Vaswani, Marko and Shadmehr (Science 2014) measured single-trial adaptation
    with channel - field - channel triplets while the field's sign switched rarely or
    often: it grew in the slowly switching environment and shrank in the rapidly
    switching one, so that late in training it was clearly larger in the consistent
    environment. The contrast compares the two environments run from the same state; it
    is ``(r - 1) / (r + 1)`` for a ratio ``r = S_c / S_r`` of two positive means, and
    unlike the ratio it stays defined and ordered when ``S_r`` is 0 or negative. The
    criterion asks for more than a difference of sign noise: a contrast above 0.1, i.e.
    ``S_c > 1.22 S_r`` when both are positive.

    Parameters
    ----------
    series : dict
        ``{"consistent": record with phase consistent, "random": record with phase
        random}``, each with its triplets.
    """
    s_c = float(np.mean(single_trial_adaptation(series["consistent"], "consistent")))
    s_r = float(np.mean(single_trial_adaptation(series["random"], "random")))
    den = abs(s_c) + abs(s_r)
    return float((s_c - s_r) / den) if den > 0 else 0.0


@dataclass(frozen=True)
class PhenomenonCriterion:
    """How a phenomenon is measured and when it counts as shown.

    Parameters
    ----------
    phenomenon : str
        Name.
    statement : str
        The criterion in words (stated in the report before the numbers).
    effect : callable
        ``effect(series) -> float``.
    threshold : float
        The effect is compared with this.
    above : bool
        Shown if ``effect > threshold`` (True) or ``effect < threshold`` (False).
    """

    phenomenon: str
    statement: str
    effect: object
    threshold: float
    above: bool = True

    def shown(self, effect):
        """Whether ``effect`` meets the criterion (NaN never does)."""
        if not np.isfinite(effect):
            return False
        return bool(effect > self.threshold) if self.above else bool(effect < self.threshold)


#: The phenomena, in report order, with their criteria.
CRITERIA = {c.phenomenon: c for c in (
    PhenomenonCriterion(
        "adaptation", "error reduction: mean |max perpendicular error| of the last "
        "set of 8 curl-field trials / that of the first set < 0.5",
        adaptation_effect, 0.5, above=False),
    PhenomenonCriterion(
        "after_effects", "after-effects mirror the initial errors: minus the mean "
        "early signed error (first half of the path) of the catch trials, and of the "
        "first 8 washout trials, over that of the first 8 curl trials; the smaller "
        "ratio > 0.5",
        after_effect, 0.5),
    PhenomenonCriterion(
        "savings", "savings: trials to 50 % adaptation (1 - |e| / |e_naive| of the "
        "target, mean of 4 trials) in the first exposure / in the second > 1",
        savings_effect, 1.0),
    PhenomenonCriterion(
        "anterograde", "anterograde interference: trials to 50 % adaptation to B "
        "(-b_c) after A / for a naive exposure to B > 1", anterograde_effect, 1.0),
    PhenomenonCriterion(
        "retrograde", "retrograde interference: fraction of A's error reduction "
        "kept through B, (E_naive - E_retest) / (E_naive - E_end of A) from the mean "
        "early signed errors of sets of 8, < 0.5", retrograde_effect, 0.5, above=False),
    PhenomenonCriterion(
        "spontaneous_recovery", "spontaneous recovery: mean adaptation index of the "
        "channel trials after B (which ran until the index reached 0) / the index "
        "at the end of A > 0.1", spontaneous_recovery_effect, 0.1),
    PhenomenonCriterion(
        "evoked_recovery", "evoked recovery: rise of the index in the channel trials "
        "after two A trials over the same trials without them, minus the same rise "
        "from the baseline state, / index at the end of A > 0.1",
        evoked_recovery_effect, 0.1),
    PhenomenonCriterion(
        "consistency", "environmental consistency: single-trial adaptation (index of "
        "the channel trial after one +b_c trial minus that of the channel trial before "
        "it, mean over the triplets) in an environment whose field sign switches with "
        "probability 0.1 per trial, S_c, against one switching with probability 0.9, "
        "S_r, both from the baseline state: contrast (S_c - S_r) / (|S_c| + |S_r|) > 0.1",
        consistency_effect, 0.1),
)}


def evaluate(phenomenon, series):
    """``(effect, shown)`` of ``phenomenon`` (a key of :data:`CRITERIA`) from its series.

    Parameters
    ----------
    phenomenon : str
        Key of :data:`CRITERIA`.
    series : dict
        The paradigm's series (see each effect function).
    """
    if phenomenon not in CRITERIA:
        raise ValueError(f"unknown phenomenon {phenomenon!r}; known: {list(CRITERIA)}")
    c = CRITERIA[phenomenon]
    effect = float(c.effect(series))
    return effect, c.shown(effect)
