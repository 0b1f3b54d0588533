"""The controller benchmark: the full controller at thesis scale through the compiled
kernels against :class:`~symmotor.reproduce.bench.reference.NumpyReference` on the same reaches, the fast
kernel against this machine's bound, and the batched form against single calls."""
from __future__ import annotations

import sys
import time

import numpy as np

from symmotor.control.controller import Controller, ControllerParams
from symmotor.model.arm import Arm
from symmotor.model.params import TargetParams
from symmotor.model.trajectory import targets
from symmotor.networks.kinematics import ik_grid
from symmotor.networks.rbf import RBFNet
from symmotor.recipes import empty_module
from symmotor.reproduce.bench.machine import machine_probe
from symmotor.reproduce.bench.reference import NumpyReference
from symmotor.kernel.build import jit_available
from symmotor.kernel.inplace import step_work

__all__ = ["STATE_TOL", "FAST_HAND_TOL", "FAST_WEIGHT_RTOL", "ik_net", "bench_controller"]

#: Largest allowed difference between the compiled and the numpy trajectories and weights
#: (rad, rad/s, m, m/s^2, weights) over the benchmark's reaches.
STATE_TOL = 1e-9

#: Largest allowed difference between the hand trajectories of the fast and the reference
#: kernels over the benchmark's reaches [m].
FAST_HAND_TOL = 1e-9

#: Largest allowed difference between the final weights of the fast and the reference
#: kernels, relative to the largest reference weight of each matrix.
FAST_WEIGHT_RTOL = 1e-10


def _log(*msg):
    print("[bench]", *msg, file=sys.stderr, flush=True)


def ik_net(kp=None):
    """A 49-node inverse kinematic net (7.3.2) with least-squares weights fitted to the
    exact IK on a 5 mm workspace mesh: a stand-in for the learned net, so the benchmark
    does not depend on kinematic training.

    Parameters
    ----------
    kp : KinematicParams, optional
        Kinematic parameters (grid); thesis defaults.
    """
    net = RBFNet(ik_grid(kp), 2, name="ik")
    xs = np.arange(-0.20, 0.2001, 0.005)
    ys = np.arange(0.15, 0.5501, 0.005)
    mesh = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    return net.fit_lstsq(mesh, Arm().ik(mesh))


def _controller(fd_nodes, id_nodes, move=None, params=None, n=2):
    """``n`` empty modules sharing the work (lambda = 1/n, sigma^2 = .3), so that all learn
    at (nearly) every step: the kernel's boundary-layer skip saves little."""
    mods = [empty_module(fd_nodes, id_nodes, name=str(i)) for i in range(n)]
    return Controller(mods, ik=ik_net(), params=params or ControllerParams(),
                      strategy="softmax", move=move, lam=np.full(n, 1.0 / n),
                      sig2=np.full(n, 0.30))


def _goals(n_moves):
    goals = targets()
    return [goals[(3 * j) % len(goals)] for j in range(n_moves)]



def _time_controller(ctrl, start, goals, b_c, jit):
    runs = []
    t0, c0 = time.perf_counter(), time.process_time()
    for g in goals:
        runs.append(ctrl.run_move(start, g, field={"b_c": b_c}, jit=jit))
    _time_controller.cpu = time.process_time() - c0
    return time.perf_counter() - t0, runs


def _numpy_diffs(runs, final, ref):
    """Largest absolute differences from the numpy reference ``ref``: per reach over the
    recorded signals, then per module over the final inverse and forward weights."""
    diffs = [np.max(np.abs(np.c_[run["x"], run["xd"], run["xdd"], run["xdd_hat"], run["u"],
                                 run["lam"]] - d.T)) for run, d in zip(runs, ref["diags"])]
    for W, V, Wr, Vr in zip(final.W, final.V, ref["Ws"], ref["Vs"]):
        diffs += [np.max(np.abs(W - Wr)), np.max(np.abs(V - Vr))]
    return diffs


def _time_numpy(ctrl, init, start, goals, b_c):
    ref = NumpyReference(ctrl)
    arm = Arm(ctrl.arm_params)
    Ws, Vs = [W.copy() for W in init.W], [V.copy() for V in init.V]
    lam, sig2 = init.lam.copy(), init.sig2.copy()
    Wk = ctrl.ik.W if ctrl.ik is not None else np.zeros((0, 0))
    hyper = ctrl.hyper({"b_c": b_c})
    diags = []
    t0, c0 = time.perf_counter(), time.process_time()
    for g in goals:
        s0 = np.r_[arm.ik(np.asarray(start)), 0.0, 0.0]
        _, Ws, Vs, lam, sig2, d = ref.move(s0, Ws, Vs, lam, sig2, np.r_[start, g], Wk, hyper)
        diags.append(d)
    _time_numpy.cpu = time.process_time() - c0
    return time.perf_counter() - t0, {"Ws": Ws, "Vs": Vs, "lam": lam, "sig2": sig2,
                                      "diags": diags}


def bench_controller(fd_nodes=4, id_nodes=3, moves=8, repeats=5, numpy_repeats=3,
                     b_c=40.0, move=None, other_paths=True):
    """Time the compiled kernel and the numpy reference on the same reaches.

    Parameters
    ----------
    fd_nodes, id_nodes : int
        Centres per input of the forward and inverse dynamic nets (4 -> 4096, 3 -> 729).
    moves : int
        Reaches per run (each ``move.sim_time`` simulated seconds).
    repeats, numpy_repeats : int
        Timed runs of the kernel and of the numpy reference (medians are reported).
    b_c : float
        Curl-field strength [N s/m].
    move : MoveParams, optional
        Move timing (thesis default).
    other_paths : bool
        Also time the unrolled compiled move (``jit=True``) and the interpreted one.

    Returns
    -------
    dict
        Figures of the ``controller`` block plus details.
    """
    ctrl = _controller(fd_nodes, id_nodes, move=move)
    init = ctrl.state
    start = np.array(TargetParams().center)
    goals = _goals(moves)
    sim_s = moves * ctrl.move.sim_time
    t0 = time.perf_counter()
    jit = "kernel" if jit_available() else False
    ctrl.move_function(jit=jit)
    build_s = time.perf_counter() - t0
    _log(f"controller {fd_nodes ** 6}/{id_nodes ** 6} nodes: kernel built in {build_s:.1f} s")
    fast_jit = "fast" if jit_available() else None
    if fast_jit:
        t0 = time.perf_counter()
        ctrl.move_function(jit=fast_jit)
        fast_build_s = time.perf_counter() - t0
        _log(f"fast kernel built in {fast_build_s:.1f} s")
    walls, cpus, runs, applied = [], [], None, 0
    f_walls, f_cpus, f_runs, f_final = [], [], None, None
    for r in range(repeats):  # reference and fast kernels alternate: the same load
        ctrl.state = init
        wall, runs = _time_controller(ctrl, start, goals, b_c, jit)
        walls.append(wall)
        cpus.append(_time_controller.cpu)
        final = ctrl.state
        if fast_jit:
            ctrl.state = init
            wall, f_runs = _time_controller(ctrl, start, goals, b_c, fast_jit)
            f_walls.append(wall)
            f_cpus.append(_time_controller.cpu)
            f_final = ctrl.state
    kernel = ctrl.move_function(jit=jit)
    applied = getattr(kernel, "applied", None)
    ctrl.state = final
    _log(f"kernel: {sim_s:.1f} simulated s in {np.median(walls):.3f} s (median of {repeats})")
    np_walls, np_cpus, ref = [], [], None
    for r in range(numpy_repeats):
        wall, ref = _time_numpy(ctrl, init, start, goals, b_c)
        np_walls.append(wall)
        np_cpus.append(_time_numpy.cpu)
    _log(f"numpy: {sim_s:.1f} simulated s in {np.median(np_walls):.3f} s")
    diffs = _numpy_diffs(runs, final, ref)
    diffs += [np.max(np.abs(final.lam - ref["lam"])), np.max(np.abs(final.sig2 - ref["sig2"]))]
    wall, np_wall = float(np.median(walls)), float(np.median(np_walls))
    out = {"modules": ctrl.n, "fd_nodes": ctrl.modules[0].fd.grid.n_nodes,
           "id_nodes": ctrl.modules[0].id.grid.n_nodes, "sim_s": sim_s, "wall_s": wall,
           "realtime_factor": sim_s / wall, "numpy_realtime_factor": sim_s / np_wall,
           "speedup_vs_numpy": np_wall / wall, "max_state_diff": float(max(diffs))}
    steps = moves * ctrl.move.n_steps
    cpu, np_cpu = float(np.median(cpus)), float(np.median(np_cpus))
    details = {"path": f"Controller.run_move(jit={jit!r})", "kernel_build_s": build_s,
               "wall_s_runs": walls, "numpy_wall_s_runs": np_walls,
               "cpu_s_runs": cpus, "numpy_cpu_s_runs": np_cpus,
               "realtime_factor_range": [sim_s / max(walls), sim_s / min(walls)],
               "realtime_factor_cpu": sim_s / cpu, "numpy_realtime_factor_cpu": sim_s / np_cpu,
               "us_per_step": 1e6 * wall / steps, "cpu_us_per_step": 1e6 * cpu / steps,
               "numpy_us_per_step": 1e6 * np_wall / steps,
               "numpy_cpu_us_per_step": 1e6 * np_cpu / steps,
               "state_tolerance": STATE_TOL, "agree": bool(max(diffs) <= STATE_TOL),
               "moves": moves, "b_c": b_c, "steps_per_move": ctrl.move.n_steps}
    if applied is not None:
        details["rank_one_updates_applied_last_move"] = [int(a) for a in applied]
    if fast_jit:
        out["fast"] = _fast_figures(ctrl.move_function(jit=fast_jit), runs, final, f_runs,
                                    f_final, f_walls, f_cpus, walls, cpus, np_wall, np_cpu,
                                    ref, sim_s, steps, fast_build_s)
    else:
        out["fast"] = None
        out["fast_reason"] = "no C compiler: the kernels are not available"
    if fast_jit:
        out["batch"] = bench_batch(ctrl, start, goals, b_c, repeats=repeats)
    else:
        out["batch"] = None
        out["batch_reason"] = "no C compiler: the kernels are not available"
    if other_paths:
        for name, j in (("compiled_move", True), ("interpreted_move", False)):
            ctrl.move_function(jit=j)
            ctrl.state = init
            w, _ = _time_controller(ctrl, start, goals, b_c, j)
            details[f"{name}_realtime_factor"] = sim_s / w
            _log(f"{name}: realtime factor {sim_s / w:.1f}")
    out["details"] = details
    return out


def bench_batch(ctrl, start, goals, b_c, repeats=5):
    """The batched form beside single calls, in the fast kernel: ``len(goals)`` independent
    controllers (one state each, a reach to its own goal) stepped by one
    :meth:`~symmotor.control.controller.Controller.run_moves` call, against the same
    reaches one controller per call (CPU time, median of ``repeats``, the two alternating).

    Returns
    -------
    dict
        ``size``, ``us_per_controller_step`` (batched), ``single_us_per_controller_step``,
        ``throughput_vs_fast`` (single time over batched time) and ``identical`` (the two
        give the same numbers, bit for bit).
    """
    B, init = len(goals), ctrl.state
    kw = {"starts": [start] * B, "goals": goals, "fields": [{"b_c": b_c}] * B}
    batched, single = [], []
    for _ in range(repeats):
        c0 = time.process_time()
        st_b, runs_b = ctrl.run_moves([init] * B, **kw, jit="fast")
        batched.append(time.process_time() - c0)
        c0 = time.process_time()
        one = [ctrl.run_moves([init], [start], [g], [{"b_c": b_c}], jit="fast")
               for g in goals]
        single.append(time.process_time() - c0)
    same = all(np.array_equal(a["x"], r[1][0]["x"]) and all(
        np.array_equal(p, q) for p, q in zip(s.V + s.W, r[0][0].V + r[0][0].W))
        for a, s, r in zip(runs_b, st_b, one))
    steps = B * ctrl.move.n_steps
    t_b, t_1 = float(np.median(batched)), float(np.median(single))
    _log(f"batch of {B}: {1e6 * t_b / steps:.1f} us per controller step, "
         f"x{t_1 / t_b:.2f} the same reaches one per call")
    return {"size": B, "us_per_controller_step": 1e6 * t_b / steps,
            "single_us_per_controller_step": 1e6 * t_1 / steps,
            "throughput_vs_fast": t_1 / t_b, "identical": bool(same),
            "cpu_s_runs": batched, "single_cpu_s_runs": single,
            "path": "Controller.run_moves (fast kernel, InplaceKernel.batch)"}


def _fast_figures(fast, runs, final, f_runs, f_final, f_walls, f_cpus, walls, cpus,
                  np_wall, np_cpu, ref, sim_s, steps, build_s):
    """The ``fast`` block of :func:`bench_controller`: timings of the fast kernel beside the
    reference kernel's and numpy's (same run), its differences from both, and the fraction
    of this machine's bound (:func:`machine_probe`, :func:`step_work`) it reaches."""
    hand = max(float(np.max(np.abs(a["x"] - b["x"]))) for a, b in zip(runs, f_runs))
    rel = []
    for Wr, Wf in zip(list(final.W) + list(final.V), list(f_final.W) + list(f_final.V)):
        rel.append(float(np.max(np.abs(Wf - Wr)) / max(np.max(np.abs(Wr)), 1e-300)))
    np_diff = _numpy_diffs(f_runs, f_final, ref)
    wall, cpu = float(np.median(f_walls)), float(np.median(f_cpus))
    ref_wall, ref_cpu = float(np.median(walls)), float(np.median(cpus))
    work = step_work(fast, fast.applied)
    weights_bytes = 8 * sum(fast.step.numel_out(k) for _, k in fast.weights)
    probe = machine_probe(working_set_bytes=weights_bytes or 160_000)
    t_fma = work["madds"] / probe["fma_per_s"]
    t_mem = work["bytes"] / probe["working_set_bandwidth"]
    bound_s = max(t_fma, t_mem)
    cpu_step = cpu / steps
    _log(f"fast kernel: {sim_s:.1f} simulated s in {wall:.3f} s, x{ref_cpu / cpu:.2f} the "
         f"reference kernel (CPU), {1e6 * cpu_step:.1f} us/step, bound "
         f"{1e6 * bound_s:.2f} us/step")
    return {"us_per_step": 1e6 * wall / steps, "cpu_us_per_step": 1e6 * cpu_step,
            "realtime_factor": sim_s / wall, "realtime_factor_cpu": sim_s / cpu,
            "speedup_vs_reference": ref_cpu / cpu, "speedup_vs_reference_wall": ref_wall / wall,
            "speedup_vs_numpy": np_cpu / cpu, "speedup_vs_numpy_wall": np_wall / wall,
            "max_rel_diff": max(rel), "max_hand_diff_m": hand,
            "max_diff_vs_numpy": float(max(np_diff)),
            "agree": bool(hand <= FAST_HAND_TOL and max(rel) <= FAST_WEIGHT_RTOL),
            "tolerances": {"hand_m": FAST_HAND_TOL, "weight_rtol": FAST_WEIGHT_RTOL},
            "fraction_of_bound": bound_s / cpu_step,
            "bound": {"us_per_step": 1e6 * bound_s, "fma_us": 1e6 * t_fma,
                      "memory_us": 1e6 * t_mem, "limited_by": "bandwidth" if t_mem >= t_fma
                      else "multiply-adds", "work_per_step": work, "probe": probe},
            "wall_s_runs": f_walls, "cpu_s_runs": f_cpus, "build_s": build_s,
            "path": "Controller.run_move(jit='fast')", "flags": list(fast.flags)}


