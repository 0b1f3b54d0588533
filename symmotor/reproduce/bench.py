"""``symmotor bench``: the compiled controller against a vectorised numpy step, and the
cost of the distal teacher's gradient (the thesis's two compute limits, 7.6 and 7.4.2).

What is measured
----------------
controller
    The full controller at thesis scale (2 modules, 4096-node forward and 729-node
    inverse dynamic nets, a 49-node inverse kinematic net, learning and gating on, 5 ms
    updates, RK4 arm between them with the inverse models recomputed at every stage)
    for a fixed number of reaches, through :meth:`Controller.run_move` with
    ``jit="kernel"`` (:class:`symmotor.kernel.inplace.InplaceKernel`). In the same run, the
    same reaches through :class:`NumpyReference`, the benchmark's reference
    implementation: a straightforward numpy step vectorised over nodes. Both must give
    the same trajectory and weights within :data:`STATE_TOL`.
distal
    One evaluation of both dynamic nets (inverse net, then forward net at its command,
    and the cost (7.6)) against the gradient of (7.6) with respect to the inverse net's
    weights by reverse AD, and against the thesis's route (3.4, 7.6): the Jacobian
    ``dxhat/dw`` formed explicitly as the node-by-node contributions
    ``V (dg_fd/du) (du/dw)`` - an ``N_fd x N_id n_out`` array - then multiplied by the
    error.
growth
    The same figures for 3^6, 4^6 and 5^6 forward-net nodes.

Numbers depend on the machine and on its load; :func:`machine_info` records both.
"""
from __future__ import annotations

import ctypes
import os
import platform
import resource
import subprocess
import sys
import time

import casadi as ca
import numpy as np

from symmotor.control.controller import Controller, ControllerParams
from symmotor.model.arm import Arm
from symmotor.model.params import MoveParams, TargetParams
from symmotor.model.simulate import rk4
from symmotor.model.trajectory import targets
from symmotor.networks.kinematics import ik_grid
from symmotor.networks.rbf import RBFNet
from symmotor.recipes import empty_module
from symmotor.reproduce.distal import distal_task1
from symmotor.kernel.build import compiled, compiled_c, jit_available, kernel_flags
from symmotor.kernel.helpers import helpers
from symmotor.kernel.inplace import step_work

__all__ = ["STATE_TOL", "FAST_HAND_TOL", "FAST_WEIGHT_RTOL", "NumpyReference", "ik_net",
           "machine_probe", "bench_controller", "distal_functions",
           "distal_costs", "cost_growth", "machine_info", "run_benchmark",
           "summary"]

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


# -- the benchmark's reference implementation -------------------------------------------
class NumpyReference:
    """The benchmark's reference implementation: the controller's 5 ms step in plain
    numpy, vectorised over nodes (no Python loop per node), with the same RK4 stages.

    This is deliberately a second, hand-written copy of the step equations of
    :meth:`symmotor.control.controller.Controller.step_function` (5.1-5.10, 7.7, 8.4, the arm
    (4.3)-(4.11)), used only to time a fair numpy implementation and to cross-check the
    compiled path. It supports what the benchmark runs: the ``softmax`` and ``fixed``
    gating strategies and feedback-error learning.

    Parameters
    ----------
    ctrl : Controller
        Controller whose parameters, grids, arm, move timing and inverse kinematic net
        are used.
    """

    def __init__(self, ctrl: Controller):
        if ctrl.strategy.name not in ("softmax", "fixed"):
            raise ValueError(f"NumpyReference supports the softmax and fixed strategies, "
                             f"not {ctrl.strategy.name!r}")
        if ctrl.params.id_rule != "feedback":
            raise ValueError("NumpyReference implements feedback-error learning only")
        if ctrl.plant.field.names != ("b_c",):
            raise ValueError("NumpyReference implements the curl field only, not "
                             f"{ctrl.plant.field.name!r}")
        self.ctrl = ctrl
        self.p = ctrl.arm_params
        self.softmax = ctrl.strategy.name == "softmax"
        self.fd_error = ctrl.strategy.fd_error or ctrl.params.fd_error
        self.fd_grid = ctrl.modules[0].fd.grid
        self.id_grid = ctrl.modules[0].id.grid
        for m in ctrl.modules:
            if m.fd.grid != self.fd_grid or m.id.grid != self.id_grid:
                raise ValueError("NumpyReference needs modules sharing their grids")
        self.ik_grid = ctrl.ik.grid if ctrl.ik is not None else None
        self.K, self.B = np.asarray(self.p.K, float), np.asarray(self.p.B, float)
        self._axes = {}

    # networks ---------------------------------------------------------------------------
    def _act(self, grid, u):
        """Separable Gaussian activations (3.3): the 1-D Gaussians of every input in one
        array operation, then their outer products."""
        key = id(grid)
        if key not in self._axes:
            n = max(grid.nodes)
            c = np.full((grid.n_in, n), np.inf)  # exp(-inf) = 0 pads unequal axes
            for k, nk in enumerate(grid.nodes):
                c[k, :nk] = np.arange(nk)
            self._axes[key] = (np.array(grid.lower), 1.0 / grid.delta, c, grid.width,
                               grid.nodes, grid)  # (holding grid keeps its id unique)
        lower, inv_delta, c, width, nodes, _ = self._axes[key]
        z = (u - lower) * inv_delta
        G = np.exp(-(z[:, None] - c) ** 2 / width)
        g = G[0, :nodes[0]]
        for k in range(1, len(nodes)):
            g = np.multiply.outer(g, G[k, :nodes[k]]).ravel()
        return g

    def _ik(self, x, Wk):
        if self.ik_grid is not None:
            return Wk @ self._act(self.ik_grid, x)
        p = self.p
        c2 = (x[0] ** 2 + x[1] ** 2 - p.l1 ** 2 - p.l2 ** 2) / (2 * p.l1 * p.l2)
        q2 = np.arccos(c2)
        q1 = np.arctan2(x[1], x[0]) - np.arctan2(p.l2 * np.sin(q2), p.l1 + p.l2 * np.cos(q2))
        return np.array([q1, q2])

    # arm --------------------------------------------------------------------------------
    def _kin(self, q, dq):
        p = self.p
        s1, c1 = np.sin(q[0]), np.cos(q[0])
        s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        x = np.array([p.l1 * c1 + p.l2 * c12, p.l1 * s1 + p.l2 * s12])
        J = np.array([[-p.l1 * s1 - p.l2 * s12, -p.l2 * s12],
                      [p.l1 * c1 + p.l2 * c12, p.l2 * c12]])
        return x, J, J @ dq

    def _accel(self, q, dq, u, force, J):
        p = self.p
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        h11 = (p.m1 * p.l1cm ** 2 + p.m2 * (p.l1 ** 2 + p.l2cm ** 2 + 2 * p.l1 * p.l2cm * c2)
               + p.I1 + p.I2)
        h12 = p.m2 * (p.l2cm ** 2 + p.l1 * p.l2cm * c2) + p.I2
        h22 = p.m2 * p.l2cm ** 2 + p.I2
        h = p.m2 * p.l1 * p.l2cm * s2
        cdq = np.array([-h * dq[1] * dq[0] - h * (dq[0] + dq[1]) * dq[1], h * dq[0] * dq[0]])
        tau = self.K @ (u - q) - self.B @ dq + J.T @ force - cdq
        det = h11 * h22 - h12 * h12
        return np.array([h22 * tau[0] - h12 * tau[1], -h12 * tau[0] + h11 * tau[1]]) / det

    def _arm_rhs(self, s, xd, Ws, lam, Wk, b_c):
        q, dq = s[:2], s[2:]
        x, J, xdot = self._kin(q, dq)
        g_id = self._act(self.id_grid, np.concatenate((x, xdot, xd)))
        u = self._ik(xd, Wk)
        for i, W in enumerate(Ws):
            u = u + lam[i] * (W @ g_id)
        force = b_c * np.array([-xdot[1], xdot[0]])
        return np.concatenate((dq, self._accel(q, dq, u, force, J))), u, x, xdot, J, g_id

    # learning ---------------------------------------------------------------------------
    @staticmethod
    def _step_size(err, alpha, tol, ramp):
        if ramp > 0:
            s = min(max((err - tol) / ramp, 0.0), 1.0)
            return alpha * s * s * (3 - 2 * s)
        return 0.0 if err < tol else alpha

    def _min_jerk(self, t, x0, xf):
        T = self.ctrl.move.duration
        s = min(max(t / T, 0.0), 1.0)
        return x0 + (xf - x0) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)

    def step(self, k, s, Ws, Vs, lam, sig2, target, Wk, h):
        """One 5 ms step at ``t = k dt``; updates ``Ws``/``Vs`` in place and returns
        ``(s', lam', sig2', diag)``.

        Parameters
        ----------
        k : int
            Step index within the reach.
        s : ndarray
            Arm state (q1, q2, dq1, dq2).
        Ws, Vs : list of ndarray
            Inverse and forward model weights, (2, n_nodes) each.
        lam, sig2 : ndarray
            Responsibilities and variances.
        target : ndarray
            Start and goal of the reach (4,).
        Wk : ndarray
            Inverse kinematic net weights.
        h : dict
            Hyper-parameters by name (:attr:`Controller.hyper_names`).
        """
        c, p, dt = self.ctrl, self.p, self.ctrl.move.dt
        gp = c.strategy.params
        t = k * dt
        x0, xf = target[:2], target[2:]
        xd = self._min_jerk(t, x0, xf)
        q, dq = s[:2], s[2:]
        sdot, u, x, xdot, J, g_id = self._arm_rhs(s, xd, Ws, lam, Wk, h["b_c"])
        s1, c1 = np.sin(q[0]), np.cos(q[0])
        s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        w1, w12 = dq[0], dq[0] + dq[1]
        Jdot = np.array([[-p.l1 * c1 * w1 - p.l2 * c12 * w12, -p.l2 * c12 * w12],
                         [-p.l1 * s1 * w1 - p.l2 * s12 * w12, -p.l2 * s12 * w12]])
        xdd = Jdot @ dq + J @ sdot[2:]
        g_fd = self._act(self.fd_grid, np.concatenate((x, xdot, u)))
        est = [V @ g_fd for V in Vs]
        blended = sum(lam[i] * est[i] for i in range(len(Vs)))
        sq_err = np.array([np.sum((xdd - e) ** 2) for e in est])
        if self.softmax:
            a = -sq_err / sig2
            w = np.exp(a - a.max())
            dlam = (-lam + w / w.sum()) / gp.tau_lambda
        else:
            dlam = 0 * lam
        dsig2 = lam / gp.tau_sigma * (-sig2 + gp.variance_alpha * sq_err)
        pos_err = np.linalg.norm(xd - x)
        u_err = self._ik(xd, Wk) - self._ik(x, Wk)
        for i in range(len(Ws)):
            li = max(lam[i], 1e-12)
            r_id = self._step_size(pos_err, h["alpha_id"], h["tol_id"] / li, h["ramp_id"])
            e = xdd - (blended if self.fd_error == "blended" else est[i])
            r_fd = self._step_size(np.linalg.norm(e), h["alpha_fd"], h["tol_fd"] / li,
                                   h["ramp_fd"])
            Ws[i] += dt * np.outer(lam[i] * r_id / dt * u_err, g_id)
            Vs[i] += dt * np.outer(lam[i] * r_fd / dt * e, g_fd)
        lam2 = lam + h["gate_on"] * ((lam + dt * dlam) - lam)
        sig2_2 = sig2 + dt * dsig2
        hs = dt / c.params.substeps
        f = lambda ss, tt: self._arm_rhs(ss, self._min_jerk(tt, x0, xf), Ws, lam2, Wk,  # noqa
                                         h["b_c"])[0]
        sk = rk4(f, s, t, hs, c.params.substeps)
        return sk, lam2, sig2_2, np.concatenate((x, xd, xdd, blended, u, lam))

    def move(self, s0, Ws, Vs, lam, sig2, target, Wk, hyper):
        """One reach of ``move.n_steps`` steps; same arguments and outputs as the
        controller's move function (``z`` omitted): ``(s, Ws, Vs, lam, sig2, diag)``
        with ``diag`` of shape (10 + n, n_steps). ``Ws``/``Vs`` are copied.

        Parameters
        ----------
        s0 : array-like
            Initial arm state.
        Ws, Vs : list of array-like
            Inverse and forward model weights.
        lam, sig2 : array-like
            Responsibilities and variances.
        target : array-like
            Start and goal (4,).
        Wk : array-like
            Inverse kinematic net weights.
        hyper : array-like
            Hyper-parameter vector (:meth:`Controller.hyper`).
        """
        h = dict(zip(self.ctrl.hyper_names, np.asarray(hyper, float)))
        Ws = [np.array(W, float) for W in Ws]
        Vs = [np.array(V, float) for V in Vs]
        s, lam, sig2 = (np.array(a, float).ravel() for a in (s0, lam, sig2))
        target, Wk = np.asarray(target, float).ravel(), np.asarray(Wk, float)
        diags = []
        for k in range(self.ctrl.move.n_steps):
            s, lam, sig2, d = self.step(k, s, Ws, Vs, lam, sig2, target, Wk, h)
            diags.append(d)
        return s, Ws, Vs, lam, sig2, np.array(diags).T


# -- the controller benchmark -------------------------------------------------------------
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


def _controller(fd_nodes, id_nodes, move=None, params=None):
    """Two empty modules sharing the work (lambda = [.5, .5], sigma^2 = [.3, .3]), so that
    both learn at (nearly) every step: the kernel's boundary-layer skip saves little."""
    mods = [empty_module(fd_nodes, id_nodes, name=str(i)) for i in range(2)]
    return Controller(mods, ik=ik_net(), params=params or ControllerParams(),
                      strategy="softmax", move=move, lam=[0.5, 0.5], sig2=[0.30, 0.30])


def _goals(n_moves):
    goals = targets()
    return [goals[(3 * j) % len(goals)] for j in range(n_moves)]


#: The probe loops, after the fast kernel's ``vector.h`` (:func:`machine_probe`).
_PROBE_C = r"""
#include <string.h>
double symmotor_fma_probe(long long reps) {
  /* 12 independent chains of vector multiply-adds */
  symmotor_vd a[12], m, b;
  long long r;
  int i, l;
  double out = 0;
  for (l = 0; l < SYMMOTOR_LANES; ++l) { m[l] = 0.999999; b[l] = 1e-9; }
  for (i = 0; i < 12; ++i) for (l = 0; l < SYMMOTOR_LANES; ++l) a[i][l] = 1e-3 * (i + l);
  for (r = 0; r < reps; ++r) {
    for (i = 0; i < 12; ++i) a[i] = a[i] * m + b;
  }
  for (i = 0; i < 12; ++i) for (l = 0; l < SYMMOTOR_LANES; ++l) out += a[i][l];
  return out;
}
int symmotor_lanes(void) { return SYMMOTOR_LANES; }
double symmotor_rw_probe(double* x, long long n, long long reps) {
  /* read and write every number of x once per pass (one multiply-add each) */
  long long r, i;
  for (r = 0; r < reps; ++r) for (i = 0; i < n; ++i) x[i] = x[i] * 0.999999 + 1e-9;
  return x[n / 2];
}
"""


def _best_cpu(fn, repeats=5):
    """Smallest CPU time of ``fn()`` over ``repeats`` calls (the least disturbed)."""
    best = np.inf
    for _ in range(repeats):
        c0 = time.process_time()
        fn()
        best = min(best, time.process_time() - c0)
    return max(best, 1e-9)


def machine_probe(working_set_bytes=160_000, memory_bytes=64 * 2 ** 20):
    """This machine's multiply-add throughput and bandwidths, measured by a small C loop
    compiled with the fast kernel's flags (CPU time, best of 5).

    Parameters
    ----------
    working_set_bytes : int
        Size of the array read and written at ``working_set_bandwidth`` (the step's
        weights: it decides which cache level is measured).
    memory_bytes : int
        Size of the array of ``memory_bandwidth`` (larger than the caches).

    Returns
    -------
    dict
        ``fma_per_s`` (double multiply-adds per second, vectorised, 12 independent
        chains), ``working_set_bandwidth`` and ``memory_bandwidth`` (bytes read plus
        bytes written per second), the sizes, the vector lanes and the flags.
    """
    lib = compiled_c("symmotor_probe", helpers().source("vector.h") + _PROBE_C)
    lib.symmotor_fma_probe.argtypes = [ctypes.c_longlong]
    lib.symmotor_fma_probe.restype = ctypes.c_double
    lib.symmotor_rw_probe.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.c_longlong,
                                      ctypes.c_longlong]
    lib.symmotor_rw_probe.restype = ctypes.c_double
    lanes = int(lib.symmotor_lanes())
    reps = 2_000_000
    t = _best_cpu(lambda: lib.symmotor_fma_probe(reps))
    out = {"fma_per_s": reps * 12 * lanes / t, "lanes": lanes}
    for key, size, total in (("working_set_bandwidth", working_set_bytes, 400e6),
                             ("memory_bandwidth", memory_bytes, 1e9)):
        n = max(int(size) // 8, 64)
        x = np.full(n, 0.5)
        passes = max(int(total // (16 * n)), 1)
        ptr = x.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        t = _best_cpu(lambda: lib.symmotor_rw_probe(ptr, n, passes), repeats=3)
        out[key] = 16.0 * n * passes / t
        out[key.replace("bandwidth", "bytes")] = 8 * n
    out["flags"] = list(kernel_flags("fast"))
    return out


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


# -- the distal teacher's gradient ------------------------------------------------------
def distal_functions(fd_nodes=4, id_nodes=3):
    """CasADi Functions of the distal teacher's cost (7.6) through both dynamic nets.

    ``u = W g_id(x, xdot, x_d)`` (inverse net), ``xhat = V g_fd(x, xdot, u)`` (forward
    net), ``E = 1/2 ||xdd_d - xhat||^2``. Inputs ``(p, W, V)`` with ``p = [x, xdot, x_d,
    xdd_d]`` (8). Returns ``(eval, grad, naive)``: ``E``; ``(E, dE/dW)`` by reverse AD;
    ``(E, dE/dW)`` by the thesis's route, the explicit node-by-node Jacobian
    ``dxhat/dw = V (dg_fd/du) (du/dw)`` (an ``N_fd x 2 N_id`` array of contributions).

    Parameters
    ----------
    fd_nodes, id_nodes : int
        Centres per input of the forward and inverse nets.
    """
    m = empty_module(fd_nodes, id_nodes)
    n_fd, n_id = m.fd.grid.n_nodes, m.id.grid.n_nodes
    p = ca.MX.sym("p", 8)
    W, V = ca.MX.sym("W", 2, n_id), ca.MX.sym("V", 2, n_fd)
    x, xdot, xd, xdd_d = p[0:2], p[2:4], p[4:6], p[6:8]
    u = ca.mtimes(W, m.id.grid.activations(ca.vertcat(x, xdot, xd)))
    g_fd = m.fd.grid.activations(ca.vertcat(x, xdot, u))
    xhat = ca.mtimes(V, g_fd)
    E = 0.5 * ca.sumsqr(xdd_d - xhat)
    f_eval = ca.Function("distal_eval", [p, W, V], [E], ["p", "W", "V"], ["E"])
    f_grad = ca.Function("distal_grad", [p, W, V], [E, ca.gradient(E, W)],
                         ["p", "W", "V"], ["E", "dE_dW"])
    ug = ca.MX.sym("u", 2)
    g_u = m.fd.grid.activations(ca.vertcat(x, xdot, ug))
    Gu = ca.Function("dg_du", [p, ug], [ca.densify(ca.jacobian(g_u, ug))])(p, u)  # N_fd x 2
    Uw = ca.densify(ca.jacobian(u, W))              # 2 x 2 N_id
    contrib = ca.mtimes(Gu, Uw)                     # N_fd x 2 N_id: every node pair
    dxdw = ca.mtimes(V, contrib)                    # 2 x 2 N_id
    grad = -ca.mtimes(dxdw.T, xdd_d - xhat)
    f_naive = ca.Function("distal_naive", [p, W, V], [E, ca.reshape(grad, 2, n_id)],
                          ["p", "W", "V"], ["E", "dE_dW"])
    return f_eval, f_grad, f_naive


def _samples(n, rng):
    lo = np.array([-0.2, 0.15, -0.3, -0.3, -0.2, 0.15, -1.0, -1.0])
    hi = np.array([0.2, 0.55, 0.3, 0.3, 0.2, 0.55, 1.0, 1.0])
    return lo[:, None] + (hi - lo)[:, None] * rng.random((8, n))


def _per_call(f, args, batch, repeats):
    f(*args)  # warm up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(*args)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) / batch


def distal_costs(fd_nodes=4, id_nodes=3, batch=64, naive_batch=2, repeats=5, seed=0):
    """Seconds per sample of one evaluation of both nets, of the reverse-AD gradient and
    of the thesis's explicit Jacobian route; compiled, each mapped over a batch of
    samples in one call (so that call overhead does not count).

    Parameters
    ----------
    fd_nodes, id_nodes : int
        Centres per input of the forward and inverse nets.
    batch : int
        Samples per timed call for the evaluation and the AD gradient.
    naive_batch : int
        Samples per timed call for the explicit route.
    repeats : int
        Timed calls (median reported).
    seed : int
        Seed of the random samples and weights.
    """
    rng = np.random.default_rng(seed)
    f_eval, f_grad, f_naive = distal_functions(fd_nodes, id_nodes)
    n_id, n_fd = f_eval.size2_in(1), f_eval.size2_in(2)
    W = ca.DM(0.05 * rng.standard_normal((2, n_id)))  # DM: no conversion in the timing
    V = ca.DM(0.5 * rng.standard_normal((2, n_fd)))
    out = {}
    for key, f, b in (("eval_s", f_eval, batch), ("grad_s", f_grad, batch),
                      ("naive_jacobian_s", f_naive, naive_batch)):
        fm = compiled(f.map(f"{f.name()}_map{b}", "serial", b, [1, 2], []))
        out[key] = _per_call(fm, (ca.DM(_samples(b, rng)), W, V), b, repeats)
    out["grad_over_eval"] = out["grad_s"] / out["eval_s"]
    return out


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


# -- driver -------------------------------------------------------------------------------
def machine_info():
    """Processor, cores, memory, software versions and load average of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        gcc = subprocess.run(["gcc", "--version"], capture_output=True,
                             text=True).stdout.splitlines()[0]
    except (OSError, IndexError):
        gcc = None
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30
    except (ValueError, OSError):
        mem = None
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gb": mem,
            "platform": platform.platform(), "python": platform.python_version(),
            "numpy": np.__version__, "casadi": ca.__version__, "gcc": gcc,
            "jit": jit_available(), "load_average": list(os.getloadavg())}


def _peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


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
    else:
        distal = distal_costs()
        growth = cost_growth()
    details = ctl.pop("details")
    details["process_peak_rss_mb"] = _peak_rss_mb()  # incl. the explicit Jacobians
    machine["load_average_end"] = list(os.getloadavg())
    out = {"controller": ctl, "distal": distal, "machine": machine, "growth": growth,
           "details": details, "quick": quick}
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
    return "\n".join(lines)
