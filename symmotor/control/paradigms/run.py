"""Running a paradigm's protocol reach by reach, recording every trial's metrics and,
optionally, a probe of the adaptation index with learning off (:func:`run_protocol`)."""
from __future__ import annotations

import math

import numpy as np

from symmotor.control.paradigms.trials import (REFERENCE_B_C, channel_values, expand,
                                               phase_of, trial_kind, trial_metrics)
from symmotor.control.protocol import Block

__all__ = ["run_protocol", "probe_index", "probe_mean"]


def probe_index(ctrl, start, goal, cue=0.0, channel=None, b_c_ref=REFERENCE_B_C, only=None):
    """Adaptation index of a channel trial run with learning off and the gating on, the
    controller's state restored afterwards: what a channel trial would show now.

    Parameters
    ----------
    ctrl : Controller
        Its plant must have the channel (:func:`paradigm_plant`); left unchanged.
    start, goal : (float, float)
        The probe reach.
    cue : float
        Context cue during the probe.
    channel : dict, optional
        Field values (:func:`channel_values` by default).
    b_c_ref : float
        Field strength of the index.
    only : int, optional
        Probe module ``only`` alone (its lambda 1, the others 0, gating off): what that
        module has learned.
    """
    field = channel or channel_values()
    saved = ctrl.state
    try:
        if only is not None:
            ctrl.lam = np.eye(ctrl.n)[int(only)]
        r = ctrl.run_move(start, goal, field=field, learn=False, gate=only is None, cue=cue,
                          observed=False)
    finally:
        ctrl.state = saved
    return trial_metrics(r, start, goal, field, b_c_ref)["adaptation_index"]


def probe_mean(ctrl, pairs, cue=0.0, channel=None, b_c_ref=REFERENCE_B_C, only=None):
    """Mean :func:`probe_index` over reaches ``pairs`` (start/goal, (n, 2, 2)): the
    adaptation index over every direction, the controller left unchanged.

    Parameters
    ----------
    ctrl : Controller
        Its plant must have the channel.
    pairs : array-like (n, 2, 2)
        Probe reaches.
    cue : float
        Context cue during the probes.
    channel : dict, optional
        Field values (:func:`channel_values` by default).
    b_c_ref : float
        Field strength of the index.
    only : int, optional
        Probe one module alone (see :func:`probe_index`).
    """
    return float(np.mean([probe_index(ctrl, a, g, cue, channel, b_c_ref, only)
                          for a, g in np.asarray(pairs, float)]))


def run_protocol(ctrl, protocol, probe=False, stop=None, b_c_ref=REFERENCE_B_C,
                 progress=None):
    """Run ``protocol`` reach by reach and record every trial.

    Parameters
    ----------
    ctrl : Controller
        Trained in place; its plant must have the fields the blocks set.
    protocol : Protocol or Block
        The schedule.
    probe : bool, str or callable
        What to record as ``probe_index`` after a reach: ``"next"`` (or ``True``) - the
        :func:`probe_index` of the next reach of the schedule (the last reach: itself),
        as if that reach were an interspersed channel trial; ``"all"`` - the
        :func:`probe_mean` over every target of the block; ``False`` - nothing (NaN). A
        callable ``probe(block, n)`` (``n``: the trial's index within its phase) returns
        one of these per trial. Probes run with the block's cue.
    stop : dict, optional
        Phase name -> ``stop(record) -> bool``, called after every reach of that phase
        with the trials so far; ``True`` skips the rest of the phase.
    b_c_ref : float
        Field strength of the adaptation index.
    progress : callable, optional
        ``progress(iterable, total, label)`` wrapper (reports on stderr).

    Returns
    -------
    dict of lists
        One entry per trial: ``phase``, ``block``, ``kind`` (field / catch / channel),
        ``b_c``, ``start``, ``goal``, the metrics of :func:`trial_metrics`, and
        ``probe_index`` (NaN where not probed).
    """
    blocks = (protocol,) if isinstance(protocol, Block) else protocol.blocks
    rec = {k: [] for k in ("phase", "block", "kind", "b_c", "start", "goal", "max_perp_mm",
                           "early_perp_mm", "rms_mm", "lam", "adaptation_index",
                           "peak_force_N", "probe_index")}
    stop = dict(stop or {})
    stopped, counts = set(), {}
    items = [(b, p) for b in blocks for p in expand(b)]
    it = progress(items, len(items), "paradigm") if progress else items
    for i, (block, (start, goal)) in enumerate(it):
        phase = phase_of(block)
        if phase in stopped:
            continue
        r = ctrl.run_move(start, goal, field=block.field, learn=block.learn,
                          gate=block.gate, cue=block.cue, observed=block.observed)
        m = trial_metrics(r, start, goal, block.field, b_c_ref)
        for key in ("max_perp_mm", "early_perp_mm", "rms_mm", "lam", "adaptation_index",
                    "peak_force_N"):
            rec[key].append(m[key])
        rec["phase"].append(phase)
        rec["block"].append(block.name)
        rec["kind"].append(trial_kind(block))
        rec["b_c"].append(float(block.field.get("b_c", 0.0)))
        rec["start"].append([float(v) for v in start])
        rec["goal"].append([float(v) for v in goal])
        n = counts.get(phase, 0)
        counts[phase] = n + 1
        mode = probe(block, n) if callable(probe) else probe
        mode = "next" if mode is True else mode
        if mode == "next":
            p_start, p_goal = items[i + 1][1] if i + 1 < len(items) else (start, goal)
            value = probe_index(ctrl, p_start, p_goal, block.cue, b_c_ref=b_c_ref)
        elif mode == "all":
            a, g = block.pairs()
            value = probe_mean(ctrl, np.stack([a, g], axis=1), block.cue, b_c_ref=b_c_ref)
        elif not mode:
            value = math.nan
        else:
            raise ValueError(f"probe must be 'next', 'all', True/False or a callable "
                             f"returning one of them, got {mode!r}")
        rec["probe_index"].append(value)
        if phase in stop and stop[phase](rec):
            stopped.add(phase)
    return rec
