"""``symmotor sweep``: reproduce sections over seeds and a grid of ``--set`` options on
dask.distributed, into a labelled store, with a statistical report.

One job is one ``(seed, grid point)``: :func:`run_job` runs
:func:`symmotor.reproduce.report.run_sections` in the job's own folder
``DIR/jobs/<fingerprint>/`` (its ``results.json``, ``report.md``, ``figures/`` and
``log.txt``). The job's ``models/`` and ``checkpoints/`` are links into a folder shared by
the jobs of the same seed, ``DIR/shared/seed-<s>/`` (``seed-<s>-quick`` with ``--quick``):
kinematic nets and task checkpoints are checked against their settings when loaded and
written atomically (``shared=`` / ``--shared FOLDER`` puts the per-seed folders elsewhere,
so that several sweeps reuse one seed's trained models), so jobs of one seed reuse them and two jobs of a seed running at once
at worst both train the same (identical) models. Jobs are submitted grid point by grid
point, seed by seed, so with at least as many seeds as workers the jobs running together
have different seeds and a seed's later jobs find its models trained. Compiled kernels
are shared through ``$SYMMOTOR_CACHE``.

A job ends by writing ``job.json`` (its status, error and wall time); a job whose
``job.json`` says ``ok`` for the same fingerprint (sections, seed, options, quick flag,
package version) is skipped on a rerun, so an interrupted sweep resumes. A job that fails
is recorded with its error and the sweep goes on; a worker killed mid-job has the job run
again on another worker (the scheduler reschedules it; ``retries`` covers errors raised
outside the sections).

The client process alone writes ``DIR/sweep.zarr``, an xarray Dataset with dimensions
``seed`` and one per grid key: one variable per numeric or string leaf of the sections'
JSON, named by its path (``task1.rms_mm.total``; lists of up to :data:`MAX_LIST` entries
give ``path.0``, ``path.1``, ...; longer lists stay in the job's JSON only), and per job
``status`` (``ok``, ``failed``, ``pending``), ``wall_s``, ``error`` and ``fingerprint``.
The store is rewritten as jobs complete (a new copy swapped in, at most every few
seconds) and once at the end.

:func:`write_report` reads the store and writes ``DIR/sweep.md`` and ``DIR/figures/``:
per variable and grid point the mean, standard deviation and 95 % confidence interval over
seeds (t distribution), the fraction of seeds meeting criteria such as
``task1.rms_mm.total<=4`` or ``task3_stable.verdict==partitioned and stable``, strip and
box plots per grid point, and each metric against each grid key with its CI band.
"""
from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import math
import os
import re
import shutil
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from pathlib import Path

from symmotor.reproduce.report import PlanError, check_plan
from symmotor.util.io import json_default, write_atomic

__all__ = ["SweepPlan", "SweepFailed", "dask_client", "preload", "parse_seeds", "parse_grid", "parse_sweep",
           "fingerprint", "run_job", "run_sweep", "flatten", "build_dataset",
           "write_store", "load_store", "completed", "Criterion", "parse_criterion", "summarise",
           "write_report", "MAX_LIST"]

#: Lists of at most this many entries are stored element by element (``path.0``, ...).
MAX_LIST = 8

#: Job status values in the store.
STATUSES = ("ok", "failed", "pending")

#: Most figures :func:`write_report` draws without ``variables``.
MAX_FIGURES = 12


class SweepFailed(RuntimeError):
    """Raised after a sweep in which jobs failed; the store and every job's record are
    written.

    Parameters
    ----------
    summary : dict
        What :func:`run_sweep` returns.
    """

    def __init__(self, summary):
        self.summary = summary
        first = summary["failed_jobs"][0] if summary["failed_jobs"] else {}
        detail = (f"; first: seed {first.get('seed')} {_point_label(first.get('point', {}))}"
                  f": {_one_line(first.get('error', ''))[:300]}" if first else "")
        super().__init__(f"{summary['failed']} of {summary['jobs']} sweep job(s) failed "
                         f"(errors in {summary['store']}){detail}")


def _one_line(text):
    return " ".join(str(text).split())


def _point_label(point):
    return ", ".join(f"{k}={v}" for k, v in point.items()) or "(no grid)"


# --------------------------------------------------------------------------- the plan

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


# --------------------------------------------------------------------------- one job

class _ThreadStderr:
    """``sys.stderr`` that sends a job thread's writes to the job's log file."""

    def __init__(self, base):
        self.base = base
        self.local = threading.local()

    def _target(self):
        return getattr(self.local, "file", None) or self.base

    def write(self, text):
        return self._target().write(text)

    def flush(self):
        self._target().flush()

    def __getattr__(self, name):
        return getattr(self.base, name)


_STDERR_LOCK = threading.Lock()


@contextlib.contextmanager
def _job_log(path):
    """Route this thread's ``sys.stderr`` into ``path`` (appending) for a block."""
    with _STDERR_LOCK:
        if not isinstance(sys.stderr, _ThreadStderr):
            sys.stderr = _ThreadStderr(sys.stderr)
        proxy = sys.stderr
    with open(path, "a", buffering=1) as fh:
        proxy.local.file = fh
        try:
            yield
        finally:
            proxy.local.file = None


def _read_json(path):
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _link(link, target):
    """``link`` -> ``target`` (relative); a correct link is kept, anything else replaced."""
    target.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(target, link.parent)
    if link.is_symlink() and os.readlink(link) == rel:
        return
    tmp = link.with_name(f".{link.name}.{os.getpid()}.link")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    os.symlink(rel, tmp)
    if link.is_dir() and not link.is_symlink():
        shutil.rmtree(link)
    os.replace(tmp, link)


def completed(spec):
    """The finished record of job ``spec`` with its results, or None when the job has to
    run (never ran, failed, interrupted, other fingerprint, results missing).

    Parameters
    ----------
    spec : dict
        A job of :meth:`SweepPlan.jobs`.
    """
    job_dir = Path(spec["job_dir"])
    rec = _read_json(job_dir / "job.json")
    if not rec or rec.get("fingerprint") != spec["fingerprint"] or rec.get("status") != "ok":
        return None
    results = _read_json(job_dir / "results.json")
    if results is None:
        return None
    return {**rec, "results": results}


def run_job(spec):
    """Run one sweep job (on a worker): its sections in ``spec["job_dir"]``.

    Idempotent: a job already finished with the same fingerprint returns its record
    without running; an attempt cut short is started again from scratch (the task
    checkpoints in the shared folder let training resume). Failures of the sections are
    returned as a ``failed`` record, not raised.

    Parameters
    ----------
    spec : dict
        A job of :meth:`SweepPlan.jobs`.

    Returns
    -------
    dict
        ``fingerprint``, ``status``, ``error``, ``wall_s``, ``seed``, ``point``, ...,
        and ``results`` (the job's ``results.json``).
    """
    done = completed(spec)
    if done is not None:
        return {**done, "cached": True}
    job_dir, shared = Path(spec["job_dir"]), Path(spec["shared_dir"])
    job_dir.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(FileNotFoundError):
        (job_dir / "job.json").unlink()
    for name in ("results.json", "report_parts.json", "report.md"):
        with contextlib.suppress(FileNotFoundError):
            (job_dir / name).unlink()
    t0 = time.time()
    results, status, error = {}, "ok", ""
    with _job_log(job_dir / "log.txt"):
        print(f"--- job {spec['fingerprint']} (pid {os.getpid()}, "
              f"{time.strftime('%Y-%m-%d %H:%M:%S')})", file=sys.stderr)
        try:
            if _version() != spec["version"]:
                raise RuntimeError(f"this worker runs symmotor {_version()}, the sweep "
                                   f"{spec['version']}")
            import matplotlib
            matplotlib.use("Agg")
            for module in spec.get("imports", ()):
                importlib.import_module(module)
            from symmotor.reproduce import sections as _registered  # noqa: F401
            from symmotor.reproduce.report import SectionFailed, run_sections
            for name in ("models", "checkpoints"):
                _link(job_dir / name, shared / name)
            try:
                results, _ = run_sections(spec["sections"], job_dir, quick=spec["quick"],
                                          seed=spec["seed"], options=spec["options"])
            except SectionFailed as exc:
                results, status, error = exc.results, "failed", str(exc)
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # noqa: BLE001  (recorded; the sweep goes on)
            status = "failed"
            error = f"{type(exc).__name__}: {_one_line(exc)}"
            traceback.print_exc()
    record = {"fingerprint": spec["fingerprint"], "status": status, "error": error,
              "wall_s": time.time() - t0, "seed": spec["seed"], "point": spec["point"],
              "sections": spec["sections"], "options": spec["options"],
              "quick": spec["quick"], "version": spec["version"], "pid": os.getpid(),
              "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    write_atomic(job_dir / "job.json", json.dumps(record, indent=2, default=json_default))
    return {**record, "results": results}


# --------------------------------------------------------------------------- the store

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


# --------------------------------------------------------------------------- running

class _Progress:
    """Jobs done / total, rate and ETA on stderr: tqdm when installed, else a plain line
    every few seconds."""

    def __init__(self, total, initial, enabled=True):
        self.total, self.n, self.failed, self.enabled = total, initial, 0, enabled
        self.t0, self.last, self.bar = time.time(), 0.0, None
        self.start_n = initial
        if not enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError:
            print(f"sweep: {initial}/{total} jobs done (already complete: {initial})",
                  file=sys.stderr, flush=True)
            return
        self.bar = tqdm(total=total, initial=initial, unit="job", desc="sweep",
                        file=sys.stderr, mininterval=1.0, smoothing=0.1,
                        dynamic_ncols=True)

    def update(self, status):
        self.n += 1
        self.failed += status != "ok"
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.set_postfix(failed=self.failed, refresh=False)
            self.bar.update(1)
            return
        now = time.time()
        if now - self.last > 2 or self.n == self.total:
            self.last = now
            ran = self.n - self.start_n
            rate = ran / max(now - self.t0, 1e-9) * 60
            eta = (self.total - self.n) / (rate / 60) if rate > 0 else float("nan")
            print(f"sweep: {self.n}/{self.total} jobs done, {self.failed} failed, "
                  f"{rate:.2f} jobs/min, eta {eta:.0f} s", file=sys.stderr, flush=True)

    def write(self, text):
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        elif self.enabled:
            print(text, file=sys.stderr, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def preload(client, imports=()):
    """Register on ``client`` a worker plugin that imports the sections (and ``imports``)
    when a worker starts, so a job's wall time is its own and a restarted worker is ready
    too, and sets ``$SYMMOTOR_THREADS`` to 1 there unless it is set (the worker
    processes already fill the cores; :func:`symmotor.util.parallel.threads`). ``run_sweep`` does this itself; call it first to keep worker start-up out of a
    timing."""
    from distributed import WorkerPlugin

    class Preload(WorkerPlugin):
        name = "symmotor-sweep-preload"

        def __init__(self, imports):
            self.imports = tuple(imports)

        def setup(self, worker):
            # the worker processes fill the cores: no extra threads inside a job
            os.environ.setdefault("SYMMOTOR_THREADS", "1")
            try:
                import matplotlib
                matplotlib.use("Agg")
                importlib.import_module("symmotor.reproduce.sections")
                for module in self.imports:
                    importlib.import_module(module)
            except Exception:  # noqa: BLE001  (the job reports it)
                pass

    client.register_plugin(Preload(imports), name=Preload.name)


@contextlib.contextmanager
def dask_client(workers=None, scheduler=None):
    """A dask client: on ``scheduler`` (an address or a scheduler file), else on a local
    cluster of ``workers`` single-threaded worker processes (localhost, no dashboard).

    The scheduler always starts a small HTTP server (``dashboard_address=None`` does not
    stop it, and it would then ask for port 8787 and warn when another cluster holds it):
    it is bound to a free localhost port, with the dashboard off."""
    import logging
    from dask.distributed import Client, LocalCluster
    if scheduler:
        if Path(scheduler).is_file():
            client = Client(scheduler_file=str(scheduler), timeout="20s")
        else:
            client = Client(scheduler, timeout="20s")
        try:
            yield client
        finally:
            client.close()
        return
    n = int(workers or os.cpu_count() or 1)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0", host="127.0.0.1",
                           scheduler_kwargs={"dashboard": False},
                           silence_logs=logging.ERROR)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def run_sweep(plan, out, workers=None, scheduler=None, client=None, progress=True,
              store_interval=2.0, shared=None):
    """Run the sweep ``plan`` into the folder ``out``; returns a summary.

    Jobs already complete are skipped. The store ``out/sweep.zarr`` is written at the
    start (pending jobs), as jobs complete and at the end; ``out/sweep.json`` holds the
    plan. One sweep at a time per folder (``out/.sweep.lock``). From a script, call it
    under ``if __name__ == "__main__":``: the local cluster's workers are spawned
    processes that import the main module.

    Parameters
    ----------
    plan : SweepPlan
        From :func:`parse_sweep`.
    out : path
        Sweep folder.
    workers : int, optional
        Worker processes of the local cluster (default: one per core).
    scheduler : str, optional
        Address (``tcp://host:port``) or scheduler file of a running scheduler; then no
        local cluster is started.
    client : distributed.Client, optional
        A client to use as it is (neither ``workers`` nor ``scheduler``).
    progress : bool
        Progress on stderr.
    store_interval : float
        Least time between two rewrites of the store while jobs complete [s]; it grows to
        five times the last write's duration.
    shared : path, optional
        Folder of the per-seed trained models and checkpoints (default ``out/shared``).
        Sweeps given the same folder reuse each other's models (they are checked against
        their settings when loaded).

    Returns
    -------
    dict
        ``store``, ``out``, ``jobs``, ``ran``, ``ok``, ``failed``, ``skipped``,
        ``pending``, ``wall_s`` and ``failed_jobs`` (fingerprint, seed, point, error).
    """
    t_start = time.time()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with _sole_client(out):
        return _run_sweep(plan, out, workers, scheduler, client, progress, store_interval,
                          t_start, shared)


@contextlib.contextmanager
def _sole_client(out):
    """Hold ``out/.sweep.lock`` for the sweep: one client (the store's only writer) per
    folder. Store copies left by a killed client are removed."""
    import fcntl
    fd = os.open(out / ".sweep.lock", os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RuntimeError(f"another sweep is running in {str(out)!r} (it holds "
                               f"{str(out / '.sweep.lock')!r})") from None
        for stale in out.glob(".sweep.zarr.*"):
            shutil.rmtree(stale, ignore_errors=True)
        yield
    finally:
        os.close(fd)


def _run_sweep(plan, out, workers, scheduler, client, progress, store_interval, t_start,
               shared):
    specs = plan.jobs(out, shared=shared)
    write_atomic(out / "sweep.json", json.dumps(
        {**plan.to_json(), "version": _version(),
         "jobs": [{k: s[k] for k in ("fingerprint", "seed", "point")} for s in specs]},
        indent=2))
    records = {}
    for spec in specs:
        done = completed(spec)
        if done is not None:
            records[spec["fingerprint"]] = done
    skipped = len(records)
    todo = [s for s in specs if s["fingerprint"] not in records]
    store = out / "sweep.zarr"
    if todo:
        write_store(build_dataset(plan, specs, records), store)
    ran = 0
    try:
        if todo:
            ran = _execute(plan, specs, todo, records, store, progress, workers,
                           scheduler, client, store_interval)
    finally:
        write_store(build_dataset(plan, specs, records), store)
    failed = [{"fingerprint": s["fingerprint"], "seed": s["seed"], "point": s["point"],
               "error": records[s["fingerprint"]].get("error", "")}
              for s in specs if s["fingerprint"] in records
              and records[s["fingerprint"]].get("status") != "ok"]
    ok = sum(r.get("status") == "ok" for r in records.values())
    return {"store": str(store), "out": str(out), "jobs": len(specs), "ran": ran, "ok": ok,
            "failed": len(failed), "skipped": skipped,
            "pending": len(specs) - len(records), "wall_s": time.time() - t_start,
            "failed_jobs": failed}


def _execute(plan, specs, todo, records, store, progress, workers, scheduler, client,
             store_interval):
    from dask.distributed import as_completed
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(dask_client(workers, scheduler))
        preload(client, plan.imports)
        futures = {}
        for spec in todo:
            fut = client.submit(run_job, spec, key=f"symmotor-sweep-{spec['fingerprint']}",
                                retries=2, pure=False)
            futures[fut] = spec
        bar = stack.enter_context(contextlib.closing(
            _Progress(len(specs), len(specs) - len(todo), enabled=progress)))
        last_write, interval, ran = time.time(), store_interval, 0
        for fut in as_completed(futures):
            spec = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:  # noqa: BLE001  (a lost or crashed job: recorded)
                rec = {"fingerprint": spec["fingerprint"], "status": "failed",
                       "error": f"{type(exc).__name__}: {_one_line(exc)}",
                       "wall_s": None, "seed": spec["seed"], "point": spec["point"]}
            fut.release()
            records[spec["fingerprint"]] = rec
            ran += 1
            if rec.get("status") != "ok":
                bar.write(f"sweep: job seed {spec['seed']} {_point_label(spec['point'])} "
                          f"failed: {_one_line(rec.get('error', ''))[:200]} "
                          f"(log: {spec['job_dir']}/log.txt)")
            bar.update(rec.get("status"))
            if time.time() - last_write >= interval and ran < len(todo):
                t0 = time.time()
                write_store(build_dataset(plan, specs, records), store)
                last_write = time.time()
                interval = max(store_interval, 5 * (last_write - t0))
    return ran


# --------------------------------------------------------------------------- the report

_OPS = {"==": lambda a, b: a == b, "!=": lambda a, b: a != b, "<=": lambda a, b: a <= b,
        ">=": lambda a, b: a >= b, "<": lambda a, b: a < b, ">": lambda a, b: a > b}


@dataclass(frozen=True)
class Criterion:
    """``variable OP value``: a numeric comparison, or string (in)equality for a string
    leaf.

    Parameters
    ----------
    text : str
        As given.
    variable : str
        Store variable.
    op : str
        One of ``== != <= >= < >``.
    value : str
        Right-hand side.
    """

    text: str
    variable: str
    op: str
    value: str

    def evaluate(self, ds):
        """Boolean array over the store's dimensions (``False`` where the job is not ok or
        the value is missing).

        Parameters
        ----------
        ds : xarray.Dataset
            The sweep's Dataset.
        """
        import numpy as np
        if self.variable not in ds:
            near = [v for v in ds.data_vars if self.variable.split(".")[0] in v][:6]
            raise PlanError(f"--criterion {self.text!r}: no variable {self.variable!r} in "
                            f"the store" + (f"; e.g. {', '.join(near)}" if near else ""),
                            self.text)
        var = ds[self.variable]
        kind = var.attrs.get("kind", "number" if var.dtype.kind == "f" else "string")
        ok = np.asarray(ds["status"].values == "ok")
        if kind == "string":
            if self.op not in ("==", "!="):
                raise PlanError(f"--criterion {self.text!r}: {self.variable} is a string; "
                                "compare it with == or !=", self.text)
            raw = np.asarray(var.values)
            vals = np.array([str(v) for v in raw.ravel()], dtype=object).reshape(raw.shape)
            hit = np.asarray(_OPS[self.op](vals, self.value), dtype=bool)
            return ok & hit & (vals != "")
        rhs = self.value.strip().lower()
        if rhs in ("true", "false"):
            number = 1.0 if rhs == "true" else 0.0
        else:
            try:
                number = float(self.value)
            except ValueError:
                raise PlanError(f"--criterion {self.text!r}: {self.variable} is numeric; "
                                f"{self.value!r} is not a number", self.text) from None
        vals = np.asarray(var.values, dtype=float)
        with np.errstate(invalid="ignore"):
            hit = _OPS[self.op](vals, number)
        return ok & hit & np.isfinite(vals)


def parse_criterion(text):
    """A :class:`Criterion` from ``'task1.rms_mm.total<=4'`` or
    ``'task3_stable.verdict==partitioned and stable'``.

    Parameters
    ----------
    text : str
        ``VARIABLE OP VALUE`` with OP one of ``== != <= >= < >``.

    Examples
    --------
    >>> parse_criterion("task1.rms_mm.total <= 4")
    Criterion(text='task1.rms_mm.total <= 4', variable='task1.rms_mm.total', op='<=', value='4')
    """
    m = re.fullmatch(r"\s*([^=!<>\s][^=!<>]*?)\s*(==|!=|<=|>=|<|>)\s*(.*?)\s*", str(text))
    if not m or not m.group(3):
        raise PlanError(f"--criterion {text!r}: expected VARIABLE OP VALUE with OP one of "
                        "== != <= >= < >", str(text))
    return Criterion(str(text), m.group(1), m.group(2), m.group(3))


def _t975(n):
    from scipy import stats
    return float(stats.t.ppf(0.975, n - 1)) if n >= 2 else float("nan")


def _numeric_vars(ds):
    return [n for n in sorted(ds.data_vars)
            if ds[n].dtype.kind == "f" and n != "wall_s"] + ["wall_s"]


def _points(ds):
    """Grid points as ``(label, {dim: index})``; one point without a grid."""
    import itertools
    dims = [d for d in ds["status"].dims if d != "seed"]
    out = []
    for combo in itertools.product(*(range(ds.sizes[d]) for d in dims)):
        sel = dict(zip(dims, combo))
        label = ", ".join(f"{d}={_coord_text(ds[d].values[i])}" for d, i in sel.items())
        out.append((label or "all", sel))
    return out


def _coord_text(v):
    if isinstance(v, float) or hasattr(v, "dtype") and v.dtype.kind == "f":
        return f"{float(v):g}"
    return str(v)


def _stats(values):
    import numpy as np
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return {"n": 0, "mean": None, "sd": None, "ci95": [None, None]}
    mean = float(v.mean())
    if n < 2:
        return {"n": 1, "mean": mean, "sd": None, "ci95": [None, None]}
    sd = float(v.std(ddof=1))
    half = _t975(n) * sd / math.sqrt(n)
    return {"n": n, "mean": mean, "sd": sd, "ci95": [mean - half, mean + half]}


def summarise(ds, criteria=(), variables=None):
    """Statistics over seeds per grid point of the ok jobs: mean, standard deviation and
    95 % confidence interval (t distribution) per numeric variable, and the fraction of
    seeds meeting each criterion.

    Parameters
    ----------
    ds : xarray.Dataset
        The sweep's Dataset (:func:`load_store`).
    criteria : list of Criterion or str
        Criteria (:func:`parse_criterion`).
    variables : list of str, optional
        Names or glob patterns of the variables to summarise (default: every numeric one).

    Returns
    -------
    dict
        ``jobs`` (counts per status), ``points``, ``stats`` (variable -> point label ->
        ``n, mean, sd, ci95``), ``criteria`` (text -> point label -> ``met, n, fraction``),
        ``failed`` (seed, point, error of each failed job).
    """
    import numpy as np
    crit = [c if isinstance(c, Criterion) else parse_criterion(c) for c in criteria]
    names = _numeric_vars(ds)
    if variables:
        names = [n for n in names if any(fnmatchcase(n, p) for p in variables)]
    status = ds["status"]
    ok = status == "ok"
    points = _points(ds)
    stats = {}
    for name in names:
        var = ds[name].where(ok)
        stats[name] = {label: _stats(var.isel(sel).values) for label, sel in points}
    crit_out = {}
    for c in crit:
        hit = ds["status"].copy(data=c.evaluate(ds))
        crit_out[c.text] = {}
        for label, sel in points:
            n = int(ok.isel(sel).sum())
            met = int(hit.isel(sel).sum())
            crit_out[c.text][label] = {"met": met, "n": n,
                                       "fraction": met / n if n else None}
    failed = []
    for label, sel in points:
        sub = ds.isel(sel)
        for i, seed in enumerate(ds["seed"].values):
            if str(sub["status"].values[i]) == "failed":
                failed.append({"seed": int(seed), "point": label,
                               "error": str(sub["error"].values[i])})
    jobs = {s: int(np.sum(status.values == s)) for s in STATUSES}
    return {"jobs": jobs, "points": [p for p, _ in points], "stats": stats,
            "criteria": crit_out, "failed": failed}


def _fmt(x):
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}" if math.isfinite(x) else str(x)
    return str(x)


def _varies(ds, name):
    import numpy as np
    v = np.asarray(ds[name].where(ds["status"] == "ok").values, dtype=float)
    v = v[np.isfinite(v)]
    return v.size >= 2 and float(v.max() - v.min()) > 1e-12 * max(1.0, abs(float(v.max())))


def _safe(name):
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


def _dist_figure(ds, name, points):
    """Strip plot over seeds with a box per grid point."""
    import numpy as np
    from symmotor.util.plotting import plt
    ok = ds["status"] == "ok"
    groups = [np.asarray(ds[name].where(ok).isel(sel).values, dtype=float) for _, sel in points]
    groups = [g[np.isfinite(g)] for g in groups]
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(points) + 2), 3.6))
    rng = np.random.default_rng(0)
    nonempty = [i for i, g in enumerate(groups) if g.size]
    if nonempty:
        ax.boxplot([groups[i] for i in nonempty], positions=[i + 1 for i in nonempty],
                   widths=0.5, showfliers=False)
    for i, g in enumerate(groups):
        ax.plot(i + 1 + rng.uniform(-0.12, 0.12, g.size), g, "o", ms=4, alpha=0.7)
    ax.set_xticks(range(1, len(points) + 1))
    ax.set_xticklabels([p for p, _ in points], rotation=20 if len(points) > 3 else 0,
                       fontsize=8, ha="right" if len(points) > 3 else "center")
    ax.set_xlim(0.4, len(points) + 0.6)
    ax.set_ylabel(name, fontsize=8)
    ax.set_title(f"{name}: seeds per grid point (ok jobs)", fontsize=9)
    return fig


def _grid_figure(ds, name, key):
    """Mean over seeds against the grid key ``key`` with the 95 % CI band, one line per
    value combination of the other grid keys."""
    import itertools
    import numpy as np
    from symmotor.util.plotting import plt
    ok = ds["status"] == "ok"
    var = ds[name].where(ok)
    coord = ds[key].values
    numeric = coord.dtype.kind in "fiu"
    x = coord.astype(float) if numeric else np.arange(coord.size)
    others = [d for d in var.dims if d not in ("seed", key)]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for combo in itertools.product(*(range(ds.sizes[d]) for d in others)):
        sub = var.isel(dict(zip(others, combo)))
        st = [_stats(sub.isel({key: i}).values) for i in range(coord.size)]
        mean = np.array([s["mean"] if s["mean"] is not None else np.nan for s in st])
        lo = np.array([s["ci95"][0] if s["ci95"][0] is not None else np.nan for s in st])
        hi = np.array([s["ci95"][1] if s["ci95"][1] is not None else np.nan for s in st])
        label = ", ".join(f"{d}={_coord_text(ds[d].values[i])}"
                          for d, i in zip(others, combo)) or "mean over seeds"
        line, = ax.plot(x, mean, "o-", label=label)
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    if not numeric:
        ax.set_xticks(x)
        ax.set_xticklabels([str(c) for c in coord], fontsize=8)
    ax.set_xlabel(key)
    ax.set_ylabel(name, fontsize=8)
    ax.set_title(f"{name} against {key}: mean, 95 % CI over seeds", fontsize=9)
    ax.legend(fontsize=7)
    return fig


def write_report(out, criteria=(), variables=None, figures=True):
    """Write ``out/sweep.md`` and ``out/figures/`` from the store ``out/sweep.zarr``;
    returns the summary (:func:`summarise`) with ``report`` and ``figures`` paths.

    Parameters
    ----------
    out : path
        Sweep folder.
    criteria : list of str
        Criteria such as ``"task1.rms_mm.total<=4"`` (:func:`parse_criterion`).
    variables : list of str, optional
        Names or glob patterns (``"task1.rms_mm.*"``) of the variables to tabulate and
        draw; default: every numeric variable in the table, and figures for the criteria's
        variables and up to :data:`MAX_FIGURES` variables that vary.
    figures : bool
        Draw figures.
    """
    out = Path(out)
    store = out / "sweep.zarr"
    if not store.is_dir():
        raise PlanError(f"--report {str(out)!r}: no sweep store {str(store)!r}", str(out))
    crit = [parse_criterion(c) for c in criteria or ()]
    ds = load_store(store)
    summary = summarise(ds, crit, variables)
    plan = json.loads(ds.attrs.get("plan", "{}"))
    points = _points(ds)
    grid_keys = [d for d in ds["status"].dims if d != "seed"]
    drawn = []
    if figures:
        import matplotlib
        matplotlib.use("Agg")
        from symmotor.util.plotting import plt
        chosen = [c.variable for c in crit if ds[c.variable].dtype.kind == "f"]
        pool = [n for n in summary["stats"] if n not in chosen and _varies(ds, n)]
        chosen += pool if variables else pool[:MAX_FIGURES]
        chosen = list(dict.fromkeys(chosen))
        fig_dir = out / "figures"
        fig_dir.mkdir(parents=True, exist_ok=True)
        for name in chosen:
            fig = _dist_figure(ds, name, points)
            path = fig_dir / f"{_safe(name)}.dist.png"
            fig.savefig(path, dpi=100, bbox_inches="tight")
            plt.close(fig)
            drawn.append((name, path.relative_to(out).as_posix(), "distribution over seeds"))
            for key in grid_keys:
                fig = _grid_figure(ds, name, key)
                path = fig_dir / f"{_safe(name)}.vs.{_safe(key)}.png"
                fig.savefig(path, dpi=100, bbox_inches="tight")
                plt.close(fig)
                drawn.append((name, path.relative_to(out).as_posix(), f"against {key}"))
    lines = ["# symmotor sweep report", "",
             f"sections: {', '.join(plan.get('sections', []))}; seeds: "
             f"{len(ds['seed'])} ({_seed_text(ds['seed'].values)}); quick: "
             f"{plan.get('quick')}; symmotor {ds.attrs.get('symmotor_version', '?')}",
             ""]
    if plan.get("options"):
        lines += ["fixed options: " + ", ".join(f"{k}={v}" for k, v in
                                                sorted(plan["options"].items())), ""]
    if grid_keys:
        lines += ["grid: " + "; ".join(f"{k} = {', '.join(_coord_text(v) for v in ds[k].values)}"
                                       for k in grid_keys), ""]
    jobs = summary["jobs"]
    lines += [f"jobs: {jobs['ok']} ok, {jobs['failed']} failed, {jobs['pending']} pending "
              f"(statistics over the ok jobs; store updated {ds.attrs.get('updated', '?')})",
              ""]
    if summary["failed"]:
        lines += ["## Failed jobs", "", "| seed | grid point | error |", "|---|---|---|"]
        lines += [f"| {f['seed']} | {f['point']} | {_md(_one_line(f['error'])[:200])} |"
                  for f in summary["failed"]]
        lines += [""]
    if summary["criteria"]:
        lines += ["## Criteria", "",
                  "Fraction of the ok seeds meeting each criterion (a missing value does "
                  "not meet it).", "", "| criterion | grid point | met / n | fraction |",
                  "|---|---|---|---|"]
        for text, per in summary["criteria"].items():
            lines += [f"| `{_md(text)}` | {p} | {r['met']} / {r['n']} | {_fmt(r['fraction'])} |"
                      for p, r in per.items()]
        lines += [""]
    lines += ["## Statistics over seeds", "",
              "Mean, sample standard deviation and 95 % confidence interval of the mean "
              "(t distribution, n - 1 degrees of freedom).", "",
              "| variable | grid point | n | mean | sd | 95 % CI |", "|---|---|---|---|---|---|"]
    for name, per in summary["stats"].items():
        for p, s in per.items():
            if s["n"] == 0:
                continue
            ci = ("-" if s["ci95"][0] is None else
                  f"[{_fmt(s['ci95'][0])}, {_fmt(s['ci95'][1])}]")
            lines.append(f"| {name} | {p} | {s['n']} | {_fmt(s['mean'])} | {_fmt(s['sd'])} "
                         f"| {ci} |")
    strings = [n for n in sorted(ds.data_vars) if ds[n].attrs.get("kind") == "string"]
    if variables:
        strings = [n for n in strings if any(fnmatchcase(n, p) for p in variables)]
    if strings:
        lines += ["", "## String results", "",
                  "Distinct values over the ok seeds (count).", "",
                  "| variable | grid point | values |", "|---|---|---|"]
        ok = ds["status"] == "ok"
        for n in strings:
            for label, sel in points:
                mask = ok.isel(sel).values
                vals = [str(v) for v in ds[n].isel(sel).values[mask]]
                counts = {v: vals.count(v) for v in dict.fromkeys(vals)}
                if counts:
                    lines.append(f"| {n} | {label} | " + "; ".join(
                        f"{_md(_one_line(v) or '(empty)')[:60]} ({c})"
                        for v, c in counts.items()) + " |")
    if drawn:
        lines += ["", "## Figures", ""]
        lines += [f"![{name}: {what}]({path})\n\n{name}: {what}.\n" for name, path, what in drawn]
    report = out / "sweep.md"
    write_atomic(report, "\n".join(lines) + "\n")
    return {**summary, "report": str(report), "figures": [p for _, p, _ in drawn]}


def _md(text):
    return str(text).replace("|", "\\|")


def _seed_text(seeds):
    seeds = [int(s) for s in seeds]
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))
