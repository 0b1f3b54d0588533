"""The paradigms' schedules: phase lengths (:class:`ParadigmSizes`) and the protocols of
adaptation, savings, interference and spontaneous and evoked recovery."""
from __future__ import annotations

from dataclasses import dataclass, replace

from symmotor.control.paradigms.trials import (REFERENCE_B_C, channel_phase, channel_values,
                                               expand, phase_of, spaced_positions,
                                               with_trials)
from symmotor.control.protocol import Block, Protocol

__all__ = ["recovery_probes", "ParadigmSizes", "PARADIGM_SIZES", "QUICK_SIZES", "cue_of",
           "field_block", "adaptation_protocol", "exposure_protocol",
           "interference_protocol", "recovery_protocol", "evoked_protocols",
           "index_at_or_below", "concat"]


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
    b_c: float = 40.0


#: Thesis-size schedule.
PARADIGM_SIZES = ParadigmSizes()
#: A short schedule for ``--quick`` runs and tests (the numbers are not the reproduction).
QUICK_SIZES = ParadigmSizes(baseline=8, adapt=16, washout=8, catches=1, catch_from=8,
                            b_exposure=8, retest=8, long_a=8, max_b=2, clamp=8,
                            evoked_pair=2, evoked_after=8)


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
