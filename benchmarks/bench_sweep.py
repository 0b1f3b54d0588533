"""Benchmark of ``symmotor sweep`` on this machine's local cluster.

    python benchmarks/bench_sweep.py [--section openloop] [--jobs 8] [--workers 1,2]
                                     [--noop 40] [--json] [--out FILE]

For each worker count: a local cluster of single-threaded worker processes (started and
preloaded outside the timing), then a sweep of ``--jobs`` seeds of a cheap section into a
fresh folder. Reported: jobs per minute, the workers' busy fraction (job wall time over
workers x sweep time), scaling efficiency against one worker, resident memory per worker
(now and peak), the scheduler round trip of a no-op job (one at a time, and per job in a
batch), and the client's store rewrite time.
"""
import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path


def _noop(i):
    return i


def _memory():
    import resource

    import psutil
    return {"rss_mb": psutil.Process().memory_info().rss / 2 ** 20,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _round_trips(client, n):
    """Median and p90 of one no-op's submit-to-result time, and per-job time in a batch."""
    client.submit(_noop, -1, pure=False).result()
    one = []
    for i in range(n):
        t0 = time.perf_counter()
        client.submit(_noop, i, pure=False).result()
        one.append(time.perf_counter() - t0)
    batch = 10 * n
    t0 = time.perf_counter()
    client.gather(client.map(_noop, range(batch), pure=False))
    per_job = (time.perf_counter() - t0) / batch
    one.sort()
    return {"noop_round_trip_ms_median": 1e3 * statistics.median(one),
            "noop_round_trip_ms_p90": 1e3 * one[int(0.9 * (len(one) - 1))],
            "noop_batch_ms_per_job": 1e3 * per_job, "noop_batch_jobs": batch}


def bench(section="openloop", jobs=8, workers=(1, 2), noop=40, quick=True):
    """Run the benchmark; returns a JSON-serialisable dict."""
    import matplotlib
    matplotlib.use("Agg")
    from symmotor.reproduce import sections  # noqa: F401
    from symmotor.reproduce import sweep
    from symmotor.reproduce.report import run_sections

    base = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    t0 = time.time()
    run_sections([section], base / "warm", quick=quick)  # fills the kernel cache
    warm_s = time.time() - t0
    plan = sweep.parse_sweep(section, f"0-{jobs - 1}", quick=quick)
    res = {"section": section, "jobs": jobs, "quick": quick, "cores": os.cpu_count(),
           "in_process_section_s": warm_s, "runs": {}}
    for n in workers:
        t0 = time.time()
        with sweep.dask_client(workers=n) as client:
            sweep.preload(client)
            client.run(_noop, 0)
            startup = time.time() - t0
            out = base / f"workers-{n}"
            t0 = time.time()
            summary = sweep.run_sweep(plan, out, client=client, progress=False)
            wall = time.time() - t0
            records = [json.loads((Path(s["job_dir"]) / "job.json").read_text())
                       for s in plan.jobs(out)]
            busy = sum(r["wall_s"] for r in records)
            mem = list(client.run(_memory).values())
            run = {"cluster_start_s": startup, "sweep_s": wall,
                   "jobs_per_min": 60 * jobs / wall, "ok": summary["ok"],
                   "job_wall_s_mean": busy / len(records),
                   "busy_fraction": busy / (n * wall),
                   "worker_rss_mb": [m["rss_mb"] for m in mem],
                   "worker_peak_rss_mb": [m["peak_rss_mb"] for m in mem]}
            if n == max(workers):
                run.update(_round_trips(client, noop))
                t0 = time.time()
                ds = sweep.build_dataset(plan, plan.jobs(out),
                                         {s["fingerprint"]: sweep.completed(s)
                                          for s in plan.jobs(out)})
                sweep.write_store(ds, out / "bench.zarr")
                run["store_rewrite_s"] = time.time() - t0
                run["store_variables"] = len(ds.data_vars)
            res["runs"][str(n)] = run
    one = res["runs"].get("1")
    for n, run in res["runs"].items():
        if one and n != "1":
            run["scaling_efficiency"] = run["jobs_per_min"] / (int(n) * one["jobs_per_min"])
    return res


def summary(res):
    """A few lines for people."""
    lines = [f"sweep benchmark: {res['jobs']} jobs of {res['section']} (quick: {res['quick']}), "
             f"{res['cores']} cores; the section alone in-process: "
             f"{res['in_process_section_s']:.1f} s"]
    for n, r in res["runs"].items():
        line = (f"  {n} worker(s): {r['jobs_per_min']:.1f} jobs/min ({r['sweep_s']:.1f} s; "
                f"cluster start {r['cluster_start_s']:.1f} s), mean job {r['job_wall_s_mean']:.2f} s, "
                f"busy {100 * r['busy_fraction']:.0f} %, worker RSS "
                f"{max(r['worker_rss_mb']):.0f} MB (peak {max(r['worker_peak_rss_mb']):.0f} MB)")
        if "scaling_efficiency" in r:
            line += f", scaling efficiency {100 * r['scaling_efficiency']:.0f} %"
        lines.append(line)
        if "noop_round_trip_ms_median" in r:
            lines.append(f"  scheduler: no-op round trip {r['noop_round_trip_ms_median']:.1f} ms "
                         f"median (p90 {r['noop_round_trip_ms_p90']:.1f}), "
                         f"{r['noop_batch_ms_per_job']:.2f} ms per job in a batch of "
                         f"{r['noop_batch_jobs']}; store rewrite {r['store_rewrite_s']:.2f} s "
                         f"({r['store_variables']} variables)")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--section", default="openloop", help="a cheap section (default openloop)")
    p.add_argument("--jobs", type=int, default=8, help="jobs (seeds) per run (default 8)")
    p.add_argument("--workers", default="1,2", help="worker counts (default 1,2)")
    p.add_argument("--noop", type=int, default=40, help="no-op round trips (default 40)")
    p.add_argument("--full", action="store_true", help="without --quick")
    p.add_argument("--json", action="store_true", help="print only JSON on stdout")
    p.add_argument("--out", metavar="FILE", help="also write the JSON to FILE")
    a = p.parse_args(argv)
    res = bench(a.section, a.jobs, tuple(int(w) for w in a.workers.split(",")), a.noop,
                quick=not a.full)
    text = json.dumps(res, indent=2)
    if a.out:
        Path(a.out).write_text(text + "\n")
    print(text if a.json else summary(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
