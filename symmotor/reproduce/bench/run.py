"""``symmotor bench`` end to end: every figure in one JSON-serialisable dict, the growth of
the costs with the forward net's size, and a short report."""
from __future__ import annotations

import os
import statistics

import numpy as np

from symmotor.kernel.build import jit_available
from symmotor.model.params import MoveParams, TargetParams
from symmotor.reproduce.bench.controller import (_controller, _goals, _log, _time_controller,
                                                 bench_controller)
from symmotor.reproduce.bench.gradient import distal_costs
from symmotor.reproduce.bench.machine import _peak_rss_mb, machine_info
from symmotor.reproduce.distal import distal_task1

__all__ = ["cost_growth", "module_growth", "run_benchmark", "summary"]


def cost_growth(fd_sizes=(3, 4, 5), id_nodes=3, moves=4, move=None, repeats=7):
    """Controller and distal-gradient cost against the forward-net size.

    Parameters
    ----------
    fd_sizes : tuple of int
        Centres per input of the forward nets (3, 4, 5 -> 729, 4096, 15625 nodes).
    id_nodes : int
        Centres per input of the inverse nets.
    moves : int
        Reaches timed (through the kernel and through numpy).
    move : MoveParams, optional
        Move timing.
    repeats : int
        Timed kernel runs (median).

    Returns
    -------
    list of dict
        One row per size.
    """
    rows = []
    for n in fd_sizes:
        c = bench_controller(n, id_nodes, moves=moves, repeats=repeats,
                             numpy_repeats=1, move=move, other_paths=False)
        d = distal_costs(n, id_nodes, batch=64, naive_batch=1, repeats=repeats)
        det = c["details"]
        rows.append({"fd_nodes": c["fd_nodes"], "id_nodes": c["id_nodes"],
                     "us_per_step": det["us_per_step"],
                     "cpu_us_per_step": det["cpu_us_per_step"],
                     "realtime_factor": c["realtime_factor"],
                     "numpy_us_per_step": det["numpy_us_per_step"],
                     "numpy_cpu_us_per_step": det["numpy_cpu_us_per_step"],
                     "speedup_vs_numpy": c["speedup_vs_numpy"],
                     "max_state_diff": c["max_state_diff"],
                     "distal_eval_us": 1e6 * d["eval_s"], "distal_grad_us": 1e6 * d["grad_s"],
                     "grad_over_eval": d["grad_over_eval"],
                     "naive_jacobian_ms": 1e3 * d["naive_jacobian_s"]})
        _log(f"growth {c['fd_nodes']}: {det['us_per_step']:.1f} us/step, numpy "
             f"{det['numpy_us_per_step']:.0f} us/step, grad/eval {d['grad_over_eval']:.2f}")
    return rows



def module_growth(counts=(2, 4, 8), fd_nodes=4, id_nodes=3, moves=4, move=None, repeats=5,
                  b_c=40.0):
    """The controller step's cost against the number of modules, in one run.

    Parameters
    ----------
    counts : tuple of int
        Numbers of modules (empty, sharing the work: lambda = 1/n).
    fd_nodes, id_nodes : int
        Centres per input of each module's forward and inverse nets.
    moves : int
        Reaches per timed run.
    move : MoveParams, optional
        Move timing.
    repeats : int
        Timed runs per count (the median is reported), after one untimed run.
    b_c : float
        Curl-field strength [N s/m].

    Returns
    -------
    list of dict
        Per count: ``modules``, ``us_per_step`` (wall) and ``cpu_us_per_step``, through
        the fast kernel (the compiled move where no C compiler is found: ``jit``).
    """
    jit = "fast" if jit_available() else True
    start, goals, rows = np.array(TargetParams().center), _goals(moves), []
    for n in counts:
        ctrl = _controller(fd_nodes, id_nodes, move=move, n=n)
        init, steps = ctrl.state, moves * ctrl.move.n_steps
        walls, cpus = [], []
        for k in range(repeats + 1):
            ctrl.state = init
            wall = _time_controller(ctrl, start, goals, b_c, jit)[0]
            if k:   # the first run compiles
                walls.append(wall)
                cpus.append(_time_controller.cpu)
        rows.append({"modules": n, "jit": jit,
                     "us_per_step": 1e6 * statistics.median(walls) / steps,
                     "cpu_us_per_step": 1e6 * statistics.median(cpus) / steps})
        _log(f"modules {n}: {rows[-1]['cpu_us_per_step']:.2f} us/step CPU")
    return rows


def run_benchmark(quick=False, task1=False, out_dir="out"):
    """All figures of ``symmotor bench`` as one JSON-serialisable dict.

    Parameters
    ----------
    quick : bool
        Small nets and short reaches (seconds; for tests): the figures are then not the
        thesis-scale ones.
    task1 : bool
        Also run :func:`symmotor.reproduce.distal.distal_task1` (a few minutes).
    out_dir : str or Path
        ``symmotor reproduce`` output folder holding (or receiving) the kinematic nets
        used by ``task1``.
    """
    machine = machine_info()
    if quick:
        move = MoveParams(duration=0.2, sim_time=0.2)
        ctl = bench_controller(2, 2, moves=2, repeats=2, numpy_repeats=1, move=move,
                               other_paths=False)
    else:
        ctl = bench_controller()
    ctl["peak_rss_mb"] = _peak_rss_mb()  # the process so far: the controller runs
    if quick:
        distal = distal_costs(2, 2, batch=16, naive_batch=2, repeats=2)
        growth = cost_growth((2,), 2, moves=1, move=move, repeats=1)
        modules = module_growth((2, 3), 2, 2, moves=1, move=move, repeats=1)
    else:
        distal = distal_costs()
        growth = cost_growth()
        modules = module_growth()
    details = ctl.pop("details")
    details["process_peak_rss_mb"] = _peak_rss_mb()  # incl. the explicit Jacobians
    machine["load_average_end"] = list(os.getloadavg())
    out = {"controller": ctl, "distal": distal, "machine": machine, "growth": growth,
           "modules": modules, "details": details, "quick": quick}
    if task1:
        n = 16 if quick else 650
        out["task1_distal"] = distal_task1(out_dir=out_dir, quick=quick, moves=n,
                                           fd_pretrain_moves=n)
        details["process_peak_rss_mb"] = _peak_rss_mb()
    return out


def summary(res):
    """A short human-readable report of :func:`run_benchmark`'s result.

    Parameters
    ----------
    res : dict
        Result of :func:`run_benchmark`.
    """
    c, d, m = res["controller"], res["distal"], res["machine"]
    lines = [f"controller: {c['modules']} modules, {c['fd_nodes']} / {c['id_nodes']} nodes, "
             f"{c['sim_s']:.1f} simulated s in {c['wall_s']:.3f} s: realtime factor "
             f"{c['realtime_factor']:.0f} (numpy {c['numpy_realtime_factor']:.1f}, speedup "
             f"{c['speedup_vs_numpy']:.1f}x), max state difference {c['max_state_diff']:.1e},"
             f" peak RSS {c['peak_rss_mb']:.0f} MB",
             *([f"fast kernel: {f['cpu_us_per_step']:.1f} us/step CPU, "
                f"x{f['speedup_vs_reference']:.2f} the reference kernel, "
                f"x{f['speedup_vs_numpy']:.0f} numpy (CPU time), {f['fraction_of_bound']:.2f} "
                f"of this machine's bound, max relative weight difference "
                f"{f['max_rel_diff']:.1e}"] if (f := c.get("fast")) else []),
             *([f"batch of {b['size']}: {b['us_per_controller_step']:.1f} us per controller "
                f"step, x{b['throughput_vs_fast']:.2f} the same reaches one per call"]
               if (b := c.get("batch")) else []),
             f"distal: eval {1e6 * d['eval_s']:.1f} us, gradient {1e6 * d['grad_s']:.1f} us "
             f"(x{d['grad_over_eval']:.2f}), explicit Jacobian "
             f"{1e3 * d['naive_jacobian_s']:.2f} ms",
             f"machine: {m['cpu']}, {m['cores']} cores, load {m['load_average']}"]
    for r in res.get("growth", []):
        lines.append(f"  {r['fd_nodes']:6d} fd nodes: {r['us_per_step']:7.1f} us/step "
                     f"(x{r['realtime_factor']:.0f} real time), numpy "
                     f"{r['numpy_us_per_step']:.0f} us/step, grad/eval "
                     f"{r['grad_over_eval']:.2f}, explicit Jacobian "
                     f"{r['naive_jacobian_ms']:.2f} ms")
    for r in res.get("modules", []):
        lines.append(f"  {r['modules']:3d} modules: {r['cpu_us_per_step']:7.2f} us/step CPU "
                     f"({r['us_per_step']:.2f} wall)")
    return "\n".join(lines)
