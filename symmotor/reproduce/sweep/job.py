"""One sweep job: :func:`run_job` runs the sections of one ``(seed, grid point)`` in the
job's own folder, with its log and ``job.json``; :func:`completed` tells a finished job."""
from __future__ import annotations

import contextlib
import importlib
import json
import os
import shutil
import sys
import threading
import time
import traceback
from pathlib import Path

from symmotor.reproduce.sweep.plan import _one_line, _version
from symmotor.util.io import json_default, write_atomic

__all__ = ["completed", "run_job"]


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
