"""Tests of ``symmotor sweep``: plan parsing, the labelled store, the report, and real
sweeps on dask.distributed - a local cluster, a scheduler and workers started as separate
processes, a worker killed mid-job, and reruns that skip completed jobs.

The sweeps run the test-only section ``sweep_demo`` of ``tests/sweep_sections.py``
(workers import it by name: this folder is put on their ``PYTHONPATH``) and, once, the
real ``openloop`` section.
"""
import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from scipy import stats

from tests import sweep_sections  # noqa: F401  (registers sweep_demo in this process)
from symmotor.cli import main
from symmotor.reproduce import sweep
from symmotor.reproduce.report import PlanError

HERE = Path(__file__).resolve().parent


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), *filter(None, [env.get("PYTHONPATH")])])
    return env


def run_cli(*args, timeout=240):
    return subprocess.run([sys.executable, "-m", "symmotor", *args], capture_output=True,
                          text=True, timeout=timeout, env=_env(), check=False)


def markers(job_dir):
    """``(pid, ns)`` of every attempt of the job in start order (sweep_sections leaves a
    marker per attempt)."""
    found = [(int(p.name.split(".")[1]), int(p.name.split(".")[2]))
             for p in Path(job_dir).glob("started.*")]
    return sorted(found, key=lambda m: m[1])


# --------------------------------------------------------------------------- plan

def test_parse_seeds():
    assert sweep.parse_seeds("0-19") == tuple(range(20))
    assert sweep.parse_seeds("3") == (3,)
    assert sweep.parse_seeds("0-2, 5,1") == (0, 1, 2, 5)
    for bad in ("", "a", "3-1", "1-2-3"):
        with pytest.raises(PlanError, match="--seeds"):
            sweep.parse_seeds(bad)


def test_parse_grid_refuses_bad_items():
    assert sweep.parse_grid(["a=1,2", "b = x , y"]) == (("a", ("1", "2")), ("b", ("x", "y")))
    for bad, msg in ((["a"], "expected KEY=V1"), (["a=1,"], "empty value"),
                     (["a=1", "a=2"], "already a grid key"), (["a=1,1"], "repeated"),
                     (["a=1,1.0"], "same number")):
        with pytest.raises(PlanError, match=msg):
            sweep.parse_grid(bad)


def test_parse_sweep_checks_every_grid_value_before_running():
    plan = sweep.parse_sweep("sweep_demo", "0-1", ["sweep_demo.scale=1,2"],
                             {"sweep_demo.hold": "0"})
    assert plan.sections == ("sweep_demo",) and plan.seeds == (0, 1)
    assert plan.points() == [{"sweep_demo.scale": "1"}, {"sweep_demo.scale": "2"}]
    with pytest.raises(PlanError, match=r"--grid sweep_demo.scale=1,x: key 'sweep_demo.scale' "
                                        "refuses value 'x'"):
        sweep.parse_sweep("sweep_demo", "0", ["sweep_demo.scale=1,x"])
    with pytest.raises(PlanError, match="accepted by none of the selected sections"):
        sweep.parse_sweep("sweep_demo", "0", ["strategy=bayes"])
    with pytest.raises(PlanError, match="also given with --set"):
        sweep.parse_sweep("sweep_demo", "0", ["sweep_demo.scale=1"], {"sweep_demo.scale": "2"})
    with pytest.raises(PlanError, match="^sections: no section named 'nope'"):
        sweep.parse_sweep("nope", "0")


def test_fingerprint_names_the_job():
    fp = sweep.fingerprint(["a", "b"], 0, {"k": "1"}, False, "1.0")
    assert fp == sweep.fingerprint(["b", "a"], 0, {"k": "1"}, False, "1.0")
    others = [sweep.fingerprint(["a"], 0, {"k": "1"}, False, "1.0"),
              sweep.fingerprint(["a", "b"], 1, {"k": "1"}, False, "1.0"),
              sweep.fingerprint(["a", "b"], 0, {"k": "2"}, False, "1.0"),
              sweep.fingerprint(["a", "b"], 0, {"k": "1"}, True, "1.0"),
              sweep.fingerprint(["a", "b"], 0, {"k": "1"}, False, "1.1")]
    assert len({fp, *others}) == 6


def test_jobs_of_one_seed_share_a_folder_and_jobs_are_grid_major():
    plan = sweep.parse_sweep("sweep_demo", "0-2", ["sweep_demo.scale=1,2"], quick=True)
    specs = plan.jobs("/tmp/x")
    assert [(s["point"]["sweep_demo.scale"], s["seed"]) for s in specs] == [
        ("1", 0), ("1", 1), ("1", 2), ("2", 0), ("2", 1), ("2", 2)]
    assert specs[0]["shared_dir"] == specs[3]["shared_dir"] != specs[1]["shared_dir"]
    assert specs[0]["shared_dir"].endswith("shared/seed-0-quick")
    assert len({s["job_dir"] for s in specs}) == 6
    # Another sweep can use the same trained models: same fingerprints, other folder.
    elsewhere = plan.jobs("/tmp/x", shared="/tmp/models")
    assert [s["fingerprint"] for s in elsewhere] == [s["fingerprint"] for s in specs]
    assert elsewhere[0]["shared_dir"] == "/tmp/models/seed-0-quick"


def test_cli_errors_are_one_line_and_nothing_runs(tmp_path, capsys):
    cases = [["sweep", "sweep_demo", "--grid", "sweep_demo.scale=1,x", "--out", str(tmp_path)],
             ["sweep", "--out", str(tmp_path)],
             ["sweep", "sweep_demo", "--criterion", "a<1", "--out", str(tmp_path)],
             ["sweep", "--report", str(tmp_path / "none")]]
    for argv in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("symmotor: error: "), err
    assert list(tmp_path.iterdir()) == []


def test_one_sweep_at_a_time_per_folder(tmp_path):
    import fcntl
    plan = sweep.parse_sweep("sweep_demo", "0")
    fd = os.open(tmp_path / ".sweep.lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        with pytest.raises(RuntimeError, match="another sweep is running"):
            sweep.run_sweep(plan, tmp_path, workers=1, progress=False)
    finally:
        os.close(fd)
    assert not (tmp_path / "sweep.zarr").exists()


# --------------------------------------------------------------------------- store, report

def test_flatten_paths_and_lists():
    flat = sweep.flatten({"a": {"b": 1.5, "c": [1, [2, 3]]}, "s": "x", "n": None,
                          "t": True, "long": list(range(sweep.MAX_LIST + 1))})
    assert flat == {"a.b": 1.5, "a.c.0": 1, "a.c.1.0": 2, "a.c.1.1": 3, "s": "x",
                    "n": None, "t": True}


def _fake_records(plan, specs, fail=()):
    records = {}
    for s in specs:
        scale = float(s["point"]["sweep_demo.scale"])
        if (s["seed"], scale) in fail:
            records[s["fingerprint"]] = {"status": "failed", "error": "boom", "wall_s": 1.0}
            continue
        v = scale * (s["seed"] + 1)
        records[s["fingerprint"]] = {
            "status": "ok", "error": "", "wall_s": 0.5,
            "results": {"sweep_demo": {"value": v, "label": "big" if v > 2 else "small",
                                       "flag": v > 2}}}
    return records


def test_store_round_trip_and_statistics(tmp_path):
    plan = sweep.parse_sweep("sweep_demo", "0-3", ["sweep_demo.scale=1,2"])
    specs = plan.jobs(tmp_path)
    records = _fake_records(plan, specs[:-1], fail={(1, 2.0)})  # last job still pending
    sweep.write_store(sweep.build_dataset(plan, specs, records), tmp_path / "sweep.zarr")
    sweep.write_store(sweep.build_dataset(plan, specs, records), tmp_path / "sweep.zarr")
    ds = xr.open_zarr(tmp_path / "sweep.zarr").load()
    assert ds["status"].dims == ("seed", "sweep_demo.scale")
    assert list(ds["seed"].values) == [0, 1, 2, 3]
    assert list(ds["sweep_demo.scale"].values) == [1.0, 2.0]
    st = ds["status"].values
    assert st[3, 1] == "pending" and st[1, 1] == "failed" and (st == "ok").sum() == 6
    assert ds["error"].values[1, 1] == "boom"
    v = ds["sweep_demo.value"].values
    assert v[2, 1] == 6.0 and v[0, 0] == 1.0 and np.isnan(v[1, 1]) and np.isnan(v[3, 1])
    assert ds["sweep_demo.label"].values[2, 1] == "big"
    assert ds["sweep_demo.flag"].attrs["kind"] == "bool"

    summary = sweep.summarise(ds, ["sweep_demo.value<=2", "sweep_demo.label==big",
                                   "sweep_demo.flag==true"])
    s1 = summary["stats"]["sweep_demo.value"]["sweep_demo.scale=1"]
    x = np.array([1.0, 2.0, 3.0, 4.0])
    half = stats.t.ppf(0.975, 3) * x.std(ddof=1) / 2
    assert s1["n"] == 4 and s1["mean"] == pytest.approx(2.5)
    assert s1["sd"] == pytest.approx(x.std(ddof=1))
    assert s1["ci95"] == pytest.approx([2.5 - half, 2.5 + half])
    assert summary["stats"]["sweep_demo.value"]["sweep_demo.scale=2"]["n"] == 2  # ok only
    crit = summary["criteria"]
    assert crit["sweep_demo.value<=2"]["sweep_demo.scale=1"] == {"met": 2, "n": 4,
                                                                 "fraction": 0.5}
    assert crit["sweep_demo.label==big"]["sweep_demo.scale=2"] == {"met": 1, "n": 2,
                                                                    "fraction": 0.5}
    assert crit["sweep_demo.flag==true"]["sweep_demo.scale=1"]["met"] == 2
    assert summary["failed"] == [{"seed": 1, "point": "sweep_demo.scale=2", "error": "boom"}]
    with pytest.raises(PlanError, match="is a string"):
        sweep.summarise(ds, ["sweep_demo.label<big"])
    with pytest.raises(PlanError, match="no variable"):
        sweep.summarise(ds, ["sweep_demo.nope>1"])

    res = sweep.write_report(tmp_path, ["sweep_demo.value<=2"])
    md = (tmp_path / "sweep.md").read_text()
    assert "| `sweep_demo.value<=2` | sweep_demo.scale=1 | 2 / 4 | 0.5 |" in md
    assert f"| sweep_demo.value | sweep_demo.scale=1 | 4 | 2.5 | {x.std(ddof=1):.4g} |" in md
    assert "figures/sweep_demo.value.dist.png" in res["figures"]
    assert "figures/sweep_demo.value.vs.sweep_demo.scale.png" in res["figures"]
    for f in res["figures"]:
        assert (tmp_path / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("criterion", ["x", "a<", "<3", "a=3"])
def test_bad_criteria(criterion):
    with pytest.raises(PlanError, match="--criterion"):
        sweep.parse_criterion(criterion)


# --------------------------------------------------------------------------- real sweeps

@pytest.mark.slow
def test_sweep_on_a_local_cluster_then_rerun_and_report(tmp_path):
    """2 seeds x 2 grid values on a local cluster of 2 worker processes, with the real
    openloop section beside the demo section; a rerun runs nothing."""
    out = tmp_path / "sw"
    args = ["sweep", "openloop,sweep_demo", "--import", "sweep_sections", "--seeds", "0-1",
            "--grid", "sweep_demo.scale=1,2", "--workers", "2", "--out", str(out), "--json"]
    t0 = time.monotonic()
    proc = run_cli(*args)
    wall = time.monotonic() - t0   # printed below for the reader, never asserted
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert (summary["jobs"], summary["ran"], summary["ok"], summary["skipped"],
            summary["failed"]) == (4, 4, 4, 0, 0)
    assert summary["store"] == str(out / "sweep.zarr")
    assert "sweep" in proc.stderr and "job" in proc.stderr  # progress on stderr

    ds = xr.open_zarr(out / "sweep.zarr").load()
    assert dict(ds.sizes) == {"seed": 2, "sweep_demo.scale": 2}
    assert (ds["status"].values == "ok").all()
    scale = ds["sweep_demo.scale"].values
    want = scale[None, :] * (ds["seed"].values[:, None] + 1)
    np.testing.assert_allclose(ds["sweep_demo.value"].values, want)
    curl = ds["openloop.rms_cm.curl"].values
    assert np.all(np.abs(curl - curl[0, 0]) < 1e-9) and 3 < curl[0, 0] < 4.5
    assert "openloop.rms_cm_xy.curl.1" in ds and (ds["wall_s"].values > 0).all()

    fps = ds["fingerprint"].values
    for i, seed in enumerate(ds["seed"].values):
        for j in range(2):
            job = out / "jobs" / str(fps[i, j])
            res = json.loads((job / "results.json").read_text())
            assert set(res) == {"openloop", "sweep_demo"}
            assert res["sweep_demo"]["value"] == want[i, j]
            assert (job / "models").resolve() == (out / "shared" / f"seed-{seed}" /
                                                  "models").resolve()
            assert json.loads((job / "job.json").read_text())["status"] == "ok"
    before = {p: markers(p) for p in (out / "jobs").iterdir()}
    assert all(len(m) == 1 for m in before.values())

    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    again = json.loads(proc.stdout)
    assert (again["ran"], again["skipped"], again["ok"]) == (0, 4, 4)
    assert {p: markers(p) for p in (out / "jobs").iterdir()} == before

    proc = run_cli("sweep", "--report", str(out), "--criterion", "sweep_demo.value<=2",
                   "--criterion", "sweep_demo.nested.label==big", "--var", "sweep_demo.*",
                   "--json")
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert rep["criteria"]["sweep_demo.value<=2"]["sweep_demo.scale=1"]["fraction"] == 1.0
    assert rep["criteria"]["sweep_demo.nested.label==big"]["sweep_demo.scale=2"]["met"] == 1
    assert set(rep["stats"]) == {"sweep_demo.value", "sweep_demo.nested.square",
                                 "sweep_demo.flag", "sweep_demo.nothing", "sweep_demo.wall_s",
                                 "sweep_demo.xy.0", "sweep_demo.xy.1"}
    assert (out / "sweep.md").is_file()
    assert (out / "figures" / "sweep_demo.value.vs.sweep_demo.scale.png").is_file()
    print(f"local-cluster sweep of 4 jobs: {wall:.1f} s")


@contextlib.contextmanager
def scheduler_and_workers(tmp_path, n=2):
    """``dask scheduler`` and ``n`` ``dask worker`` processes on localhost; yields the
    scheduler's address and file, and stops them all."""
    dask = [sys.executable, "-m", "dask", "scheduler"]  # `dask scheduler` of this venv
    worker = [sys.executable, "-m", "dask", "worker"]
    sched_file = tmp_path / "scheduler.json"
    procs = []
    with contextlib.ExitStack() as logs:
        try:
            log = logs.enter_context(open(tmp_path / "scheduler.log", "w"))
            procs.append(subprocess.Popen(
                [*dask, "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                 "--scheduler-file", str(sched_file)], stdout=log, stderr=subprocess.STDOUT,
                env=_env()))
            # The workers and the client wait for the scheduler file themselves.
            for i in range(n):
                log = logs.enter_context(open(tmp_path / f"worker{i}.log", "w"))
                procs.append(subprocess.Popen(
                    [*worker, "--scheduler-file", str(sched_file), "--nthreads", "1",
                     "--host", "127.0.0.1", "--no-dashboard"], stdout=log,
                    stderr=subprocess.STDOUT, env=_env()))
            from dask.distributed import Client
            with Client(scheduler_file=str(sched_file), timeout="300s") as client:
                client.wait_for_workers(n, timeout=90)
                address = client.scheduler.address
            yield address, sched_file
        finally:
            for p in reversed(procs):
                p.terminate()
            for p in reversed(procs):
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


@pytest.mark.slow
def test_sweep_on_a_separate_scheduler_records_failures_and_goes_on(tmp_path):
    """Scheduler and two workers as separate processes; the jobs at scale 3 fail, are
    recorded with their error, and the others complete; the exit status is 1."""
    out = tmp_path / "sw"
    with scheduler_and_workers(tmp_path) as (address, sched_file):
        proc = run_cli("sweep", "sweep_demo", "--import", "sweep_sections", "--seeds", "0-1",
                       "--grid", "sweep_demo.scale=1,3", "--set", "sweep_demo.fail=3",
                       "--scheduler", address, "--out", str(out), "--json")
        assert proc.returncode == 1, proc.stderr
        summary = json.loads(proc.stdout)
        assert (summary["jobs"], summary["ok"], summary["failed"]) == (4, 2, 2)
        err = proc.stderr.strip().splitlines()[-1]
        assert err.startswith("symmotor: error: 2 of 4 sweep job(s) failed"), err
        ds = xr.open_zarr(out / "sweep.zarr").load()
        assert ds["status"].dims == ("seed", "sweep_demo.scale")
        assert list(ds["status"].sel({"sweep_demo.scale": 1.0}).values) == ["ok", "ok"]
        assert list(ds["status"].sel({"sweep_demo.scale": 3.0}).values) == ["failed"] * 2
        assert "demo failure at scale 3" in str(ds["error"].values[0, 1])
        assert list(ds["sweep_demo.value"].sel({"sweep_demo.scale": 1.0}).values) == [1, 2]

        # Rerun through the scheduler file: the completed jobs are skipped, the failed
        # ones run again (and fail again).
        plan = sweep.parse_sweep("sweep_demo", "0-1", ["sweep_demo.scale=1,3"],
                                 {"sweep_demo.fail": "3"}, imports=["sweep_sections"])
        again = sweep.run_sweep(plan, out, scheduler=str(sched_file), progress=False)
        assert (again["ran"], again["skipped"], again["failed"]) == (2, 2, 2), again


@pytest.mark.slow
def test_a_killed_worker_has_its_job_rerun(tmp_path, monkeypatch):
    """SIGKILL the worker process running a job: the job runs again elsewhere and the
    sweep completes with every job; afterwards a rerun runs only the job whose record was
    removed."""
    from dask.distributed import Client, LocalCluster
    monkeypatch.setenv("PYTHONPATH", _env()["PYTHONPATH"])
    # The worker processes start with this process's sys.path (multiprocessing), not
    # necessarily with its environment: this folder goes on both.
    monkeypatch.syspath_prepend(str(HERE))
    plan = sweep.parse_sweep("sweep_demo", "0-1", ["sweep_demo.scale=1,2"],
                             {"sweep_demo.hold": "2"}, imports=["sweep_sections"])
    out, held = tmp_path / "sw", tmp_path / "held"
    os.mkfifo(held)
    monkeypatch.setenv("SWEEP_DEMO_HELD", str(held))   # the workers inherit it
    killed = {}

    def killer(client):
        """Kill the worker that holds a job: it says so through the pipe, then waits
        inside the job until killed."""
        pids = set(client.run(os.getpid).values())
        with open(held) as fifo:   # blocks until the held job writes
            pid, job = fifo.read().split()
        if int(pid) in pids:   # else: checked below, as nothing was killed
            os.kill(int(pid), signal.SIGKILL)
            killed.update(pid=int(pid), job=Path(job))

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, host="127.0.0.1") as cluster, \
            Client(cluster) as client:
        t = threading.Thread(target=killer, args=(client,), daemon=True)
        t.start()
        summary = sweep.run_sweep(plan, out, client=client, progress=False)
        t.join(60)
        assert killed, "no job was held"
        assert (summary["ok"], summary["failed"], summary["ran"]) == (4, 0, 4), summary
        attempts = markers(killed["job"])
        assert len(attempts) == 2 and attempts[0][0] == killed["pid"] != attempts[1][0]
        others = [j for j in (out / "jobs").iterdir() if j != killed["job"]]
        assert all(len(markers(j)) == 1 for j in others)
        ds = sweep.load_store(out)
        assert (ds["status"].values == "ok").all()
        np.testing.assert_allclose(ds["sweep_demo.value"].values, [[1, 2], [2, 4]])

        (others[0] / "job.json").unlink()
        again = sweep.run_sweep(plan, out, client=client, progress=False)
        assert (again["ran"], again["skipped"], again["ok"]) == (1, 3, 4)
        assert len(markers(others[0])) == 2 and len(markers(killed["job"])) == 2
