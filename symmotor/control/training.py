"""Training and validation on protocols (section 7.5), with per-block checkpoints.

:func:`train` runs a :class:`~symmotor.control.protocol.Protocol` (or one
:class:`~symmotor.control.protocol.Block`) on a controller, set by set: a set is one pass
over the block's targets, every ``record_every``-th set is recorded as the thesis did
(position error, paths), and every reach leaves a trial record (target, RMS error,
signed maximum perpendicular error, mean responsibilities). :func:`validate` reaches
every target once with learning frozen.

Checkpoints: with ``checkpoint=DIR`` each block has its own file
``DIR/<block>-<fingerprint>.npz``, written atomically after every set. The fingerprint
chains everything that determines the run up to that block - the blocks before it, the
controller's constants, strategy, plant and move, the step's equations (its serialised
CasADi Function) and the starting state - so a run with other settings uses another
file, a finished block is loaded instead of retrained, an interrupted one resumes from
its last set with the same result, and a damaged file is reported by path, set aside
(``.bad``) and retrained. A checkpoint holds the state, the history and the modules' domain
statistics, with a checksum (:meth:`~symmotor.control.state.ControllerState.save`).
Processes that need the same block at once (sections run side by side, a sweep's jobs
sharing a folder) train it once: a lock file ``.<block>-<fingerprint>.lock`` beside it
makes the others wait and then load it.

Domain statistics: :func:`train` counts the modules' network inputs outside their domains
(each net's :class:`~symmotor.networks.rbf.DomainStats`) over the learning reaches of this
training run: the counts start at zero, are stored in every checkpoint and restored on
resume or load, so a fresh, a resumed and a loaded run report the same fraction.
:func:`validate` leaves them (and the rest of the controller) as they were.

Examples
--------
>>> from symmotor.control.protocol import Block
>>> from symmotor.model.params import TargetParams
>>> from symmotor.recipes import empty_module
>>> from symmotor.control.controller import Controller
>>> ctrl = Controller([empty_module(2, 2)], strategy="fixed", lam=[1.0])
>>> hist = train(ctrl, Block("demo", reaches=3, targets=TargetParams(n=3),
...                          record_every=1))
>>> hist["sets_done"], len(hist["trials"]["target"])
(1, 3)
>>> sorted(validate(ctrl, targets=TargetParams(n=3))["rms_mm"])
['total', 'x', 'y']
"""
from __future__ import annotations

import contextlib
import copy
import dataclasses
import hashlib
import sys
import warnings
from pathlib import Path

import numpy as np

from symmotor.control.controller import Controller
from symmotor.control.protocol import Block, Protocol
from symmotor.control.state import ControllerState
from symmotor.model.params import TargetParams
from symmotor.model.simulate import rms_error
from symmotor.networks.rbf import DomainStats
from symmotor.kernel.build import kernel_mode
from symmotor.util.events import event
from symmotor.util.io import file_lock

__all__ = ["train", "validate", "checkpoint_fingerprint", "perpendicular_error",
           "TrainingWarning", "WARN_LIMITS"]

#: Limits past which :func:`train` warns (once per block and kind): the largest hand
#: acceleration of a set [m/s^2] (a 10 cm minimum-jerk reach of 1 s peaks at 0.6, the
#: oscillating reaches of task 1's poor regime at 26-36), a module's variance sigma^2 at
#: the end of a block [m^2/s^4] (the thesis ends at 0.3-0.7), and the fraction of a net's
#: inputs outside its domain over the training run so far.
WARN_LIMITS = {"hand_acc": 100.0, "sig2": 10.0, "fraction_outside": 0.05}


class TrainingWarning(UserWarning):
    """Training went where its numbers stop meaning what they should (:data:`WARN_LIMITS`)."""


def perpendicular_error(x, start, goal):
    """Signed distance of each hand position in ``x`` (N, 2) from the straight line
    ``start -> goal`` [m]; positive to the left of the direction of motion."""
    d = np.asarray(goal, float) - np.asarray(start, float)
    rel = np.asarray(x, float) - np.asarray(start, float)
    return (d[0] * rel[:, 1] - d[1] * rel[:, 0]) / max(np.linalg.norm(d), 1e-12)


#: :class:`~symmotor.control.controller.ControllerParams` fields added after checkpoints
#: were first written, with the value they had implicitly before: at that value a field
#: stays out of the fingerprint (the checkpoints made before it existed remain valid),
#: at any other it enters by name and value.
_LATER_PARAMS = {"id_velocity": "measured"}
_NOT = object()


class _ParamsKey:
    """``repr`` of the controller's constants as they enter the fingerprint: the
    dataclass's own repr without the fields of :data:`_LATER_PARAMS` at their old value."""

    def __init__(self, params):
        self.params = params

    def __repr__(self):
        p = self.params
        kept = [f"{f.name}={getattr(p, f.name)!r}" for f in dataclasses.fields(p)
                if f.repr and _LATER_PARAMS.get(f.name, _NOT) != getattr(p, f.name)]
        return f"{type(p).__qualname__}({', '.join(kept)})"


def checkpoint_fingerprint(ctrl: Controller, block: Block, previous=""):
    """Hash of everything that determines training ``block`` on ``ctrl`` from its present
    state, chained to the fingerprint ``previous`` of the blocks before it.

    Every constant of ``ctrl.params`` enters (a field added later, such as
    ``id_velocity``, only away from the value it had before it existed, so older
    checkpoints of that setting stay valid), with the strategy, move, plant, the step's
    serialised equations, the kernel mode, the state and the kinematic weights.

    Examples
    --------
    >>> from symmotor.control.controller import ControllerParams
    >>> from symmotor.control.protocol import Block
    >>> from symmotor.recipes import empty_module
    >>> make = lambda v: Controller([empty_module(2, 2)], strategy="fixed", lam=[1.0],
    ...                             params=ControllerParams(id_velocity=v))
    >>> blk = Block("demo", reaches=8)
    >>> a, b = (checkpoint_fingerprint(make(v), blk) for v in ("measured", "desired"))
    >>> a != b, len(a)
    (True, 16)
    """
    h = hashlib.sha256(previous.encode())
    h.update(repr((block.describe(), _ParamsKey(ctrl.params), repr(ctrl.strategy),
                   ctrl.move, ctrl.plant)).encode())
    h.update(ctrl.step_function().serialize().encode())
    if kernel_mode() != "reference":  # its low bits differ: another file
        h.update(f"kernel={kernel_mode()}".encode())
    ctrl.state.digest(h)
    if ctrl.ik is not None:
        h.update(np.ascontiguousarray(ctrl.ik.W).tobytes())
    return h.hexdigest()[:16]


def _empty_history():
    return {"recorded": [], "lambda_history": [], "sets_done": 0, "sim_s": 0.0,
            "paths": None, "complete": False,
            "trials": {"target": [], "rms_mm": [], "max_perp_mm": [], "lam": []}}


def _nets(ctrl):
    """``{name: net}`` of the modules' networks (``fd0``, ``id0``, ...)."""
    return {f"{kind}{i}": getattr(m, kind) for i, m in enumerate(ctrl.modules)
            for kind in ("fd", "id")}


def _domain_stats(ctrl):
    return {k: net.stats.to_dict() for k, net in _nets(ctrl).items()}


def _resume(ctrl, path, fp, progress):
    """The stored history if ``path`` holds a valid checkpoint of ``fp`` (and the state
    and domain statistics loaded into ``ctrl``); None otherwise. A damaged file is set
    aside with a message."""
    if path is None or not path.exists():
        return None
    try:
        state, meta = ControllerState.load(path)
        if meta.get("fingerprint") != fp:
            raise ValueError(f"{path}: fingerprint {meta.get('fingerprint')} != {fp}")
        hist, stored = meta["history"], meta["domain_stats"]
        nets = _nets(ctrl)
        if not isinstance(stored, dict) or sorted(stored) != sorted(nets):
            raise ValueError(f"{path}: domain statistics for {sorted(stored)}, the "
                             f"controller has {sorted(nets)}")
        stats = {k: DomainStats.from_dict(stored[k]) for k in nets}
        if not isinstance(hist, dict) or not isinstance(hist.get("sets_done"), int):
            raise ValueError(f"{path}: history without sets_done")
        ctrl.state = state
    except (ValueError, KeyError, TypeError) as exc:
        bad = path.with_suffix(".bad")
        with contextlib.suppress(FileNotFoundError):  # another process set it aside
            path.replace(bad)
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if not msg.startswith(str(path)):
            msg = f"{path}: {type(exc).__name__} {msg}"
        print(f"symmotor: damaged checkpoint set aside as {bad} and retrained: {msg}",
              file=sys.stderr)
        return None
    for k, net in nets.items():
        net.stats = stats[k]
    return hist


def _block_lock(path):
    """The lock of one block's checkpoint (``.<name>.lock`` beside it): a process that
    needs a block another process is training waits for it and then loads it."""
    if path is None:
        return contextlib.nullcontext()
    return file_lock(path.with_name(f".{path.stem}.lock"))


def _warn(hist, block, k, kind, value, what):
    """Record (in ``hist["warnings"]``) and emit a :class:`TrainingWarning`, once per block
    and kind."""
    seen = hist.setdefault("warnings", [])
    if any(w["kind"] == kind for w in seen):
        return
    limit = WARN_LIMITS[kind]
    seen.append({"block": block.name, "set": k, "kind": kind, "value": float(value),
                 "limit": limit})
    warnings.warn(f"block {block.name!r}, set {k}: {what} > {limit:g} "
                  f"(symmotor.control.training.WARN_LIMITS[{kind!r}]); "
                  f"symmotor.tune_step_sizes(ctrl, protocol) finds step sizes that learn",
                  TrainingWarning, stacklevel=4)


def _warn_at_end(ctrl, hist, block, k):
    sig2 = float(np.max(ctrl.sig2))
    if sig2 > WARN_LIMITS["sig2"]:
        _warn(hist, block, k, "sig2", sig2, f"variance sigma^2 {sig2:.3g} m^2/s^4")
    stats = {name: net.stats.fraction_outside for name, net in _nets(ctrl).items()}
    name = max(stats, key=stats.get)
    if stats[name] > WARN_LIMITS["fraction_outside"]:
        _warn(hist, block, k, "fraction_outside", stats[name],
              f"{100 * stats[name]:.3g} % of net {name}'s inputs outside its domain")


def _train_block(ctrl, block, path, fp, progress, budget, on_set=None, monitor=None):
    """Train one block (resuming from ``path``); returns ``(history, sets_run)``."""
    hist = _resume(ctrl, path, fp, progress) or _empty_history()
    starts, goals = block.pairs()
    order = block.schedule()
    n = block.n_targets
    sets = range(hist["sets_done"], block.n_sets)
    if budget is not None:
        sets = sets[:budget]
    it = progress(sets, len(sets), block.name) if (progress and len(sets)) else sets
    trials = hist["trials"]
    for k in it:
        rec = (k + 1) % block.record_every == 0
        xs, xds, lams, acc = [], [], [], 0.0
        chosen = order[n * k: n * k + n]
        for j in chosen:
            r = ctrl.run_move(starts[j], goals[j], field=block.field, learn=block.learn,
                              gate=block.gate, cue=block.cue, observed=block.observed)
            lam = r["lam"].mean(axis=0)
            lams.append(lam)
            acc = max(acc, float(np.max(np.linalg.norm(r["xdd"], axis=-1))))
            perp = perpendicular_error(r["x"], starts[j], goals[j])
            tot, _ = rms_error(r["x"], r["xd"])
            trials["target"].append(int(j))
            trials["rms_mm"].append(1e3 * tot)
            trials["max_perp_mm"].append(1e3 * float(perp[np.argmax(np.abs(perp))]))
            trials["lam"].append(lam.tolist())
            flag = None if monitor is None else monitor(ctrl, starts[j], goals[j],
                                                        block.field, k)
            if flag is not None:
                flag = {"block": block.name, "set": k, "target": int(j), **flag}
                hist.setdefault("flags", []).append(flag)
                print(f"symmotor: {block.name}, set {k}, target {int(j)}: "
                      f"{flag.get('message', flag)}", file=sys.stderr, flush=True)
            if rec:
                xs.append(r["x"]), xds.append(r["xd"])
        hist["sim_s"] += len(chosen) * ctrl.move.sim_time
        hist["lambda_history"].append(np.mean(lams, axis=0).tolist())
        if rec:
            tot, ax = rms_error(np.stack(xs), np.stack(xds))
            hist["recorded"].append([k, tot, float(ax[0]), float(ax[1])])
            hist["paths"] = {"x": np.stack(xs).tolist(), "xd": np.stack(xds).tolist(),
                             "order": chosen.tolist()}
        hist["sets_done"] = k + 1
        hist["complete"] = hist["sets_done"] == block.n_sets
        if block.learn and acc > WARN_LIMITS["hand_acc"]:
            _warn(hist, block, k, "hand_acc", acc, f"hand acceleration {acc:.3g} m/s^2")
        if block.learn and hist["complete"]:
            _warn_at_end(ctrl, hist, block, k)
        if path is not None:
            ctrl.state.save(path, history=hist, block=block.describe(), fingerprint=fp,
                            domain_stats=_domain_stats(ctrl))
        event(f"set {k + 1} of {block.name} {'trained' if path is None else 'written'}")
        if on_set is not None:
            on_set(ctrl, block, k)
    return hist, len(sets)


def train(ctrl: Controller, protocol, checkpoint=None, progress=None, stop_after_sets=None,
          on_set=None, monitor=None):
    """Train ``ctrl`` on ``protocol``; returns the history of each block.

    Parameters
    ----------
    ctrl : Controller
        Trained in place.
    protocol : Protocol or Block
        The schedule.
    checkpoint : path, optional
        Folder of per-block checkpoints (see the module docstring).
    progress : callable, optional
        ``progress(iterable, total, label)`` wrapper that reports on stderr.
    stop_after_sets : int, optional
        Stop after this many sets in this call (simulates an interruption).
    on_set : callable, optional
        ``on_set(ctrl, block, k)`` after set ``k`` (0-based) of ``block`` is trained (and
        checkpointed); it must leave ``ctrl`` as it found it (:func:`validate` does).
        Not called for sets loaded from a checkpoint.
    monitor : callable, optional
        ``monitor(ctrl, start, goal, field, set_index)`` after every reach; a
        dict it returns is a flag: recorded in the block's ``flags`` with ``block``,
        ``set`` and ``target`` (0-based, as in ``trials``) and printed on stderr (its
        ``message``). :class:`symmotor.analysis.reach.ReachMonitor` flags a reach whose
        learned loop is unstable.

    Returns
    -------
    list of dict, or dict for a single Block
        Per block: ``recorded`` (set index, RMS total, x, y [m]) of the recorded sets;
        ``lambda_history`` (mean lambda per set); ``trials`` (per reach: ``target``,
        ``rms_mm``, ``max_perp_mm``, ``lam``); ``sets_done``; ``complete``; ``sim_s``;
        ``paths`` of the last recorded set; ``flags`` of the monitor and ``warnings``
        (block, set, kind, value, limit: :data:`WARN_LIMITS`), each only if any.

    Warns
    -----
    TrainingWarning
        Once per learning block and kind, when a set's largest hand acceleration, a
        module's variance at the end of the block, or a net's fraction of inputs outside
        its domain passes :data:`WARN_LIMITS` (recorded in the history too).

    Notes
    -----
    The modules' domain statistics (``net.stats``) are reset at the start and then count
    this run's reaches (restored from checkpoints on resume or load). Every set trained is
    an event ``set K of BLOCK written`` (``trained`` without checkpoints) of
    :mod:`symmotor.util.events`.
    """
    single = isinstance(protocol, Block)
    blocks = (protocol,) if single else Protocol(getattr(protocol, "blocks", protocol)).blocks
    folder = None if checkpoint is None else Path(checkpoint)
    if folder is not None and folder.suffix == ".npz":
        raise ValueError(f"checkpoint must be a folder (one file per block), got {folder}")
    for block in blocks:   # the whole plan is checked before any block trains
        try:
            ctrl.plant.values(**block.field)
        except ValueError as exc:
            raise ValueError(f"block {block.name!r}: {exc}") from None
    out, fp, budget = [], "", stop_after_sets
    for net in _nets(ctrl).values():   # counts of this training run (module docstring)
        net.stats = DomainStats()
    for block in blocks:
        fp = checkpoint_fingerprint(ctrl, block, fp)
        path = None if folder is None else folder / f"{block.name}-{fp}.npz"
        if budget is not None and budget <= 0:
            hist = _resume(ctrl, path, fp, progress) or _empty_history()
        else:
            with _block_lock(path):
                hist, ran = _train_block(ctrl, block, path, fp, progress, budget, on_set,
                                         monitor)
            budget = None if budget is None else budget - ran
        out.append(hist)
        if not hist["complete"]:
            break
    return out[0] if single else out


def validate(ctrl: Controller, block: Block | None = None, *, field=None, targets=None,
             only=None, gate=False, cue=0.0, center=(0.0, 0.35)):
    """One reach to every target with learning frozen; RMS position error.

    Parameters
    ----------
    ctrl : Controller
        Left unchanged (state and the nets' domain statistics).
    block : Block, optional
        Take the field, targets, gating and cue from a block (the keywords below are then
        not allowed).
    field : dict, optional
        Field parameter values of the validation context.
    targets : TargetParams or array-like, optional
        As in :class:`~symmotor.control.protocol.Block` (8 centre-out targets by default).
    only : int, optional
        Validate module ``only`` alone (its lambda set to 1, the others 0).
    gate : bool
        Let the responsibilities evolve during validation (weights stay frozen); the
        controller's state is restored afterwards.
    cue : float
        Context cue for cued strategies.
    center : (float, float)
        Start of every reach when ``targets`` is an array of goals.

    Returns
    -------
    dict
        ``rms_mm`` {total, x, y}; ``fd_rms_acc`` {x, y}: RMS of the blended forward
        estimate's error [m/s^2]; ``lambda_mean``; the paths ``x``, ``xd``; ``moves``,
        the per-step records of each reach (as :meth:`Controller.run_move
        <symmotor.control.controller.Controller.run_move>` returns them).
    """
    if block is None:
        block = Block("validation", reaches=1, field=field or {},
                      targets=TargetParams() if targets is None else targets,
                      center=center, gate=gate, cue=cue)
    elif field is not None or targets is not None:
        raise ValueError("validate: give a block or field/targets, not both")
    starts, goals = block.pairs()
    saved = ctrl.state
    nets = [*_nets(ctrl).values(), *([ctrl.ik] if ctrl.ik is not None else [])]
    saved_stats = [copy.deepcopy(net.stats) for net in nets]
    if only is not None:
        if not 0 <= int(only) < ctrl.n:
            raise ValueError(f"only must be a module index in [0, {ctrl.n - 1}], got {only}")
        ctrl.lam = np.eye(ctrl.n)[int(only)]
    try:
        runs = [ctrl.run_move(a, g, field=block.field, learn=False, gate=bool(block.gate),
                              cue=block.cue) for a, g in zip(starts, goals)]
    finally:   # validation reaches are not training: state and counts as they were
        ctrl.state = saved
        for net, st in zip(nets, saved_stats):
            net.stats = st
    x = np.stack([r["x"] for r in runs])
    xd = np.stack([r["xd"] for r in runs])
    tot, ax = rms_error(x, xd)
    _, fd_ax = rms_error(np.stack([r["xdd_hat"] for r in runs]),
                         np.stack([r["xdd"] for r in runs]))
    lam_mean = np.mean(np.concatenate([r["lam"] for r in runs]), axis=0)
    return {"rms_mm": {"total": 1e3 * tot, "x": float(1e3 * ax[0]), "y": float(1e3 * ax[1])},
            "fd_rms_acc": {"x": float(fd_ax[0]), "y": float(fd_ax[1])},
            "lambda_mean": lam_mean.tolist(), "x": x, "xd": xd, "moves": runs}
