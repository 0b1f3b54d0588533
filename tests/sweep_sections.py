"""A test-only reproduce section for the sweep tests: ``sweep_demo``, cheap and
deterministic, with ``--set sweep_demo.*`` options (``scale``, ``fail`` at that scale,
``hold`` at that scale). Sweep workers import it by name (``--import sweep_sections``), so this folder
must be on their ``PYTHONPATH``; the tests import it as ``tests.sweep_sections``.

Each attempt leaves a marker ``started.<pid>.<ns>`` in the job's folder, so a test can
tell which worker runs a job and how often it ran. With ``hold=S`` the first attempt of
the job at seed 0 and scale S writes ``<pid> <job folder>`` into the named pipe
``$SWEEP_DEMO_HELD`` (the write completes when the test reads it) and waits until its
worker is killed: a fault injected at an event, not after a delay. A later attempt runs
through.
"""
import math
import os
import time

from symmotor.reproduce.report import OPTIONS, SECTIONS, option, section


def _number(key, value):
    if not math.isfinite(float(value)):
        raise ValueError("must be finite")


def sweep_demo(ctx):
    """value = scale * (seed + 1), a nested dict, a short list, strings and a bool."""
    first = not list(ctx.out.glob("started.*"))
    (ctx.out / f"started.{os.getpid()}.{time.time_ns()}").touch()
    scale = float(ctx.options.get("sweep_demo.scale", 1))
    if first and ctx.seed == 0 and float(ctx.options.get("sweep_demo.hold", "nan")) == scale:
        with open(os.environ["SWEEP_DEMO_HELD"], "w") as fifo:   # blocks for the reader
            fifo.write(f"{os.getpid()} {ctx.out}\n")
        time.sleep(600)   # until the test kills this worker; a guard if it never does
        raise RuntimeError("held for 600 s and not killed")
    if float(ctx.options.get("sweep_demo.fail", 0)) == scale:
        raise RuntimeError(f"demo failure at scale {scale:g}")
    value = scale * (ctx.seed + 1)
    ctx.row("demo value", "-", value)
    return {"value": value,
            "nested": {"square": value ** 2, "label": "big" if value > 2 else "small"},
            "xy": [ctx.seed, scale], "long": list(range(50)), "flag": value > 2,
            "nothing": None}


if "sweep_demo" not in SECTIONS:
    if "sweep_demo.*" not in OPTIONS:
        option("sweep_demo.*", _number)
    section("sweep_demo", title="Sweep test section", order=900,
            options=("sweep_demo.*",))(sweep_demo)
