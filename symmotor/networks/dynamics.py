"""Dynamic models: domains D_fd / D_id and on-line training of the forward dynamic model.

The forward dynamic model (5.1) estimates the hand acceleration from the pseudo-state and
the motor command, ``xdd_hat = phi(x, xdot, u, v)``, with ``phi`` a GRBF network on the
domain D_fd of section 7.4.1. It is trained as in section 7.4.1 and Fig. 7-6: the arm is
driven open loop by a minimum-jerk equilibrium trajectory ``u(t) = IK(x_d(t))`` (joint
coordinates, (4.10)); every 5 ms the network is shown ``(x, xdot, u)`` and updated by
gradient descent (3.6)/(5.10) on ``xdd - xdd_hat`` (cost (7.5)), with a boundary layer
(section 5.2): no update while ``||xdd - xdd_hat|| < tol``.

Everything runs inside CasADi:

:func:`arm_sample_function`
    SX: one 5 ms interval of the arm, (4.11) with the curl field (6.1)/(7.8), by RK4
    substeps; also the network input and the true hand acceleration (4.3) at the sample.
:func:`fd_step_function`
    MX: the arm interval plus one network update, weights a dense matrix in and out.
:func:`fd_move_function`
    the step folded over a whole reach (240 chained calls in one MX graph, or
    ``mapaccum``); only the last weights come back.
:class:`ForwardDynamicsTrainer`
    runs reaches in an in-place kernel of the step
    (:class:`symmotor.kernel.inplace.InplaceKernel`, cached; the interpreted move without a
    compiler; both give the same numbers), trains over random target sets, validates
    often and keeps the best weights.

Input order of the forward model is :data:`FD_INPUTS`, ``(x, y, xdot, ydot, u1, u2)``;
of the inverse dynamic model (5.3) :data:`ID_INPUTS`, ``(x, y, xdot, ydot, x_d, y_d)``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field as dc_field
from functools import cached_property

import casadi as ca
import numpy as np

from symmotor.model import arm as arm_mod
from symmotor.model.plant import Plant
from symmotor.model.params import (FD_DOMAIN, ID_DOMAIN, MoveParams, TargetParams,
                     check_finite, check_positive)
from symmotor.networks.rbf import Grid, RBFNet, online_update, step_size
from symmotor.model.simulate import rk4
from symmotor.model.trajectory import min_jerk_expr, target_order, targets, validation_targets

__all__ = ["FD_INPUTS", "FD_LOWER", "FD_UPPER", "ID_INPUTS", "ID_LOWER", "ID_UPPER",
           "REC", "fd_grid", "id_grid", "ForwardDynamicsParams", "arm_sample_function",
           "fd_step_function", "fd_move_function", "activation_function",
           "ForwardDynamicsTrainer", "TrainingResult", "rms_acc"]

FD_INPUTS = ("x", "y", "xdot", "ydot", "u1", "u2")
FD_LOWER, FD_UPPER = FD_DOMAIN
ID_INPUTS = ("x", "y", "xdot", "ydot", "x_d", "y_d")
ID_LOWER, ID_UPPER = ID_DOMAIN

#: Rows of the per-sample record a move returns (shape (11, n_steps)).
REC = {"input": slice(0, 6), "xdd": slice(6, 8), "xdd_hat": slice(8, 10), "rate": 10}
_N_REC = 11


def _nodes_tuple(nodes, n_in=6):
    if isinstance(nodes, (int, np.integer)):
        nodes = (int(nodes),) * n_in
    nodes = tuple(nodes)
    if len(nodes) != n_in:
        raise ValueError(f"nodes must be an int or {n_in} ints, got {nodes!r}")
    for k, n in enumerate(nodes):
        if int(n) != n or n < 2:
            raise ValueError(f"nodes[{k}] must be an integer >= 2, got {n!r}")
    return tuple(int(n) for n in nodes)


def fd_grid(nodes=3, width=1.0):
    """Grid of the forward dynamic model on D_fd (section 7.4.1).

    D_fd: x in [-0.25, 0.25], y in [0.10, 0.60] m; xdot, ydot in [-0.5, 0.5] m/s;
    u1 in [-1, 2], u2 in [0, 3] rad (equilibrium joint angles). Inputs in the order
    :data:`FD_INPUTS`.

    Parameters
    ----------
    nodes : int or tuple of 6 int
        Centres per input: 3 gives the 729-node net, 4 the 4096-node net (section 7.4).
    width : float
        Width ratio sigma^2/delta (1, section 7.2; reading 7 of the README).

    Returns
    -------
    Grid
    """
    return Grid(FD_LOWER, FD_UPPER, _nodes_tuple(nodes), width)


def id_grid(nodes=3, width=1.0):
    """Grid of the inverse dynamic model (5.3) on D_id (section 7.4.2).

    D_id: x, y, xdot, ydot as D_fd; x_d in [-0.20, 0.20], y_d in [0.15, 0.55] m.
    Inputs in the order :data:`ID_INPUTS`.

    Parameters
    ----------
    nodes : int or tuple of 6 int
        Centres per input (3: the thesis's 729-node net).
    width : float
        Width ratio sigma^2/delta (1, section 7.2).

    Returns
    -------
    Grid
    """
    return Grid(ID_LOWER, ID_UPPER, _nodes_tuple(nodes), width)


def _check_int(name, value, lo):
    if isinstance(value, bool) or int(value) != value or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")


@dataclass(frozen=True)
class ForwardDynamicsParams:
    """On-line training of the forward dynamic model, section 7.4.1.

    Parameters
    ----------
    nodes : int or tuple of 6 int
        Centres per input of D_fd (3 -> 729 nodes, 4 -> 4096 nodes).
    alpha : float
        Step size alpha_fd of (3.6)/(5.10) (0.2, section 7.4.1); > 0.
    tol : float
        Boundary layer [m/s^2]: no update while ``||xdd - xdd_hat|| < tol``
        (1.7e-1, section 7.4.1, stated for the 4096-node model); >= 0.
    ramp : float
        Shaped step (reading 6 of the README): the step rises smoothly from 0 to ``alpha`` over
        ``[tol, tol + ramp]``; 0 (default) is the plain boundary layer. >= 0.
    moves : int
        Training reaches (800: "approximately 100 times on each target", "over 100,
        8 target sessions", section 7.4.1).
    seed : int
        Seed of the random target order (sets of eight, :func:`target_order`).
    field : dict
        Field parameter values of the training context by name (the plant field's
        defaults otherwise: no curl field); ``{"b_c": 40.0}`` is the curl field of task 2
        (counter-clockwise for b_c > 0, reading 2 of the README).
    validate_every : int
        Validate after every this many moves (8: once per target set).
    keep_best : bool
        Return the weights with the lowest validation error seen, not the last ones
        (on-line training wanders).
    substeps : int
        RK4 substeps per 5 ms interval (5, i.e. 1 ms, as :mod:`symmotor.model.simulate`).
    width : float
        Gaussian width ratio sigma^2/delta (1).
    plant : Plant
        Arm and force field (section 7.1; the curl field).
    move : MoveParams
        Reach timing: 1 s minimum-jerk move, 1.2 s simulated, 5 ms training interval.
    targets : TargetParams
        Target geometry (centre (0, 0.35) m, radius 0.2 m, 8 targets).
    """

    nodes: object = 3
    alpha: float = 0.2
    tol: float = 0.17
    ramp: float = 0.0
    moves: int = 800
    seed: int = 0
    field: dict = dc_field(default_factory=dict)
    validate_every: int = 8
    keep_best: bool = True
    substeps: int = 5
    width: float = 1.0
    plant: Plant = dc_field(default_factory=Plant)
    move: MoveParams = dc_field(default_factory=MoveParams)
    targets: TargetParams = dc_field(default_factory=TargetParams)

    def __post_init__(self):
        object.__setattr__(self, "nodes", _nodes_tuple(self.nodes))
        check_positive("alpha", self.alpha)
        for name in ("tol", "ramp"):
            v = getattr(self, name)
            check_finite(name, v)
            if v < 0:
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        _check_int("moves", self.moves, 0)
        _check_int("seed", self.seed, 0)
        _check_int("validate_every", self.validate_every, 1)
        _check_int("substeps", self.substeps, 1)
        if not isinstance(self.field, dict):
            raise ValueError(f"field must be a dict of parameter values, got {self.field!r}")
        check_positive("width", self.width)
        if not isinstance(self.keep_best, bool):
            raise ValueError(f"keep_best must be a bool, got {self.keep_best!r}")
        for name, kind in (("plant", Plant), ("move", MoveParams),
                           ("targets", TargetParams)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"{name} must be a {kind.__name__}, "
                                 f"got {getattr(self, name)!r}")
        self.plant.values(**self.field)  # names checked

    @property
    def p_field(self):
        """The field's parameter vector of the training context."""
        return self.plant.values(**self.field)

    @property
    def n_nodes(self):
        """Number of network nodes."""
        return int(np.prod(self.nodes))


def arm_sample_function(plant: Plant | None = None,
                        move: MoveParams | None = None, substeps=5):
    """One training interval of the arm, as an SX ``casadi.Function``.

    ``(s, t, x0, xf, p) -> (s_next, fd_input, xdd)``: the arm state ``s = (q, qdot)``
    is integrated from ``t`` to ``t + dt`` by ``substeps`` classical RK4 steps of (4.11)
    with the equilibrium command ``u(t) = IK(x_d(t))`` recomputed at every stage
    (x_d the minimum-jerk path from ``x0`` to ``xf``, section 6.2) and the plant's field
    at the hand with parameter vector ``p`` (an input, so one compiled function serves
    every context). At the sample
    time ``t`` it also returns the forward model's input ``(x, xdot, u)`` ((4.1), (4.2))
    and the true hand acceleration ``xdd`` (4.3).

    Parameters
    ----------
    plant : Plant, optional
        Arm and force field (section 7.1; the curl field).
    move : MoveParams, optional
        Reach timing; ``dt`` is the interval, ``duration`` the minimum-jerk time.
    substeps : int
        RK4 steps per interval.

    Returns
    -------
    casadi.Function
    """
    plant = plant or Plant()
    p = plant.arm
    move = move or MoveParams()
    _check_int("substeps", substeps, 1)
    s, t = ca.SX.sym("s", 4), ca.SX.sym("t")
    x0, xf, pf = ca.SX.sym("x0", 2), ca.SX.sym("xf", 2), ca.SX.sym("p", plant.n_p)

    def command(tt):
        return arm_mod.ik(min_jerk_expr(tt, x0, xf, move.duration)[0], p)

    def rhs(sk, tk):
        return plant.rhs(sk, command(tk), pf, x0, xf)[0]

    q, dq = s[:2], s[2:]
    f0 = rhs(s, t)
    xdd = arm_mod.hand_accel(q, dq, f0[2:], p)
    fd_in = ca.vertcat(arm_mod.fk(q, p), ca.mtimes(arm_mod.jacobian(q, p), dq), command(t))
    sk = rk4(rhs, s, t, move.dt / substeps, substeps, k1=f0)
    return ca.Function("fd_arm", [s, t, x0, xf, pf], [sk, fd_in, xdd],
                       ["s", "t", "x0", "xf", "p"], ["s_next", "fd_input", "xdd"])


def fd_step_function(net: RBFNet, plant: Plant | None = None,
                     move: MoveParams | None = None, substeps=5):
    """One 5 ms training step of the forward dynamic model, an MX ``casadi.Function``.

    ``(s, W, t, x0, xf, p, alpha, tol, ramp) -> (s_next, W_next, rec)``. At the sample
    ``t`` the net's estimate ``xdd_hat = W g(x, xdot, u)`` (5.1) is compared with the
    true acceleration; the weights take one gradient step of (3.6)/(5.10) (lambda = 1)
    on ``e = xdd - xdd_hat``, ``W_next = W + rate * e g^T``, with ``rate`` from
    :func:`symmotor.networks.rbf.step_size` (0 inside the boundary layer ``||e|| < tol``, shaped
    when ``ramp > 0``). The arm then moves one interval (:func:`arm_sample_function`).
    ``rec`` (11,) holds the rows named in :data:`REC`: input, xdd, xdd_hat (before the
    update) and the rate used. The network layer is dense MX (``kron`` activations,
    ``mtimes``), so the code size does not grow with the node count.

    Parameters
    ----------
    net : RBFNet
        Network on D_fd with 2 outputs (its weights are not used: ``W`` is an input).
    plant : Plant, optional
        Arm and force field.
    move : MoveParams, optional
        Reach timing.
    substeps : int
        RK4 steps per interval.

    Returns
    -------
    casadi.Function
    """
    if net.n_out != 2 or net.grid.n_in != 6:
        raise ValueError(f"forward dynamic net needs 6 inputs and 2 outputs, got "
                         f"{net.grid.n_in} and {net.n_out}")
    armf = arm_sample_function(plant, move, substeps)
    s, t = ca.MX.sym("s", 4), ca.MX.sym("t")
    x0, xf, pf = ca.MX.sym("x0", 2), ca.MX.sym("xf", 2), ca.MX.sym("p", armf.size_in(4))
    alpha, tol, ramp = ca.MX.sym("alpha"), ca.MX.sym("tol"), ca.MX.sym("ramp")
    W = ca.MX.sym("W", 2, net.grid.n_nodes)
    s_next, u, xdd = armf(s, t, x0, xf, pf)
    g = net.grid.activations(u)
    xdd_hat = ca.mtimes(W, g)
    err = xdd - xdd_hat
    en = ca.norm_2(err)
    rate = step_size(en, alpha, tol, ramp)
    W_next = online_update(W, g, err, rate)
    rec = ca.vertcat(u, xdd, xdd_hat, rate)
    names = ["s", "W", "t", "x0", "xf", "p", "alpha", "tol", "ramp"]
    return ca.Function(f"{net.name}_step", [s, W, t, x0, xf, pf, alpha, tol, ramp],
                       [s_next, W_next, rec], names, ["s_next", "W_next", "rec"])


def fd_move_function(step: ca.Function, move: MoveParams | None = None, form="chain"):
    """A whole reach of :func:`fd_step_function` as one Function, no Python at run time.

    ``(s0, W, x0, xf, p, alpha, tol, ramp) -> (s_end, W_end, rec)``, with ``rec`` of
    shape (11, n_steps) (rows :data:`REC`, sample ``k`` at ``t = k dt``); only the last
    state and weights are returned.

    Parameters
    ----------
    step : casadi.Function
        The step, as built by :func:`fd_step_function` (or a compiled twin).
    move : MoveParams, optional
        Reach timing; ``n_steps`` intervals of ``dt`` (240 x 5 ms).
    form : {"chain", "mapaccum"}
        ``"chain"`` (default): the fold written out as one MX graph of ``n_steps`` calls
        of the step, each feeding the next; CasADi's live-variable analysis keeps a few
        weight buffers. ``"mapaccum"``: ``step.mapaccum`` with the last column of the
        accumulated outputs taken (what ``Function.fold`` does); it materialises the whole
        weight history (2 x 4096 x 240 doubles, ~40 MB of work memory per call for the
        4096-node net) and is about 1.5x slower. Both give identical results.

    Returns
    -------
    casadi.Function
    """
    move = move or MoveParams()
    n = move.n_steps
    s0, W = ca.MX.sym("s0", 4), ca.MX.sym("W", step.size_in(1))
    x0, xf, pf = ca.MX.sym("x0", 2), ca.MX.sym("xf", 2), ca.MX.sym("p", step.size_in(5))
    alpha, tol, ramp = ca.MX.sym("alpha"), ca.MX.sym("tol"), ca.MX.sym("ramp")
    times = np.arange(n) * move.dt
    if form == "chain":
        s, w, recs = s0, W, []
        for k in range(n):  # builds the graph once; evaluation runs inside CasADi
            s, w, r = step(s, w, times[k], x0, xf, pf, alpha, tol, ramp)
            recs.append(r)
        outs = [s, w, ca.horzcat(*recs)]
    elif form == "mapaccum":
        acc = step.mapaccum(f"{step.name()}_acc", n, [0, 1], [0, 1])
        rep = [ca.repmat(a, 1, n) for a in (x0, xf, pf, alpha, tol, ramp)]
        s_all, W_all, rec = acc(s0, W, ca.DM(times[None, :]), *rep)
        nw = step.size_in(1)[1]
        outs = [s_all[:, -1], W_all[:, -nw:], rec]
    else:
        raise ValueError(f"form must be 'chain' or 'mapaccum', got {form!r}")
    return ca.Function(f"{step.name().replace('_step', '')}_move",
                       [s0, W, x0, xf, pf, alpha, tol, ramp], outs,
                       ["s0", "W", "x0", "xf", "p", "alpha", "tol", "ramp"],
                       ["s_end", "W_end", "rec"])


def activation_function(grid: Grid, n):
    """Activations of ``n`` inputs at once, ``U (n_in, n) -> G (n_nodes, n)``.

    The dense MX form of :meth:`symmotor.networks.rbf.Grid.activations` (3.3) mapped over the
    columns. (A serial map of ``W g(u)`` with ``W`` broadcast would copy ``W`` once per
    column; with ``G`` the outputs of many weight matrices are one product ``W G``.)

    Parameters
    ----------
    grid : Grid
        Domain and centres.
    n : int
        Number of inputs per call.

    Returns
    -------
    casadi.Function
    """
    u = ca.MX.sym("u", grid.n_in)
    f = ca.Function(f"g{grid.n_nodes}", [u], [grid.activations(u)], ["u"], ["g"])
    return f.map(int(n))


def rms_acc(xdd, xdd_hat):
    """Per-axis RMS of the acceleration estimate, sqrt(mean_k (xdd - xdd_hat)^2).

    Parameters
    ----------
    xdd, xdd_hat : array-like, shape (..., 2)
        Actual and estimated hand accelerations [m/s^2].

    Returns
    -------
    dict
        ``{"x": float, "y": float}`` [m/s^2].
    """
    e = (np.asarray(xdd) - np.asarray(xdd_hat)).reshape(-1, 2)
    r = np.sqrt(np.mean(e**2, axis=0))
    return {"x": float(r[0]), "y": float(r[1])}


def _score(r):
    return math.hypot(r["x"], r["y"])


@dataclass
class TrainingResult:
    """Outcome of :meth:`ForwardDynamicsTrainer.train`.

    Parameters
    ----------
    net : RBFNet
        The returned network (best validated weights if ``keep_best``, else the last).
    W_final : ndarray
        The weights after the last move.
    best_moves : int
        Moves after which the returned weights were taken.
    history : list of dict
        One entry per validation (:meth:`ForwardDynamicsTrainer.validate`) plus
        ``moves`` and ``updates`` (fraction of the samples since the last validation
        that were outside the boundary layer, i.e. trained on).
    samples : tuple of ndarray
        Distinct training samples ``(inputs (N, 6), xdd (N, 2))``, one reach per target
        trained on, in target order: the arm runs open loop from rest, so every later
        reach to a target repeats its samples exactly.
    train_wall_s : float
        Wall time spent in the training moves (compiled move calls only).
    sim_s : float
        Simulated training time [s].
    """

    net: RBFNet
    W_final: np.ndarray
    best_moves: int
    history: list
    samples: tuple
    train_wall_s: float
    sim_s: float


class ForwardDynamicsTrainer:
    """Trains, validates and least-squares-fits one forward dynamic model (section 7.4.1).

    Parameters
    ----------
    params : ForwardDynamicsParams, optional
        Training set-up (thesis defaults: 729 nodes, alpha 0.2, tol 0.17, 800 moves).
    compile : bool
        Run reaches in an in-place kernel of the step (:attr:`kernel`,
        :func:`symmotor.kernel.inplace.inplace_kernel`: bit-identical to the interpreted
        move) and compile the activation map (cached gcc builds); ``False`` keeps the
        interpreted CasADi Functions. Without a compiler both fall back to the
        interpreted ones by themselves.
    name : str, optional
        Network name (default ``fd<n_nodes>``).
    form : {"chain", "mapaccum"}
        How the move is folded, see :func:`fd_move_function`.
    """

    def __init__(self, params: ForwardDynamicsParams | None = None, compile=True,
                 name=None, form="chain"):
        from symmotor.model.arm import Arm
        from symmotor.kernel.build import compiled
        from symmotor.kernel.inplace import inplace_kernel
        self.params = p = params or ForwardDynamicsParams()
        self.net = RBFNet(fd_grid(p.nodes, p.width), 2, name=name or f"fd{p.n_nodes}")
        self.step = fd_step_function(self.net, p.plant, p.move, p.substeps)
        self.move_interpreted = fd_move_function(self.step, p.move, form)
        self._compile = bool(compile)
        self._compiled = compiled
        self.kernel = inplace_kernel(self.step, p.move.dt, p.move.n_steps) \
            if compile else None
        self.center = np.asarray(p.targets.center, float)
        self.s0 = np.r_[Arm(p.plant.arm).ik(self.center), 0.0, 0.0]
        self.goals = targets(p.targets)
        self.goals_rotated = validation_targets(p.targets)
        self._act = {}

    @cached_property
    def move(self):
        """The reach Function (:func:`fd_move_function`), compiled unless
        ``compile=False``; :meth:`run_move` runs :attr:`kernel` instead when there is one
        (the same numbers)."""
        return self._compiled(self.move_interpreted) if self._compile \
            else self.move_interpreted

    # -- one reach --------------------------------------------------------------------
    def run_move(self, W, goal, alpha=None, tol=None, ramp=None, field=None):
        """One reach from rest at the centre to ``goal``, training on every sample.

        Parameters
        ----------
        W : array-like or casadi.DM, shape (2, n_nodes)
            Weights at the start of the reach.
        goal : array-like, shape (2,)
            Target [m].
        alpha, tol, ramp : float, optional
            Override the step size, boundary layer and ramp of :attr:`params`.
        field : dict, optional
            Override the field values of :attr:`params`
            (``alpha = 0`` runs the reach without learning).

        Returns
        -------
        W_end : casadi.DM
            Weights after the reach.
        rec : ndarray, shape (11, n_steps)
            Per-sample record, rows :data:`REC`.
        """
        p = self.params
        args = (self.s0, W, self.center, np.asarray(goal, float), self._p_field(field),
                p.alpha if alpha is None else alpha, p.tol if tol is None else tol,
                p.ramp if ramp is None else ramp)
        if self.kernel is not None:
            out = self.kernel(*args)
            return ca.DM(out[1]), out[2]
        out = self.move(*args)
        return out[1], np.asarray(out[2])

    def _p_field(self, field):
        p = self.params
        return p.p_field if field is None else p.plant.values(**field)

    def reach_samples(self, goals, field=None):
        """Network inputs and true accelerations along reaches without learning.

        Parameters
        ----------
        goals : array-like, shape (n, 2)
            Targets [m].
        field : dict, optional
            Field values by name (default: the training context's).

        Returns
        -------
        inputs : ndarray, shape (n, n_steps, 6)
        xdd : ndarray, shape (n, n_steps, 2)
        """
        W0 = ca.DM.zeros(2, self.net.grid.n_nodes)
        recs = [self.run_move(W0, g, alpha=0.0, field=field)[1]
                for g in np.atleast_2d(goals)]
        rec = np.stack(recs)  # (n, 11, T)
        return (rec[:, REC["input"], :].transpose(0, 2, 1),
                rec[:, REC["xdd"], :].transpose(0, 2, 1))

    def activations(self, inputs):
        """Activation matrix of the net for many inputs (compiled MX map, cached per size).

        Parameters
        ----------
        inputs : array-like, shape (N, 6)
            Network inputs.

        Returns
        -------
        ndarray, shape (N, n_nodes)
        """
        U = np.atleast_2d(check_finite("inputs", inputs))
        n = len(U)
        if n not in self._act:
            f = activation_function(self.net.grid, n)
            self._act[n] = self._compiled(f) if self._compile else f
        self.net.stats.record(self.net.grid, U)
        return np.asarray(self._act[n](U.T)).T

    # -- validation -------------------------------------------------------------------
    def _val_move(self):
        if "val_move" not in self._act:
            self._act["val_move"] = self.move.map(
                f"{self.net.name}_val", "serial", len(self._val_goals()),
                [0, 1, 2, 4, 5, 6, 7], [])
        return self._act["val_move"]

    def _val_goals(self):
        return np.vstack([self.goals, self.goals_rotated])

    def validation_run(self, W, field=None):
        """The 16 validation reaches (8 targets, then the 8 rotated 22.5 deg clockwise,
        section 7.4.1) with the net's estimate along them, without learning.

        The reaches with ``alpha = 0`` (in the kernel, or one mapped call of the move
        without a compiler): the time history of the estimate during reaching
        movements, as the thesis validates.

        Parameters
        ----------
        W : array-like or casadi.DM, shape (2, n_nodes)
            Weights.
        field : dict, optional
            Field values by name (default: the training context's).

        Returns
        -------
        dict
            ``goals`` (16, 2); ``inputs`` (16, T, 6), ``xdd`` and ``xdd_hat`` (16, T, 2).
        """
        goals = self._val_goals()
        p = self.params
        if self.kernel is not None:  # laid out as the mapped move's (_N_REC, 16 T) record
            rec = np.hstack([self.kernel(self.s0, W, self.center, g, self._p_field(field),
                                         0.0, p.tol, p.ramp)[2] for g in goals])
        else:
            rec = np.asarray(self._val_move()(self.s0, W, self.center, goals.T,
                                              self._p_field(field), 0.0, p.tol, p.ramp)[2])
        rec = rec.reshape(_N_REC, len(goals), -1).transpose(1, 2, 0)
        return {"goals": goals, "inputs": rec[..., REC["input"]],
                "xdd": rec[..., REC["xdd"]], "xdd_hat": rec[..., REC["xdd_hat"]]}

    def validate(self, W):
        """Validation RMS of the estimate (section 7.4.1): 8 targets and rotated 8.

        Parameters
        ----------
        W : array-like or casadi.DM, shape (2, n_nodes)
            Weights.

        Returns
        -------
        dict
            ``rms_acc`` (pooled over all 16 reaches), ``rms_acc_targets`` (the 8 trained
            targets), ``rms_acc_rotated`` (the 8 rotated ones), each ``{"x", "y"}`` in
            m/s^2, and ``score``, the norm of the per-axis RMS on the 8 trained targets
            (what :meth:`train` selects on, so the rotated set stays held out).
        """
        run = self.validation_run(W)
        a, est = run["xdd"], run["xdd_hat"]
        out = {"rms_acc": rms_acc(a, est), "rms_acc_targets": rms_acc(a[:8], est[:8]),
               "rms_acc_rotated": rms_acc(a[8:], est[8:])}
        out["score"] = _score(out["rms_acc_targets"])
        return out

    # -- training ---------------------------------------------------------------------
    def train(self, moves=None, progress=None):
        """On-line training over random target sets (section 7.4.1), validating often.

        Moves go to the 8 targets in random sets of eight (:func:`target_order`), each
        from rest at the centre; the weights carry over from move to move. Every
        ``validate_every`` moves the net is validated (:meth:`validate`) and the weights
        with the lowest ``score`` (RMS on the 8 trained targets) are kept; on-line
        training does not settle, so the last weights are returned as
        well.

        Parameters
        ----------
        moves : int, optional
            Number of reaches (default ``params.moves``).
        progress : callable, optional
            ``progress(iterable, total=..., label=...)`` wrapper (e.g.
            :meth:`symmotor.reproduce.report.Context.progress`) around the loop over moves.

        Returns
        -------
        TrainingResult
        """
        p = self.params
        moves = p.moves if moves is None else moves
        _check_int("moves", moves, 0)
        order = target_order(math.ceil(moves / len(self.goals)), p.seed,
                             len(self.goals))[:moves]
        W = ca.DM.zeros(2, self.net.grid.n_nodes)
        best = (math.inf, np.asarray(W), 0)
        history, seen, n_upd, n_smp, wall = [], {}, 0, 0, 0.0
        it = range(moves) if progress is None else progress(range(moves), total=moves,
                                                             label=self.net.name)
        for k in it:
            t0 = time.perf_counter()
            W, rec = self.run_move(W, self.goals[order[k]])
            wall += time.perf_counter() - t0
            seen.setdefault(int(order[k]), rec)
            n_upd += int(np.count_nonzero(rec[REC["rate"]]))
            n_smp += rec.shape[1]
            if (k + 1) % p.validate_every == 0 or k + 1 == moves:
                Wn = np.asarray(W)
                if not np.all(np.isfinite(Wn)):
                    raise ValueError(f"{self.net.name}: weights became non-finite after "
                                     f"{k + 1} moves with alpha={p.alpha}")
                v = self.validate(Wn)
                v.update(moves=k + 1, updates=n_upd / max(n_smp, 1))
                history.append(v)
                n_upd = n_smp = 0
                if v["score"] < best[0]:
                    best = (v["score"], Wn, k + 1)
        W_final = np.asarray(W)
        if p.keep_best and history:
            Wr, best_moves = best[1], best[2]
        else:
            Wr, best_moves = W_final, moves
        recs = [seen[i] for i in sorted(seen)]
        samples = (np.concatenate([r[REC["input"]].T for r in recs]) if recs
                   else np.zeros((0, 6)),
                   np.concatenate([r[REC["xdd"]].T for r in recs]) if recs
                   else np.zeros((0, 2)))
        net = RBFNet(self.net.grid, 2, Wr, self.net.name)
        net.stats.record(net.grid, samples[0])
        return TrainingResult(net=net, W_final=W_final, best_moves=best_moves,
                              history=history, samples=samples, train_wall_s=wall,
                              sim_s=moves * p.move.sim_time)

    # -- least squares ----------------------------------------------------------------
    def fit_lstsq(self, samples, ridge=None, ridges=tuple(10.0 ** np.arange(-8, 3)),
                  groups=None):
        """Least-squares weights of the same net on training samples (section 3.2).

        ``W = argmin ||G W^T - xdd||^2 + ridge ||W||^2``. With ``ridge=None`` the ridge is
        chosen from ``ridges`` by leave-one-reach-out cross-validation on the training
        samples only (no validation reach is used). ``ridge=0`` is the plain
        minimum-norm least-squares solution (``numpy.linalg.lstsq``). The training
        samples of open-loop reaches lie on eight curves in the 6-D domain, so ``G`` is
        numerically rank deficient (about 200 of 729 singular values above 1e-10 of the
        largest): the plain solution interpolates the training reaches and
        extrapolates badly.

        Parameters
        ----------
        samples : tuple of ndarray
            ``(inputs (N, 6), xdd (N, 2))``, e.g. :attr:`TrainingResult.samples`.
        ridge : float or None
            Ridge term; ``None`` chooses it by cross-validation.
        ridges : tuple of float
            Candidates for the cross-validation.
        groups : array-like of int, optional
            Reach of each sample for the cross-validation folds (default: consecutive
            blocks of ``n_steps`` samples, one per reach).

        Returns
        -------
        net : RBFNet
            A new network with the fitted weights.
        info : dict
            ``ridge`` used and, when cross-validated, ``cv`` (candidate -> CV RMS norm).
        """
        U, A = (np.asarray(s, float) for s in samples)
        G = self.activations(U)
        info = {}
        if ridge is None:
            if groups is None:
                groups = np.arange(len(U)) // self.params.move.n_steps
            cv = _ridge_cv(G, A, np.asarray(groups), ridges)
            info["cv"] = {float(r): float(c) for r, c in zip(ridges, cv)}
            ridge = float(ridges[int(np.argmin(cv))])
        info["ridge"] = float(ridge)
        if ridge == 0:
            W = np.linalg.lstsq(G, A, rcond=None)[0].T
        else:
            W = _ridge_weights(G, A, ridge).T
        return RBFNet(self.net.grid, 2, W, f"{self.net.name}_lstsq"), info


def _ridge_weights(G, A, ridge):
    """(G^T G + ridge I)^-1 G^T A, in the primal or (fewer samples) dual form."""
    N, M = G.shape
    if M <= N:
        return np.linalg.solve(G.T @ G + ridge * np.eye(M), G.T @ A)
    return G.T @ np.linalg.solve(G @ G.T + ridge * np.eye(N), A)


def _ridge_cv(G, A, groups, ridges):
    """Leave-one-group-out RMS (norm over outputs) of ridge fits, one eigh per fold."""
    N, M = G.shape
    dual = M > N
    K = G @ G.T if dual else None
    sse = np.zeros(len(ridges))
    for g in np.unique(groups):
        m = groups != g
        q = ~m
        if dual:
            lam, Q = np.linalg.eigh(K[np.ix_(m, m)])
            B, Gp = Q.T @ A[m], K[np.ix_(q, m)] @ Q
        else:
            lam, Q = np.linalg.eigh(G[m].T @ G[m])
            B, Gp = Q.T @ (G[m].T @ A[m]), G[q] @ Q
        for i, r in enumerate(ridges):
            sse[i] += np.sum((Gp @ (B / (lam + r)[:, None]) - A[q]) ** 2)
    return np.sqrt(sse / N)
