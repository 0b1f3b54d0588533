"""Protocols: schedules of reaches made of blocks (section 7.5 and beyond).

A :class:`Block` is a run of reaches under one condition: the field's parameter values,
the targets (a centre-out set of any size, goals from a common start, or explicit
start/goal pairs), the number of reaches and their order (seeded random in sets of the
target count, or fixed), learning and gating on or off, and a context cue. A
:class:`Protocol` is a sequence of blocks. Catch trials (the field switched off for one
reach) and channel trials (the plant's channel clamp switched on) are blocks of one
reach with other field values: trial types follow from the plant.

Recipe
------
1. ``Block("adapt", reaches=160, field={"b_c": 40.0})`` - eight centre-out targets,
   random order in sets of eight, learning and gating on.
2. ``Block("probe", reaches=3, targets=TargetParams(n=3), order="fixed", learn=False)``.
3. ``Protocol([baseline, adapt, washout])`` or ``baseline + adapt + washout``.
4. :func:`symmotor.control.training.train` runs it with per-block checkpoints.

Examples
--------
>>> from symmotor.model.params import TargetParams
>>> b = Block("three", reaches=7, targets=TargetParams(n=3), seed=1)
>>> b.n_targets, b.n_sets, len(b.schedule())
(3, 3, 9)
>>> p = b + Block("probe", reaches=1, field={"b_c": 0.0}, learn=False)
>>> [blk.name for blk in p.blocks]
['three', 'probe']
"""
from __future__ import annotations

from dataclasses import dataclass, field as dc_field

import numpy as np

from symmotor.model.params import TargetParams, check_finite
from symmotor.model.trajectory import target_order, targets as centre_out

__all__ = ["Block", "Protocol", "ORDERS", "reach_pairs"]

#: Orders of reaches within a block.
ORDERS = ("random", "fixed")


def reach_pairs(spec, center=(0.0, 0.35)):
    """``(starts, goals)``, each (n, 2), from a target specification: a
    :class:`TargetParams` (from its centre), goals (n, 2) from ``center``, or start/goal
    pairs (n, 2, 2)."""
    if isinstance(spec, TargetParams):
        goals = centre_out(spec)
        return np.tile(np.asarray(spec.center, float), (len(goals), 1)), goals
    arr = check_finite("targets", spec)
    if arr.ndim == 2 and arr.shape[1] == 2 and len(arr) >= 1:
        return np.tile(np.asarray(center, float), (len(arr), 1)), arr
    if arr.ndim == 3 and arr.shape[1:] == (2, 2) and len(arr) >= 1:
        return arr[:, 0, :].copy(), arr[:, 1, :].copy()
    raise ValueError("targets must be a TargetParams, goals of shape (n, 2) or start/goal "
                     f"pairs of shape (n, 2, 2) with n >= 1, got shape {arr.shape}")


@dataclass(frozen=True)
class Block:
    """A run of reaches under one condition.

    Parameters
    ----------
    name : str
        Block name (checkpoint file stem, progress label).
    reaches : int
        Number of reaches (>= 1). With ``order="random"`` it is rounded up to whole sets
        of the target count (section 7.5).
    field : dict
        Field parameter values by name (the plant field's defaults for the others).
    targets : TargetParams or array-like
        Centre-out targets (8 by default), goals ``(n, 2)`` reached from ``center``, or
        start/goal pairs ``(n, 2, 2)``.
    center : (float, float)
        Start of every reach when ``targets`` is an array of goals.
    order : {"random", "fixed"}
        Random permutations of the targets in sets of ``n`` from ``seed``, or the targets
        in turn.
    seed : int
        Seed of the random order.
    learn : bool
        Weight learning on.
    gate : bool, optional
        Responsibility dynamics on (default: as ``learn``).
    cue : float
        Context cue presented to cued gating strategies (0: no cue).
    observed : bool
        Whether the hand's state feedback measures the perturbation: False on error-clamp
        (channel) trials, where the wall holds the hand on the path. Only strategies that
        read it act on it (:attr:`Strategy.reads_observed
        <symmotor.control.gating.Strategy>`).
    record_every : int
        Record the position error and paths of every ``record_every``-th set (4 in
        section 7.5.1; 1 records every set).
    """

    name: str
    reaches: int
    field: dict = dc_field(default_factory=dict)
    targets: object = dc_field(default_factory=TargetParams)
    center: tuple = (0.0, 0.35)
    order: str = "random"
    seed: int = 0
    learn: bool = True
    gate: bool | None = None
    cue: float = 0.0
    observed: bool = True
    record_every: int = 4

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ValueError(f"block name must be a non-empty string without '/', got "
                             f"{self.name!r}")
        for key in ("reaches", "record_every"):
            v = getattr(self, key)
            if isinstance(v, bool) or int(v) != v or v < 1:
                raise ValueError(f"{key} must be an integer >= 1, got {v!r}")
            object.__setattr__(self, key, int(v))
        if self.order not in ORDERS:
            raise ValueError(f"order must be one of {ORDERS}, got {self.order!r}")
        if not isinstance(self.field, dict):
            raise ValueError(f"field must be a dict of parameter values, got {self.field!r}")
        object.__setattr__(self, "field", {str(k): float(check_finite(f"field[{k!r}]", v))
                                           for k, v in self.field.items()})
        c = check_finite("center", self.center)
        if c.shape != (2,):
            raise ValueError(f"center must be a pair (x, y), got {self.center!r}")
        object.__setattr__(self, "center", (float(c[0]), float(c[1])))
        if not isinstance(self.targets, TargetParams):
            arr = np.array(self.targets, dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, "targets", arr)
        reach_pairs(self.targets, self.center)  # validates the shape
        check_finite("cue", self.cue)
        if not isinstance(self.observed, (bool, np.bool_)):
            raise ValueError(f"observed must be True or False, got {self.observed!r}")
        object.__setattr__(self, "observed", bool(self.observed))

    def pairs(self):
        """``(starts, goals)``: start and goal of each target, arrays (n, 2)."""
        return reach_pairs(self.targets, self.center)

    @property
    def n_targets(self):
        """Number of targets."""
        return len(self.pairs()[1])

    @property
    def n_sets(self):
        """Number of sets of ``n_targets`` reaches (the last may be partial when the order
        is fixed)."""
        return -(-self.reaches // self.n_targets)

    def schedule(self):
        """Target index of every reach, in order."""
        n = self.n_targets
        if self.order == "random":
            return target_order(self.n_sets, self.seed, n)
        return np.arange(self.reaches) % n

    def describe(self):
        """A JSON-safe description (fingerprints, checkpoint metadata); ``observed`` only
        when False, so that the fingerprints of blocks made before it existed stand."""
        t = self.targets
        unobserved = {} if self.observed else {"observed": False}
        return {"name": self.name, "reaches": self.reaches, "field": self.field,
                "targets": repr(t) if isinstance(t, TargetParams) else t.tolist(),
                "center": self.center, "order": self.order, "seed": self.seed,
                "learn": self.learn, "gate": self.gate, "cue": self.cue, **unobserved,
                "record_every": self.record_every}

    def __add__(self, other):
        return Protocol((self,)) + other


@dataclass(frozen=True)
class Protocol:
    """A sequence of :class:`Block` s.

    Parameters
    ----------
    blocks : sequence of Block
        In the order they are run; names must be distinct.
    """

    blocks: tuple

    def __post_init__(self):
        blocks = tuple(self.blocks)
        if not blocks or not all(isinstance(b, Block) for b in blocks):
            raise ValueError("a protocol needs one or more Block instances, got "
                             f"{self.blocks!r}")
        names = [b.name for b in blocks]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"block names must be distinct; repeated: {dup}")
        object.__setattr__(self, "blocks", blocks)

    def __add__(self, other):
        if isinstance(other, Block):
            other = Protocol((other,))
        if not isinstance(other, Protocol):
            return NotImplemented
        return Protocol(self.blocks + other.blocks)

    def __len__(self):
        return len(self.blocks)

    @property
    def reaches(self):
        """Total number of reaches (random blocks rounded up to whole sets)."""
        return sum(len(b.schedule()) for b in self.blocks)
