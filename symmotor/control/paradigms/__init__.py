"""Motor-adaptation paradigms on the plant: catch and channel trials, protocols, per-trial
metrics, and the criteria by which a phenomenon is shown.

Trial types follow from the plant ``Plant(field=curl_field() + channel_field())``
(:func:`paradigm_plant`):

- a *field trial* is a reach in the block's field (``b_c``);
- a *catch trial* is one reach with the field switched off (``b_c = 0``) inside a curl
  block, without warning (the block's cue is kept);
- a *channel trial* (error clamp) switches the curl field off and a stiff, damped wall on
  along the straight path, ``F = -(k d + b d') n``; the force the controller pushes into
  the wall is its negative, ``k d + b d'`` along the path normal ``n``
  (:func:`lateral_force`).

The *adaptation index* of a channel trial is the least-squares slope (through the origin)
of that lateral force on the force that ideal compensation of the curl field would need at
the measured velocity, ``n . (-b_c [[0, -1], [1, 0]] xdot)`` for the adapted strength
``b_c = 40`` (:func:`ideal_force`, :func:`adaptation_index`): 1 for a controller that
cancels the field, 0 for one that ignores it.

Protocols are ordinary :class:`~symmotor.control.protocol.Protocol` s of
:class:`~symmotor.control.protocol.Block` s (so :func:`~symmotor.control.training.train`
runs them too): :func:`with_trials` expands a block's schedule and replaces chosen reaches
by one-reach catch or channel blocks (named ``<phase>.catch<k>``, ``<phase>.channel<k>``;
the pieces between them ``<phase>.<k>``), :func:`channel_phase` is a run of channel
trials. :func:`run_protocol` runs a protocol reach by reach and records every trial's
metrics (:func:`trial_metrics`) - and, optionally, a *probe*: the adaptation index of
channel trials run after the reach with learning off and the state restored, on the next
reach of the schedule (:func:`probe_index`) or on every target (:func:`probe_mean`), a
measurement a simulation can make without disturbing the learner. (This controller learns
within each reach, every 5 ms, and its networks generalise little across directions: one
reach changes the index of its own direction far more than the others', so a state is
best probed over every target.)

Two perpendicular errors are recorded: the signed maximum (``max_perp_mm``, as
:func:`~symmotor.control.training.train` records it) and the mean signed error over the
first half of the path (``early_perp_mm``). The within-reach learning swings the hand
back across the path late in a perturbed reach, so the sign of the maximum often belongs
to that correction; the early error keeps the sign of the feedforward error and is what
the after-effect and interference criteria compare.

The criteria (:data:`CRITERIA`) compute each phenomenon's effect size from a paradigm's
series and decide whether it is shown; they are plain functions of the series, so anyone
can recompute a verdict from stored results (:func:`evaluate`). :func:`mechanism`
classifies what carries an index change over a phase (the responsibilities or the
weights), from stored numbers too.

Recipe
------
1. ``ctrl = task_controller(modules, ik, lam, sig2, strategy, plant=paradigm_plant())``.
2. ``protocol = adaptation_protocol(PARADIGM_SIZES, seed=0)``.
3. ``rec = run_protocol(ctrl, protocol)``; ``rec["max_perp_mm"]``, ``rec["phase"]``, ...
4. ``evaluate("adaptation", {"trials": rec})`` -> ``(effect, shown)``.

Examples
--------
>>> import numpy as np
>>> xdot = np.column_stack([np.zeros(5), np.linspace(0.0, 0.3, 5)])
>>> ideal = ideal_force(xdot, (0.0, 0.35), (0.0, 0.55))
>>> ideal.round(1).tolist()   # the field pushes left (normal (-1, 0)); compensation: right
[0.0, -3.0, -6.0, -9.0, -12.0]
>>> adaptation_index(ideal, ideal), adaptation_index(0 * ideal, ideal)
(1.0, 0.0)
>>> from symmotor.control.protocol import Block
>>> b = Block("adapt", reaches=16, field={"b_c": 40.0}, seed=1)
>>> p = with_trials(b, {5: "catch", 11: "channel"})
>>> [blk.name for blk in p.blocks]
['adapt.0', 'adapt.catch0', 'adapt.1', 'adapt.channel0', 'adapt.2']
>>> [trial_kind(blk) for blk in p.blocks][:2], p.reaches
(['field', 'catch'], 16)
"""
from symmotor.control.paradigms import criteria, mechanisms, protocols, run, trials
from symmotor.control.paradigms.criteria import *  # noqa: F401,F403
from symmotor.control.paradigms.mechanisms import *  # noqa: F401,F403
from symmotor.control.paradigms.protocols import *  # noqa: F401,F403
from symmotor.control.paradigms.run import *  # noqa: F401,F403
from symmotor.control.paradigms.trials import *  # noqa: F401,F403

__all__ = [*trials.__all__, *run.__all__, *protocols.__all__, *criteria.__all__,
           *mechanisms.__all__]
