"""The paradigms' schedules: phase lengths (:class:`ParadigmSizes`) and the protocols of
adaptation, savings, interference, spontaneous and evoked recovery, and environmental
consistency."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from symmotor.control.paradigms.trials import (REFERENCE_B_C, channel_phase, channel_values,
                                               expand, phase_of, spaced_positions,
                                               with_trials)
from symmotor.control.protocol import Block, Protocol

__all__ = ["recovery_probes", "ParadigmSizes", "PARADIGM_SIZES", "QUICK_SIZES", "cue_of",
           "field_block", "adaptation_protocol", "exposure_protocol",
           "interference_protocol", "recovery_protocol", "evoked_protocols",
           "index_at_or_below", "concat", "switching_signs", "consistency_protocols",
           "CONSISTENCY_PHASES"]


@dataclass(frozen=True)
class ParadigmSizes:
    """Lengths of the paradigms' phases [reaches] and their field strength.

    Parameters
    ----------
    baseline : int
        Null-field reaches before every paradigm.
    adapt : int
        First exposure to the curl field A (adaptation, savings, interference).
    washout : int
        Null-field reaches after A (after-effects, savings).
    catches : int
        Catch trials in each curl block of the adaptation paradigm.
    catch_from : int
        No catch trial before this reach of the block (the first reaches measure naive
        learning).
    b_exposure : int
        Exposure to the opposite field B (interference).
    retest : int
        Re-exposure to A after B (retrograde interference).
    long_a : int
        The long A phase of spontaneous recovery.
    max_b : int
        Upper bound of the short B phase (it stops when the index reaches zero).
    clamp : int
        Channel trials after B (spontaneous recovery).
    evoked_pair : int
        Field trials of A among the channel trials (evoked recovery).
    evoked_after : int
        Channel trials after that pair that are compared (whole sets of eight).
    consistency : int
        Field trials of each environment of the consistency paradigm (the triplets come
        on top).
    triplets : int
        Channel - field (+b_c) - channel triplets in each environment.
    triplet_from : int
        No triplet before this trial of the environment (the environment's statistics are
        experienced first).
    switch_consistent, switch_random : float
        Probability per trial that the field's sign switches in the consistent and in the
        random environment.
    b_c : float
        Strength of field A [N s/m]; B is ``-b_c``.
    """

    baseline: int = 16
    adapt: int = 160
    washout: int = 80
    catches: int = 6
    catch_from: int = 40
    b_exposure: int = 160
    retest: int = 40
    long_a: int = 240
    max_b: int = 80
    clamp: int = 64
    evoked_pair: int = 2
    evoked_after: int = 24
    consistency: int = 200
    triplets: int = 10
    triplet_from: int = 40
    switch_consistent: float = 0.1
    switch_random: float = 0.9
    b_c: float = 40.0


#: Thesis-size schedule.
PARADIGM_SIZES = ParadigmSizes()
#: A short schedule for ``--quick`` runs and tests (the numbers are not the reproduction).
QUICK_SIZES = ParadigmSizes(baseline=8, adapt=16, washout=8, catches=1, catch_from=8,
                            b_exposure=8, retest=8, long_a=8, max_b=2, clamp=8,
                            evoked_pair=2, evoked_after=8, consistency=24, triplets=2,
                            triplet_from=8)


def cue_of(b_c, reference=REFERENCE_B_C):
    """The context cue of a field block: ``b_c / reference`` (0 null, 1 for A, -1 for B);
    only cued gating strategies read it."""
    return float(b_c) / float(reference)


def field_block(name, reaches, b_c, seed):
    """A block of ``reaches`` in the curl field ``b_c`` (random order in sets of eight,
    every reach recorded), cued by :func:`cue_of`.

    Parameters
    ----------
    name : str
        Block (phase) name.
    reaches : int
        Reaches (rounded up to whole sets).
    b_c : float
        Field strength [N s/m].
    seed : int
        Seed of the order.
    """
    return Block(name, reaches=reaches, field={"b_c": float(b_c)}, seed=seed,
                 cue=cue_of(b_c), record_every=1)


def _with_catches(block, sizes, seed):
    n = len(block.schedule())
    pos = spaced_positions(n, sizes.catches, min(sizes.catch_from, n - 1), seed)
    return with_trials(block, {p: "catch" for p in pos})


def adaptation_protocol(sizes=PARADIGM_SIZES, seed=0):
    """Baseline, curl field A with catch trials, washout, and the same curl block again
    (the same order and catch positions): adaptation, after-effects, savings.

    Parameters
    ----------
    sizes : ParadigmSizes
        Phase lengths.
    seed : int
        Seed of the orders and catch positions.

    Returns
    -------
    Protocol
        Phases ``baseline``, ``adapt``, ``washout``, ``readapt``.
    """
    adapt = field_block("adapt", sizes.adapt, sizes.b_c, seed + 1)
    readapt = replace(adapt, name="readapt")
    return (Protocol((field_block("baseline", sizes.baseline, 0.0, seed),))
            + _with_catches(adapt, sizes, seed + 2)
            + field_block("washout", sizes.washout, 0.0, seed + 3)
            + _with_catches(readapt, sizes, seed + 2))


def exposure_protocol(b_c, sizes=PARADIGM_SIZES, seed=0, name="naive"):
    """Baseline, then a first exposure to the field ``b_c`` (the naive learning curve the
    interference paradigms compare with).

    Parameters
    ----------
    b_c : float
        Field strength.
    sizes : ParadigmSizes
        Phase lengths.
    seed : int
        Seed of the orders (the same exposure block as in :func:`interference_protocol`).
    name : str
        Name of the exposure phase.
    """
    n = sizes.adapt if b_c > 0 else sizes.b_exposure
    return (field_block("baseline", sizes.baseline, 0.0, seed)
            + field_block(name, n, b_c, seed + (1 if b_c > 0 else 4)))


def interference_protocol(sizes=PARADIGM_SIZES, seed=0):
    """Baseline, A (``+b_c``), B (``-b_c``), A again: anterograde (B after A) and
    retrograde (A after B) interference. A and B use the same orders as the naive
    exposures of :func:`exposure_protocol`.

    Parameters
    ----------
    sizes : ParadigmSizes
        Phase lengths.
    seed : int
        Seed of the orders.

    Returns
    -------
    Protocol
        Phases ``baseline``, ``A``, ``B``, ``retest``.
    """
    return (field_block("baseline", sizes.baseline, 0.0, seed)
            + field_block("A", sizes.adapt, sizes.b_c, seed + 1)
            + field_block("B", sizes.b_exposure, -sizes.b_c, seed + 4)
            + field_block("retest", sizes.retest, sizes.b_c, seed + 1))


def recovery_protocol(sizes=PARADIGM_SIZES, seed=0):
    """Spontaneous recovery: a long exposure to A, a short one to B (run it with
    ``probe=recovery_probes, stop={"B": index_at_or_below(0.0)}`` so that it ends when the
    adaptation index over every direction returns to zero) and channel trials (the error
    clamp, no field announced).

    Parameters
    ----------
    sizes : ParadigmSizes
        Phase lengths (``long_a``, ``max_b``, ``clamp``).
    seed : int
        Seed of the orders.

    Returns
    -------
    baseline, rest : Protocol
        The baseline phase (the naive branches of :func:`evoked_protocols` start after
        it) and the phases ``A``, ``B``, ``clamp``.
    """
    base = Protocol((field_block("baseline", sizes.baseline, 0.0, seed),))
    rest = (field_block("A", sizes.long_a, sizes.b_c, seed + 5)
            + field_block("B", sizes.max_b, -sizes.b_c, seed + 6)
            + channel_phase("clamp", sizes.clamp, seed=seed + 7))
    return base, rest


def evoked_protocols(sizes=PARADIGM_SIZES, seed=0):
    """Evoked recovery: ``evoked_pair`` reaches in field A (cued as A), then
    ``evoked_after`` channel trials; and the control, the same reaches all as channel
    trials. Both start from the same state (after the clamp of :func:`recovery_protocol`,
    or after the baseline for the naive comparison).

    Parameters
    ----------
    sizes : ParadigmSizes
        ``evoked_pair``, ``evoked_after``, ``b_c``.
    seed : int
        Seed of the orders.

    Returns
    -------
    evoked, control : Protocol
        Phases ``pair`` and ``after``.
    """
    after = channel_phase("after", sizes.evoked_after, seed=seed + 8)
    pairs = expand(Block("order", reaches=8, seed=seed + 9))[:sizes.evoked_pair]
    pair = Block("pair", reaches=len(pairs), targets=pairs, order="fixed",
                 field={"b_c": sizes.b_c}, cue=cue_of(sizes.b_c), record_every=1)
    control = replace(pair, field=channel_values(), cue=0.0, observed=False)
    return pair + after, control + after


#: Phase names of the consistency paradigm's two environments.
CONSISTENCY_PHASES = ("consistent", "random")


def switching_signs(n, p_switch, seed=0, n_plus=None, tries=100000):
    """Signs (+1 / -1) of ``n`` trials of a two-state Markov chain that switches sign with
    probability ``p_switch`` per trial (the first sign drawn at random), redrawn until
    exactly ``n_plus`` trials are positive: the same mix of signs for any ``p_switch``.

    Parameters
    ----------
    n : int
        Trials.
    p_switch : float
        Probability of a switch from one trial to the next, in [0, 1].
    seed : int
        Seed of the draws.
    n_plus : int, optional
        Positive trials (``n // 2`` by default).
    tries : int
        Draws before giving up.

    Returns
    -------
    array of int (n,)
    """
    n = int(n)
    n_plus = n // 2 if n_plus is None else int(n_plus)
    if n < 1 or not 0 <= n_plus <= n or not 0.0 <= p_switch <= 1.0:
        raise ValueError(f"need n >= 1, 0 <= n_plus <= n and p_switch in [0, 1], got "
                         f"n={n}, n_plus={n_plus}, p_switch={p_switch}")
    rng = np.random.default_rng(seed)
    for _ in range(int(tries)):
        first = 1 if rng.random() < 0.5 else -1
        flips = np.r_[0, (rng.random(n - 1) < p_switch).astype(int)]
        signs = first * (-1) ** np.cumsum(flips)
        if int(np.sum(signs > 0)) == n_plus:
            return signs.astype(int)
    raise ValueError(f"no sequence of {n} trials switching with probability {p_switch} "
                     f"has {n_plus} positive trials in {tries} draws")


def _environment(name, signs, pairs, positions, triplet_pairs, b_c):
    """Blocks of one environment: runs of one sign (field ``sign * b_c``, cued), with the
    triplet ``k`` (channel, +b_c, channel, to one target) before trial ``positions[k]``."""
    blocks, piece, last = [], 0, 0
    at = dict(zip(positions, range(len(positions))))

    def run(lo, hi):
        nonlocal piece
        while lo < hi:
            end = lo + 1
            while end < hi and signs[end] == signs[lo]:
                end += 1
            f = float(signs[lo]) * b_c
            blocks.append(Block(f"{name}.{piece}", reaches=end - lo, targets=pairs[lo:end],
                                order="fixed", field={"b_c": f}, cue=cue_of(f),
                                record_every=1))
            piece += 1
            lo = end

    for i in sorted(at):
        run(last, i)
        k, pair = at[i], triplet_pairs[at[i]][None]
        blocks.append(channel_phase(f"{name}.channel{2 * k}", 1, targets=pair))
        blocks.append(Block(f"{name}.triplet{k}", reaches=1, targets=pair, order="fixed",
                            field={"b_c": float(b_c)}, cue=cue_of(b_c), record_every=1))
        blocks.append(channel_phase(f"{name}.channel{2 * k + 1}", 1, targets=pair))
        last = i
    run(last, len(signs))
    return Protocol(tuple(blocks))


def consistency_protocols(sizes=PARADIGM_SIZES, seed=0):
    """Environmental consistency (Herzfeld, Vaswani, Marko and Shadmehr 2014): after the
    baseline, an environment of ``consistency`` field trials whose curl field is ``+b_c``
    or ``-b_c``, switching sign with probability ``switch_consistent`` per trial (long
    runs), or ``switch_random`` (almost every trial); both have the same number of
    positive trials (``consistency // 2``, :func:`switching_signs`), the same targets in
    the same order, and the same ``triplets`` probes: a channel trial, a field trial of
    ``+b_c`` and a channel trial, all three to one target (the controller's nets
    generalise little across directions), inserted before trials drawn by
    :func:`spaced_positions` from ``triplet_from`` on; the triplets' targets run through
    the 8 directions in random order. Single-trial adaptation is the index of a triplet's
    second channel trial minus that of its first
    (:func:`~symmotor.control.paradigms.criteria.single_trial_adaptation`). Both
    environments are meant to run from the same state (after the baseline).

    Parameters
    ----------
    sizes : ParadigmSizes
        ``baseline``, ``consistency``, ``triplets``, ``triplet_from``,
        ``switch_consistent``, ``switch_random``, ``b_c``.
    seed : int
        Seed of the signs, orders and positions.

    Returns
    -------
    consistent, random : Protocol
        The baseline then the phase ``consistent`` / ``random``: field blocks
        ``<phase>.<k>`` (one run of a sign each), and per triplet ``k`` the blocks
        ``<phase>.channel<2k>``, ``<phase>.triplet<k>`` and ``<phase>.channel<2k+1>``
        (the channel trials have cue 0 and ``observed=False``, as in
        :func:`~symmotor.control.paradigms.trials.channel_phase`).
    """
    n = int(sizes.consistency)
    base = field_block("baseline", sizes.baseline, 0.0, seed)
    pairs = expand(Block("order", reaches=n, seed=seed + 10))[:n]
    positions = spaced_positions(n, sizes.triplets, min(sizes.triplet_from, n - 1),
                                 seed + 11)
    trip = expand(Block("triplets", reaches=max(sizes.triplets, 1), seed=seed + 12))
    trip = trip[:sizes.triplets]
    out = []
    for k, (phase, p) in enumerate(zip(CONSISTENCY_PHASES,
                                       (sizes.switch_consistent, sizes.switch_random))):
        signs = switching_signs(n, p, seed + 13 + k)
        out.append(base + _environment(phase, signs, pairs, positions, trip, sizes.b_c))
    return tuple(out)


def recovery_probes(block, n):
    """The probes of the spontaneous-recovery paradigm (a ``probe`` for
    :func:`run_protocol`): every direction (``"all"``) after each set of eight in the
    baseline, A and the clamp, and after every reach of B (whose end is decided on
    them)."""
    phase = phase_of(block)
    if phase == "B":
        return "all"
    return "all" if phase in ("baseline", "A", "clamp") and (n + 1) % 8 == 0 else False


def index_at_or_below(level=0.0):
    """A ``stop`` test for :func:`run_protocol`: the last probe's adaptation index is at
    or below ``level``.

    Parameters
    ----------
    level : float
        Index level.
    """
    def stop(rec):
        return bool(rec["probe_index"][-1] <= level)
    return stop


def concat(*records):
    """Trial records of :func:`run_protocol` joined in order.

    Parameters
    ----------
    *records : dict of lists
        Records with the same keys.
    """
    out = {k: [] for k in records[0]}
    for r in records:
        for k in out:
            out[k] += list(r[k])
    return out
