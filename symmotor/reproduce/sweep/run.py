"""Running a sweep on dask.distributed: jobs submitted seed by seed, their records kept
in the store as they complete (:func:`run_sweep`)."""
from __future__ import annotations

import contextlib
import importlib
import json
import os
import shutil
import sys
import time
from pathlib import Path

from symmotor.reproduce.sweep.job import completed, run_job
from symmotor.reproduce.sweep.plan import _one_line, _point_label, _version
from symmotor.reproduce.sweep.store import build_dataset, write_store
from symmotor.util.io import write_atomic

__all__ = ["SweepFailed", "dask_client", "preload", "run_sweep"]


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
