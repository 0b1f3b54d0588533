"""Trials of the motor-adaptation paradigms: the plant with its channel clamp, the
per-trial metrics (perpendicular errors, lateral force, adaptation index), and catch and
channel trials placed in a block's schedule."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from symmotor.control.protocol import Block, Protocol
from symmotor.control.training import perpendicular_error
from symmotor.model.fields import channel_field, curl_field
from symmotor.model.params import ArmParams
from symmotor.model.plant import Plant
from symmotor.model.simulate import rms_error

__all__ = ["CHANNEL_K", "CHANNEL_B", "REFERENCE_B_C", "CURL", "paradigm_plant",
           "channel_values", "path_normal", "lateral_force", "ideal_force",
           "adaptation_index", "trial_metrics", "expand", "with_trials", "channel_phase",
           "spaced_positions", "trial_kind", "phase_of"]

#: Channel stiffness [N/m]. The literature uses about 6000 N/m for human subjects who push
#: about 5 N into the wall; this controller pushes about 15 N (20 cm reaches in 1 s,
#: b_c = 40 N s/m), which at 6000 N/m moves the hand 2.5 mm into the wall. 20000 N/m keeps
#: it below 1 mm.
CHANNEL_K = 20000.0
#: Channel damping [N s/m] (150 in the literature). The hand's effective mass along some
#: path normals is only ~0.37 kg, and with 200 N s/m the 5 ms RK4 step of the wall
#: diverges on those reaches; 100 N s/m (damping ratio ~0.6 there) is stable on all.
CHANNEL_B = 100.0
#: Field strength [N s/m] whose ideal compensation the adaptation index refers to.
REFERENCE_B_C = 40.0
#: The curl field's matrix: ``F = b_c CURL xdot`` (counter-clockwise for b_c > 0).
CURL = np.array([[0.0, -1.0], [1.0, 0.0]])


def paradigm_plant(arm=None):
    """The arm in the curl field plus the channel clamp (both off by default).

    Parameters
    ----------
    arm : ArmParams, optional
        The arm (the thesis's by default).
    """
    return Plant(arm=arm or ArmParams(), field=curl_field() + channel_field())


def channel_values(k_channel=CHANNEL_K, b_channel=CHANNEL_B):
    """Field values of a channel trial: the curl field off, the channel on.

    Parameters
    ----------
    k_channel, b_channel : float
        Wall stiffness [N/m] and damping [N s/m].
    """
    return {"b_c": 0.0, "k_channel": float(k_channel), "b_channel": float(b_channel)}


def path_normal(start, goal):
    """Unit normal of the straight path ``start -> goal``, to its left (the channel's and
    :func:`~symmotor.control.training.perpendicular_error`'s convention)."""
    d = np.asarray(goal, float) - np.asarray(start, float)
    return np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-12)


def lateral_force(x, xdot, start, goal, k_channel=CHANNEL_K, b_channel=CHANNEL_B):
    """The force the hand pushes into the channel wall along the path normal [N], per
    sample: ``k d + b d'`` (the wall's force is ``-(k d + b d') n``).

    Parameters
    ----------
    x, xdot : array (N, 2)
        Hand positions and velocities.
    start, goal : (float, float)
        The reach.
    k_channel, b_channel : float
        The channel's stiffness and damping.
    """
    n = path_normal(start, goal)
    d = perpendicular_error(x, start, goal)
    return k_channel * d + b_channel * (np.asarray(xdot, float) @ n)


def ideal_force(xdot, start, goal, b_c=REFERENCE_B_C):
    """The lateral force that cancels the curl field at velocity ``xdot``: the component of
    ``-b_c CURL xdot`` along the path normal [N], per sample.

    Parameters
    ----------
    xdot : array (N, 2)
        Hand velocities.
    start, goal : (float, float)
        The reach.
    b_c : float
        Field strength to be compensated.
    """
    return -b_c * (np.asarray(xdot, float) @ CURL.T) @ path_normal(start, goal)


def adaptation_index(force, ideal):
    """Least-squares slope (through the origin) of the measured lateral ``force`` on the
    ``ideal`` compensating force: 1 for full compensation, 0 for none.

    Parameters
    ----------
    force, ideal : array (N,)
        Per-sample forces of one channel trial.
    """
    force, ideal = np.asarray(force, float).ravel(), np.asarray(ideal, float).ravel()
    den = float(ideal @ ideal)
    if den <= 0:
        raise ValueError("the ideal force is zero: the hand did not move")
    return float(force @ ideal) / den


def trial_metrics(run, start, goal, field, b_c_ref=REFERENCE_B_C):
    """Metrics of one reach.

    Parameters
    ----------
    run : dict
        :meth:`~symmotor.control.controller.Controller.run_move` output.
    start, goal : (float, float)
        The reach.
    field : dict
        The reach's field values (a channel trial has ``k_channel > 0``).
    b_c_ref : float
        Field strength of the adaptation index.

    Returns
    -------
    dict
        ``max_perp_mm`` (signed, positive to the left: the sample of largest |error|),
        ``early_perp_mm`` (mean signed error while the desired hand position is on the
        first half of the path, i.e. up to the desired peak speed: the error the
        feedforward command makes before the within-reach corrections, which in this
        controller include learning every 5 ms, swing the hand back), ``rms_mm``,
        ``lam`` (mean over the reach), ``adaptation_index`` and ``peak_force_N`` (channel
        trials; NaN otherwise).
    """
    perp = perpendicular_error(run["x"], start, goal)
    tot, _ = rms_error(run["x"], run["xd"])
    d = np.asarray(goal, float) - np.asarray(start, float)
    progress = (np.asarray(run["xd"], float) - start) @ d / max(float(d @ d), 1e-24)
    early = perp[progress < 0.5]
    out = {"max_perp_mm": 1e3 * float(perp[np.argmax(np.abs(perp))]),
           "early_perp_mm": 1e3 * float(early.mean()) if early.size else math.nan,
           "rms_mm": 1e3 * tot,
           "lam": run["lam"].mean(axis=0).tolist(), "adaptation_index": math.nan,
           "peak_force_N": math.nan}
    k = float(field.get("k_channel", 0.0))
    if k > 0:
        f = lateral_force(run["x"], run["xdot"], start, goal, k,
                          float(field.get("b_channel", 0.0)))
        out["adaptation_index"] = adaptation_index(f, ideal_force(run["xdot"], start, goal,
                                                                  b_c_ref))
        out["peak_force_N"] = float(f[np.argmax(np.abs(f))])
    return out


def expand(block):
    """Start/goal of every reach of ``block`` in order, array (n, 2, 2)."""
    starts, goals = block.pairs()
    order = block.schedule()
    return np.stack([starts[order], goals[order]], axis=1)


def _piece(block, name, pairs, **changes):
    return replace(block, name=name, reaches=len(pairs), targets=np.asarray(pairs),
                   order="fixed", record_every=1, **changes)


def with_trials(block, trials, channel=None):
    """``block`` with some of its reaches replaced by catch or channel trials.

    Parameters
    ----------
    block : Block
        The host block (its schedule is expanded, so the order of reaches is kept).
    trials : dict
        Reach index (0-based, in the host's schedule) -> ``"catch"`` (the field off,
        ``b_c = 0``), ``"channel"`` (:func:`channel_values`) or a dict of field values.
        The replaced reach keeps its target, learning, gating and cue (no warning); a
        channel trial is marked ``observed=False``.
    channel : dict, optional
        Field values of channel trials (:func:`channel_values` by default).

    Returns
    -------
    Protocol
        Pieces ``<name>.<k>`` of the host between one-reach blocks ``<name>.catch<k>`` /
        ``<name>.channel<k>`` / ``<name>.trial<k>``.
    """
    pairs = expand(block)
    channel = channel_values() if channel is None else dict(channel)
    bad = sorted(i for i in trials if not (isinstance(i, (int, np.integer))
                                           and 0 <= i < len(pairs)))
    if bad:
        raise ValueError(f"trial positions {bad} are outside the block's {len(pairs)} "
                         "reaches")
    blocks, counts, last, piece = [], {}, 0, 0
    for i in sorted(trials):
        kind = trials[i]
        if kind == "catch":
            field, label = {**block.field, "b_c": 0.0}, "catch"
        elif kind == "channel":
            field, label = {**block.field, **channel}, "channel"
        elif isinstance(kind, dict):
            field, label = {**block.field, **kind}, "trial"
        else:
            raise ValueError(f"trial kind must be 'catch', 'channel' or a dict of field "
                             f"values, got {kind!r}")
        if i > last:
            blocks.append(_piece(block, f"{block.name}.{piece}", pairs[last:i]))
            piece += 1
        k = counts.get(label, 0)
        counts[label] = k + 1
        blocks.append(_piece(block, f"{block.name}.{label}{k}", pairs[i:i + 1],
                             field=field, observed=label != "channel"))
        last = i + 1
    if last < len(pairs):
        blocks.append(_piece(block, f"{block.name}.{piece}", pairs[last:]))
    return Protocol(tuple(blocks))


def channel_phase(name, reaches, targets=None, seed=0, cue=0.0, learn=True, channel=None):
    """A run of channel trials (an error-clamp phase): random order in sets of the
    targets, learning and gating on (the clamp leaves no lateral error to learn from),
    marked ``observed=False`` (the wall holds the hand on the path, so the state feedback
    does not measure the perturbation; only strategies that read it act on it).

    Parameters
    ----------
    name : str
        Block name.
    reaches : int
        Number of channel trials (rounded up to whole sets).
    targets : TargetParams or array-like, optional
        As in :class:`~symmotor.control.protocol.Block` (8 centre-out targets).
    seed : int
        Seed of the order.
    cue : float
        Context cue (0: no field announced).
    learn : bool
        Learning (and gating) on.
    channel : dict, optional
        Field values (:func:`channel_values` by default).
    """
    kw = {} if targets is None else {"targets": targets}
    return Block(name, reaches=reaches, field=channel or channel_values(), seed=seed,
                 cue=cue, learn=learn, observed=False, record_every=1, **kw)


def spaced_positions(n_reaches, count, first, seed=0):
    """``count`` reach indices in ``[first, n_reaches)``: the range cut into ``count``
    equal stretches, one index drawn at random inside each (away from the stretch's
    ends when it is long enough, so that no two are adjacent).

    Parameters
    ----------
    n_reaches : int
        Length of the host block.
    count : int
        How many positions.
    first : int
        No position before this reach.
    seed : int
        Seed of the draw.
    """
    if count <= 0:
        return []
    if not 0 <= first < n_reaches or n_reaches - first < count:
        raise ValueError(f"cannot place {count} trials in reaches [{first}, {n_reaches})")
    edges = np.linspace(first, n_reaches, count + 1)
    rng = np.random.default_rng(seed)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        lo, hi = int(math.ceil(a)), int(math.ceil(b))
        if hi - lo > 2:
            lo, hi = lo + 1, hi - 1
        out.append(int(rng.integers(lo, max(hi, lo + 1))))
    return out


def trial_kind(block):
    """``"channel"`` (the channel on), ``"catch"`` (a block named ``<phase>.catch<k>``) or
    ``"field"``."""
    if float(block.field.get("k_channel", 0.0)) > 0:
        return "channel"
    tail = block.name.rsplit(".", 1)[-1] if "." in block.name else ""
    return "catch" if tail.startswith("catch") else "field"


def phase_of(block):
    """The phase a block belongs to: its name up to the first ``.``."""
    return block.name.split(".", 1)[0]
