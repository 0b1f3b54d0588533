"""The sweep's plan: sections, seeds and grid parsed and checked (:class:`SweepPlan`,
:func:`parse_sweep`), and each job's fingerprint."""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from symmotor.reproduce.report import PlanError, check_plan

__all__ = ["SweepPlan", "parse_seeds", "parse_grid", "parse_sweep", "fingerprint"]


def _one_line(text):
    return " ".join(str(text).split())


def _point_label(point):
    return ", ".join(f"{k}={v}" for k, v in point.items()) or "(no grid)"


@dataclass(frozen=True)
class SweepPlan:
    """A checked sweep: sections, seeds, grid, fixed options.

    Parameters
    ----------
    sections : tuple of str
        Sections in run order.
    seeds : tuple of int
        Seeds, in the order given.
    grid : tuple of (str, tuple of str)
        Grid keys with their values (strings, as given to ``--set``).
    options : dict
        Options fixed for every job (``--set``).
    quick : bool
        ``--quick`` for every job.
    imports : tuple of str
        Modules imported before the sections run (they may register sections).
    """

    sections: tuple
    seeds: tuple
    grid: tuple = ()
    options: dict = field(default_factory=dict)
    quick: bool = False
    imports: tuple = ()

    def points(self):
        """Every grid point as ``{key: value}`` (one empty point without a grid), in
        row-major order of the grid."""
        import itertools
        keys = [k for k, _ in self.grid]
        return [dict(zip(keys, combo))
                for combo in itertools.product(*(vals for _, vals in self.grid))]

    def jobs(self, out, version=None, shared=None):
        """The job specifications: grid point by grid point, seed by seed.

        Parameters
        ----------
        out : path
            Sweep folder.
        version : str, optional
            Package version in the fingerprint (default: this one).
        shared : path, optional
            Folder of the per-seed models and checkpoints (default ``out/shared``); not
            part of the fingerprint.
        """
        version = _version() if version is None else version
        out = Path(out).resolve()
        root = out / "shared" if shared is None else Path(shared).resolve()
        specs = []
        for point in self.points():
            options = {**self.options, **point}
            for seed in self.seeds:
                fp = fingerprint(self.sections, seed, options, self.quick, version)
                where = root / (f"seed-{seed}" + ("-quick" if self.quick else ""))
                specs.append({"fingerprint": fp, "sections": list(self.sections),
                              "seed": seed, "point": dict(point), "options": options,
                              "quick": self.quick, "version": version,
                              "imports": list(self.imports),
                              "job_dir": str(out / "jobs" / fp), "shared_dir": str(where)})
        return specs

    def to_json(self):
        """The plan as a JSON-serialisable dict."""
        return {"sections": list(self.sections), "seeds": list(self.seeds),
                "grid": {k: list(v) for k, v in self.grid}, "options": dict(self.options),
                "quick": self.quick, "imports": list(self.imports)}


def _version():
    import symmotor
    return symmotor.__version__


def parse_seeds(text):
    """Seeds from ``"0-19"``, ``"3"`` or ``"0,2,5-7"`` (ranges inclusive), in order,
    without repeats.

    Parameters
    ----------
    text : str
        The ``--seeds`` value.

    Examples
    --------
    >>> parse_seeds("0-2,5,1")
    (0, 1, 2, 5)
    """
    seeds = []
    for token in str(text).split(","):
        token = token.strip()
        m = re.fullmatch(r"(-?\d+)(?:\s*-\s*(-?\d+))?", token)
        if not m:
            raise PlanError(f"--seeds {text!r}: {token!r} is not a seed N or a range A-B", text)
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise PlanError(f"--seeds {text!r}: empty range {token!r}", text)
        seeds += range(lo, hi + 1)
    return tuple(dict.fromkeys(seeds))


def parse_grid(items):
    """Grid axes from ``KEY=V1,V2,...`` items.

    Parameters
    ----------
    items : list of str
        ``--grid`` values.

    Returns
    -------
    tuple of (str, tuple of str)
    """
    grid = {}
    for item in items or ():
        key, sep, values = item.partition("=")
        key = key.strip()
        vals = [v.strip() for v in values.split(",")]
        if not sep or not key:
            raise PlanError(f"--grid {item!r}: expected KEY=V1,V2,...", item)
        if "" in vals:
            raise PlanError(f"--grid {item!r}: empty value", item)
        if key in grid:
            raise PlanError(f"--grid {item!r}: key {key!r} is already a grid key", item)
        if len(set(vals)) != len(vals):
            raise PlanError(f"--grid {item!r}: a value is repeated", item)
        numbers = _as_numbers(vals)
        if numbers is not None and len(set(numbers)) != len(numbers):
            raise PlanError(f"--grid {item!r}: two values are the same number", item)
        grid[key] = tuple(vals)
    return tuple(grid.items())


def _as_numbers(values):
    """The values as floats when every one is a finite number, else None."""
    try:
        nums = [float(v) for v in values]
    except (TypeError, ValueError):
        return None
    return nums if all(math.isfinite(x) for x in nums) else None


def parse_sweep(sections, seeds, grid_items=(), options=None, registry=None, quick=False,
                imports=()):
    """Check a sweep before anything runs: sections, seeds, every grid value, fixed options.

    Parameters
    ----------
    sections : str or list of str
        Section names (a string is split at commas).
    seeds : str
        ``--seeds`` text (:func:`parse_seeds`).
    grid_items : list of str
        ``--grid KEY=V1,V2`` items (:func:`parse_grid`).
    options : dict, optional
        ``--set`` options fixed for every job, key -> value (str).
    registry : dict, optional
        Section name -> :class:`~symmotor.reproduce.report.Section` (default: the
        registered sections).
    quick : bool
        ``--quick``.
    imports : list of str
        Modules the workers import first.

    Returns
    -------
    SweepPlan

    Raises
    ------
    symmotor.reproduce.report.PlanError
        One line naming the offending item.
    """
    from symmotor.reproduce.report import SECTIONS
    registry = SECTIONS if registry is None else registry
    names = sections.split(",") if isinstance(sections, str) else list(sections)
    names = [n.strip() for n in names]
    if not any(names):
        raise PlanError("sweep: no section given", "")
    if "" in names:
        raise PlanError(f"sections {','.join(names)!r}: no section named '' (empty name)", "")
    options = {str(k): str(v) for k, v in (options or {}).items()}
    try:
        names = check_plan(names, options, registry)
    except PlanError as exc:
        msg = str(exc)
        raise PlanError(msg if msg.startswith("--") else f"sections: {msg}", exc.token) from None
    grid = parse_grid(grid_items)
    for key, values in grid:
        if key in options:
            raise PlanError(f"--grid {key}=...: key {key!r} is also given with --set", key)
        for value in values:
            try:
                check_plan(names, {**options, key: value}, registry)
            except PlanError as exc:
                msg = str(exc).replace("--set key", "key", 1)
                raise PlanError(f"--grid {key}={','.join(values)}: {msg}", key) from None
    return SweepPlan(tuple(names), parse_seeds(seeds), grid, options, bool(quick),
                     tuple(imports or ()))


def fingerprint(sections, seed, options, quick, version):
    """The job's identity: a hash of its sections, seed, options, quick flag and package
    version (16 hex digits).

    Parameters
    ----------
    sections : list of str
        Sections (order does not matter).
    seed : int
        Seed.
    options : dict
        Every ``--set`` option of the job (fixed and grid).
    quick : bool
        Quick flag.
    version : str
        Package version.
    """
    key = json.dumps({"sections": sorted(sections), "seed": int(seed),
                      "options": {str(k): str(v) for k, v in sorted(options.items())},
                      "quick": bool(quick), "version": str(version)}, sort_keys=True)
    return hashlib.sha256(key.encode()).hexdigest()[:16]
