"""The sweep's store: the jobs' JSON flattened into an xarray Dataset over ``seed`` and
the grid keys, written to and read from ``sweep.zarr``."""
from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

from symmotor.reproduce.sweep.plan import _as_numbers, _version

__all__ = ["flatten", "build_dataset", "write_store", "load_store", "MAX_LIST"]

#: Lists of at most this many entries are stored element by element (``path.0``, ...).
MAX_LIST = 8

#: Job status values in the store.
STATUSES = ("ok", "failed", "pending")


def flatten(obj, prefix=""):
    """Leaves of a JSON value as ``{path: value}``: numbers (bools as 0/1 with their kind),
    strings and ``None``; lists of up to :data:`MAX_LIST` entries by index, longer ones
    left out.

    Parameters
    ----------
    obj : object
        Parsed JSON.
    prefix : str
        Path of ``obj``.

    Examples
    --------
    >>> flatten({"a": {"b": 1.5, "c": [1, 2]}, "d": "x", "e": list(range(20))})
    {'a.b': 1.5, 'a.c.0': 1, 'a.c.1': 2, 'd': 'x'}
    """
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, (list, tuple)):
        if len(obj) <= MAX_LIST:
            for i, v in enumerate(obj):
                out.update(flatten(v, f"{prefix}.{i}" if prefix else str(i)))
    elif obj is None or isinstance(obj, (bool, int, float, str)):
        if prefix:
            out[prefix] = obj
    return out


def _grid_coord(values):
    nums = _as_numbers(values)
    return nums if nums is not None else list(values)


def build_dataset(plan, specs, records):
    """The sweep's Dataset from the job records so far.

    Parameters
    ----------
    plan : SweepPlan
        The plan (dimensions and coordinates).
    specs : list of dict
        Its jobs (:meth:`SweepPlan.jobs`).
    records : dict
        Fingerprint -> record of a finished job (with ``results``); jobs without one are
        ``pending``.

    Returns
    -------
    xarray.Dataset
    """
    import numpy as np
    import xarray as xr
    dims = ("seed", *(k for k, _ in plan.grid))
    shape = (len(plan.seeds), *(len(v) for _, v in plan.grid))
    seed_index = {s: i for i, s in enumerate(plan.seeds)}
    value_index = [{v: i for i, v in enumerate(vals)} for _, vals in plan.grid]

    def where(spec):
        return (seed_index[spec["seed"]],
                *(value_index[j][spec["point"][k]] for j, (k, _) in enumerate(plan.grid)))

    status = np.full(shape, "pending", dtype=object)
    error = np.full(shape, "", dtype=object)
    fps = np.full(shape, "", dtype=object)
    wall = np.full(shape, np.nan)
    leaves, kinds = {}, {}
    for spec in specs:
        idx = where(spec)
        fps[idx] = spec["fingerprint"]
        rec = records.get(spec["fingerprint"])
        if rec is None:
            continue
        status[idx] = rec.get("status", "failed")
        error[idx] = rec.get("error", "") or ""
        if rec.get("wall_s") is not None:
            wall[idx] = float(rec["wall_s"])
        for name, value in flatten(rec.get("results") or {}).items():
            leaves.setdefault(name, {})[idx] = value
            kind = ("none" if value is None else "bool" if isinstance(value, bool)
                    else "str" if isinstance(value, str) else "number")
            old = kinds.get(name, "none")
            kinds[name] = (kind if old in ("none", kind) else
                           old if kind == "none" else
                           "number" if {old, kind} == {"bool", "number"} else "str")
    variables = {
        "status": (dims, status, {"description": "job status: ok, failed or pending"}),
        "wall_s": (dims, wall, {"description": "job wall time [s]", "units": "s"}),
        "error": (dims, error, {"description": "error of a failed job"}),
        "fingerprint": (dims, fps, {"description": "job folder jobs/<fingerprint>/"}),
    }
    for name in sorted(leaves):
        kind = kinds[name]
        if name in variables or name in dims:
            continue
        if kind == "str":
            arr = np.full(shape, "", dtype=object)
            for idx, v in leaves[name].items():
                arr[idx] = "" if v is None else str(v)
        else:
            arr = np.full(shape, np.nan)
            for idx, v in leaves[name].items():
                arr[idx] = np.nan if v is None else float(v)
        variables[name] = (dims, arr, {"kind": "string" if kind == "str" else
                                       "bool" if kind == "bool" else "number"})
    coords = {"seed": list(plan.seeds)}
    coords.update({k: _grid_coord(v) for k, v in plan.grid})
    counts = {s: int((status == s).sum()) for s in STATUSES}
    attrs = {"plan": json.dumps(plan.to_json()), "symmotor_version": _version(),
             "jobs": len(specs),
             **{f"jobs_{s}": n for s, n in counts.items()},
             "updated": time.strftime("%Y-%m-%dT%H:%M:%S"),
             "grid_values": json.dumps({k: list(v) for k, v in plan.grid})}
    return xr.Dataset({n: xr.Variable(d, a, attrs=at) for n, (d, a, at) in variables.items()},
                      coords=coords, attrs=attrs)


def write_store(ds, path):
    """Write ``ds`` to the zarr store ``path``: a complete new copy, then swapped in, so a
    reader sees the old store or the new.

    Parameters
    ----------
    ds : xarray.Dataset
        The sweep's Dataset.
    path : path
        Store folder (``DIR/sweep.zarr``).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.new")
    old = path.with_name(f".{path.name}.{os.getpid()}.old")
    for p in (tmp, old):
        if p.exists():
            shutil.rmtree(p)
    ds.to_zarr(tmp, mode="w", zarr_format=2, consolidated=True)
    if path.exists():
        os.replace(path, old)
    os.replace(tmp, path)
    if old.exists():
        shutil.rmtree(old, ignore_errors=True)


def load_store(path):
    """The sweep's Dataset, loaded into memory.

    Parameters
    ----------
    path : path
        The store (``DIR/sweep.zarr``) or the sweep folder.
    """
    import xarray as xr
    path = Path(path)
    if (path / "sweep.zarr").is_dir():
        path = path / "sweep.zarr"
    for attempt in range(3):
        try:
            with xr.open_zarr(path, consolidated=True) as ds:
                return ds.load()
        except (FileNotFoundError, KeyError, OSError):
            if attempt == 2 or not path.exists() and attempt == 1:
                raise
            time.sleep(0.2)  # a swap in progress
