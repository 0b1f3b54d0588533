"""Kinematic models of section 7.3: a forward net theta -> x and an inverse net x -> theta.

Forward kinematic model (7.3.1)
    ``x_hat = phi_fk(theta, W_fk)``, a 7 x 7 GRBF net (3.3) on D_fk (theta1 in [-1, 2],
    theta2 in [0, 3] rad). Trained online by supervised gradient descent (3.5)-(3.6) on the
    cost (7.3), ``1/2 ||x - x_hat||^2``, with alpha_fk = 1, from zero weights, over the
    2 mm Cartesian mesh of the workspace mapped to joint angles by the exact inverse
    kinematics (section 4.2.1).
Inverse kinematic model (7.3.2)
    ``theta_hat = psi_ik(x_d, W_ik)``, a 7 x 7 net on D_ik (x in [-.25, .25], y in
    [.10, .60] m). Trained by the distal supervised teacher (3.9) on the cost (7.4),
    ``1/2 ||x_d - x||^2``: the gradient with respect to W_ik is
    ``-(d psi / d W)^T (d phi_fk / d theta)^T (x_d - x)``, the forward *net* standing in
    for the unknown Jacobian of the arm. CasADi forms it by reverse-mode AD of the
    composed expression ``phi_fk(psi_ik(x_d, W_ik), W_fk)``; it costs a few network
    evaluations, not N_fk * N_ik products (section 3.4).

Readings and choices (all options of :class:`KinematicParams`):

``outcome``
    What ``x`` in (3.9)/(7.4) is. ``"arm"`` (default): the actual endpoint ``L(theta_hat)``
    of (4.1), "mapped forward from the inverse kinematic model's estimate" (7.3.2), with
    the forward net supplying only the Jacobian, as (3.9) is written. ``"model"``: the
    forward net's estimate ``phi_fk(theta_hat)``, i.e. the gradient of
    ``1/2 ||x_d - phi_fk(psi_ik(x_d, W))||^2``; the inverse net then inverts the forward
    net and inherits its error.
``order``
    Presentation order within a pass. The thesis presents the mesh but does not say in
    which raster order: ``"mesh_x"`` (rows of constant y from the bottom, x fastest) and
    ``"mesh_y"`` (columns of constant x from the left, y fastest) are both offered;
    ``"shuffle"`` (default) draws a fresh permutation each pass from a seeded generator.
    the presentation order, not the net, limits the forward model's
    accuracy - a raster sweep leaves the weights biased toward the last rows/columns.
``ik_init``
    ``"zero"`` is the thesis's "all weights initialised to zero" (section 7.3); the
    distal teacher then starts from theta = (0, 0), the straight-arm edge of D_fk, and can
    run away to a negative elbow. ``"home"`` (default) starts the inverse
    net at the constant IK(home): least-squares weights for the constant target
    IK(0, 0.35) on the domain's grid points - an initial condition, not training data.
``joint_fk_samples``
    When both nets learn at once: the forward net trains on the mesh pairs
    ``(IK(x_d), x_d)`` as in 7.3.1 (``"mesh"``, default) or on the inverse net's own
    actions ``(theta_hat, L(theta_hat))`` (``"actions"``, the canonical distal teacher).

Validation (reported in mm per axis) is on the centres of the training mesh's cells,
points the nets were never shown: forward ``x - phi_fk(IK(x))``; inverse
``x_d - L(psi_ik(x_d))`` with the exact (4.1).
"""
from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import NamedTuple

import casadi as ca
import numpy as np

from symmotor.model import arm as arm_mod
from symmotor.model.arm import Arm
from symmotor.model.params import ArmParams, check_finite, check_positive
from symmotor.networks.rbf import CompiledPass, Grid, RBFNet
from symmotor.util.io import file_lock

__all__ = ["KinematicParams", "quick_params", "fk_grid", "ik_grid", "new_fk_net",
           "new_ik_net", "workspace_mesh", "validation_mesh", "presentation_order",
           "train_fk", "distal_step_function", "joint_step_function", "init_ik",
           "train_ik", "train_both", "fk_errors", "ik_errors", "rms_mm", "save_models",
           "load_models", "load_or_train", "KinematicModels"]

_ORDERS = ("shuffle", "mesh_x", "mesh_y")
_OUTCOMES = ("arm", "model")
_INITS = ("home", "zero")
_JOINT = ("mesh", "actions")


def _pair(name, value):
    v = check_finite(name, value)
    if v.shape != (2,):
        raise ValueError(f"{name} must be a pair, got {value!r}")
    return (float(v[0]), float(v[1]))


@dataclass(frozen=True)
class KinematicParams:
    """Kinematic nets and their training, section 7.3 (thesis defaults).

    Parameters
    ----------
    fk_nodes, ik_nodes : tuple of int
        Centres per input of the forward and inverse nets ((7, 7): 49 nodes each).
    fk_lower, fk_upper : tuple of float
        D_fk in joint angles [rad]: (-1, 0) to (2, 3) (7.3.1).
    ik_lower, ik_upper : tuple of float
        D_ik in hand coordinates [m]: (-0.25, 0.10) to (0.25, 0.60) (7.3.2).
    width : float
        Width ratio sigma^2/delta of both nets (1, section 7.2; reading 7 of the README).
    alpha_fk : float
        Step size of the forward net, (3.6) (1, section 7.3.1).
    alpha_ik : float
        Step size of the distal teacher; the thesis gives none, so alpha_fk's value (1)
        is used ("training of the networks would remain consistent", 7.3).
    passes : int
        Passes over the mesh for the forward net, and for the joint run (300).
    ik_passes : int
        Passes for the inverse net with a trained forward net (300, 7.3.2).
    mesh : float
        Training mesh spacing [m] (0.002); validation uses the cell centres.
    workspace_lower, workspace_upper : tuple of float
        Workspace corners [m]: (-0.20, 0.15) and (0.20, 0.55).
    order : {"shuffle", "mesh_x", "mesh_y"}
        Presentation order within a pass (see the module notes).
    outcome : {"arm", "model"}
        The ``x`` of the distal error (3.9)/(7.4): true endpoint or forward-net estimate.
    ik_init : {"home", "zero"}
        Initial inverse-net weights: constant IK(home) or zeros (see the module notes).
    home : tuple of float
        Hand position whose IK is the "home" initial output [m] (0, 0.35),
        reading 1 of the README.
    joint_fk_samples : {"mesh", "actions"}
        Forward-net samples when both nets learn at once.
    seed : int
        Seed of the shuffling generator.
    """

    fk_nodes: tuple = (7, 7)
    ik_nodes: tuple = (7, 7)
    fk_lower: tuple = (-1.0, 0.0)
    fk_upper: tuple = (2.0, 3.0)
    ik_lower: tuple = (-0.25, 0.10)
    ik_upper: tuple = (0.25, 0.60)
    width: float = 1.0
    alpha_fk: float = 1.0
    alpha_ik: float = 1.0
    passes: int = 300
    ik_passes: int = 300
    mesh: float = 0.002
    workspace_lower: tuple = (-0.20, 0.15)
    workspace_upper: tuple = (0.20, 0.55)
    order: str = "shuffle"
    outcome: str = "arm"
    ik_init: str = "home"
    home: tuple = (0.0, 0.35)
    joint_fk_samples: str = "mesh"
    seed: int = 0

    def __post_init__(self):
        for name in ("fk_lower", "fk_upper", "ik_lower", "ik_upper", "workspace_lower",
                     "workspace_upper", "home"):
            object.__setattr__(self, name, _pair(name, getattr(self, name)))
        for name in ("fk_nodes", "ik_nodes"):
            v = tuple(getattr(self, name))
            if len(v) != 2 or any(isinstance(n, bool) or int(n) != n or n < 2 for n in v):
                raise ValueError(f"{name} must be two integers >= 2, got {v!r}")
            object.__setattr__(self, name, tuple(int(n) for n in v))
        for name in ("width", "alpha_fk", "alpha_ik", "mesh"):
            check_positive(name, getattr(self, name))
        for name in ("passes", "ik_passes", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
            object.__setattr__(self, name, int(v))
        lo, hi = np.array(self.workspace_lower), np.array(self.workspace_upper)
        if np.any(hi <= lo):
            raise ValueError(f"workspace_upper={self.workspace_upper} must exceed "
                             f"workspace_lower={self.workspace_lower} in both axes")
        if self.mesh > (hi - lo).min():
            raise ValueError(f"mesh={self.mesh} must be <= the workspace size "
                             f"{(hi - lo).min():.6g} m")
        for name, allowed in (("order", _ORDERS), ("outcome", _OUTCOMES),
                              ("ik_init", _INITS), ("joint_fk_samples", _JOINT)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, "
                                 f"got {getattr(self, name)!r}")


def quick_params(kp: KinematicParams | None = None):
    """Small sizes for ``--quick`` runs and tests: 5 passes over a 1 cm mesh.

    Parameters
    ----------
    kp : KinematicParams, optional
        Parameters to shrink (the defaults if omitted).
    """
    return replace(kp or KinematicParams(), passes=5, ik_passes=5, mesh=0.01)


def fk_grid(kp: KinematicParams | None = None):
    """Grid of the forward kinematic net on D_fk (7.3.1).

    Parameters
    ----------
    kp : KinematicParams, optional
        Nodes, domain and width.
    """
    kp = kp or KinematicParams()
    return Grid(kp.fk_lower, kp.fk_upper, kp.fk_nodes, kp.width)


def ik_grid(kp: KinematicParams | None = None):
    """Grid of the inverse kinematic net on D_ik (7.3.2).

    Parameters
    ----------
    kp : KinematicParams, optional
        Nodes, domain and width.
    """
    kp = kp or KinematicParams()
    return Grid(kp.ik_lower, kp.ik_upper, kp.ik_nodes, kp.width)


def new_fk_net(kp: KinematicParams | None = None):
    """Untrained forward kinematic net ``theta -> x`` (zero weights, section 7.3).

    Parameters
    ----------
    kp : KinematicParams, optional
        Nodes, domain and width.
    """
    return RBFNet(fk_grid(kp), 2, name="fk")


def new_ik_net(kp: KinematicParams | None = None):
    """Inverse kinematic net ``x_d -> theta`` with zero weights (see :func:`init_ik`).

    Parameters
    ----------
    kp : KinematicParams, optional
        Nodes, domain and width.
    """
    return RBFNet(ik_grid(kp), 2, name="ik")


def workspace_mesh(kp: KinematicParams | None = None, spacing=None, offset=False):
    """Cartesian mesh of the workspace (7.3.1), in ``"mesh_x"`` order.

    Rows of constant y from the bottom, x varying fastest; corners included.

    Parameters
    ----------
    kp : KinematicParams, optional
        Workspace corners and the default spacing ``kp.mesh``.
    spacing : float, optional
        Mesh spacing [m] (default ``kp.mesh``).
    offset : bool
        If true, the centres of the mesh's cells instead of its nodes.

    Returns
    -------
    ndarray
        Hand positions, shape (N, 2).
    """
    kp = kp or KinematicParams()
    h = kp.mesh if spacing is None else spacing
    check_positive("spacing", h)
    axes = []
    for lo, hi in zip(kp.workspace_lower, kp.workspace_upper):
        n = int(round((hi - lo) / h))
        pts = lo + h * np.arange(n + 1)
        pts = pts[pts <= hi + 1e-9 * h]
        axes.append(pts[:-1] + h / 2 if offset else pts)
    X, Y = np.meshgrid(axes[0], axes[1], indexing="xy")
    return np.column_stack([X.ravel(), Y.ravel()])


def validation_mesh(kp: KinematicParams | None = None):
    """Validation points: the cell centres of the training mesh (never trained on).

    Parameters
    ----------
    kp : KinematicParams, optional
        Workspace and mesh spacing.
    """
    return workspace_mesh(kp, offset=True)


def presentation_order(x, order, rng):
    """Indices of one pass over the mesh points ``x``.

    ``"mesh_x"``: raster rows of constant y from the bottom, x fastest; ``"mesh_y"``:
    raster columns of constant x from the left, y fastest; ``"shuffle"``: a fresh
    permutation from ``rng``.

    Parameters
    ----------
    x : array-like
        Mesh points (N, 2).
    order : {"shuffle", "mesh_x", "mesh_y"}
        Presentation order.
    rng : numpy.random.Generator
        Source of the permutation.
    """
    x = np.asarray(x, float).reshape(-1, 2)
    if order == "mesh_x":
        return np.lexsort((x[:, 0], x[:, 1]))
    if order == "mesh_y":
        return np.lexsort((x[:, 1], x[:, 0]))
    if order == "shuffle":
        return rng.permutation(len(x))
    raise ValueError(f"order must be one of {_ORDERS}, got {order!r}")


def _passes(n, progress, label):
    it = range(n)
    return progress(it, total=n, label=label) if progress is not None else it


def _rms_rows(err):
    return np.sqrt(np.mean(np.asarray(err) ** 2, axis=0)) if len(err) else np.zeros(2)


def train_fk(fk: RBFNet, kp: KinematicParams | None = None, arm_params=None, passes=None,
             order=None, rng=None, progress=None):
    """Train the forward kinematic net online, (3.5)-(3.6) on the cost (7.3).

    Each pass presents every node of the training mesh, ``(IK(x), x)``, in the chosen
    order; the weights change after every sample.

    Parameters
    ----------
    fk : RBFNet
        Forward net (2 inputs, 2 outputs); trained in place.
    kp : KinematicParams, optional
        Mesh, step size and defaults for the arguments below.
    arm_params : ArmParams, optional
        Arm whose exact IK maps the mesh to joint angles.
    passes : int, optional
        Number of passes (default ``kp.passes``).
    order : {"shuffle", "mesh_x", "mesh_y"}, optional
        Presentation order (default ``kp.order``).
    rng : numpy.random.Generator, optional
        Shuffling generator (default seeded with ``kp.seed``).
    progress : callable, optional
        ``progress(iterable, total=, label=)`` wrapper, e.g. ``Context.progress``.

    Returns
    -------
    ndarray
        Training RMS error per pass and axis [mm], shape (passes, 2), from the errors
        before each update.
    """
    kp = kp or KinematicParams()
    passes = kp.passes if passes is None else passes
    order = order or kp.order
    rng = rng if rng is not None else np.random.default_rng(kp.seed)
    X = workspace_mesh(kp)
    Q = Arm(arm_params).ik(X)
    hist = []
    for _ in _passes(passes, progress, f"fk ({order})"):
        idx = presentation_order(X, order, rng)
        err = fk.train_pass(Q[idx], X[idx], kp.alpha_fk)
        hist.append(1e3 * _rms_rows(err))
    return np.array(hist).reshape(-1, 2)


def _distal_direction(fk, ik, xd, W_ik, W_fk, outcome, p):
    """(theta_hat, x, e, d) with the descent direction d = -grad_W (7.4) by (3.9)."""
    if outcome not in _OUTCOMES:
        raise ValueError(f"outcome must be one of {_OUTCOMES}, got {outcome!r}")
    theta = ik.output(xd, W_ik)
    x_model = fk.output(theta, W_fk)
    x = arm_mod.fk(theta, p) if outcome == "arm" else x_model
    e = xd - x
    # (3.9) by reverse AD: with e held fixed, grad_W (e^T phi_fk(psi(x_d, W))) is
    # (d psi/d W)^T (d phi_fk/d theta)^T e, the negative gradient of (7.4).
    e_fixed = type(W_ik).sym("e_fixed", 2)
    d = ca.gradient(ca.dot(e_fixed, x_model), W_ik)
    d = ca.substitute(d, e_fixed, e)
    return theta, x, e, d


def distal_step_function(fk: RBFNet, ik: RBFNet, arm_params: ArmParams | None = None,
                         outcome="arm"):
    """One step of the distal supervised teacher (3.9) on the cost (7.4).

    ``(W_ik, x_d, W_fk, alpha) -> (W_ik_next, err, theta_hat)`` with
    ``theta_hat = psi_ik(x_d, W_ik)``, ``err = x_d - x`` before the update (``x`` per
    ``outcome``), and ``W_ik_next = W_ik + alpha (d psi/dW)^T (d phi_fk/d theta)^T err``,
    the gradient formed by reverse-mode AD through both nets.

    Parameters
    ----------
    fk : RBFNet
        Forward net supplying the Jacobian estimate d phi_fk / d theta.
    ik : RBFNet
        Inverse net being trained.
    arm_params : ArmParams, optional
        Arm of the true endpoint (4.1) for ``outcome="arm"``.
    outcome : {"arm", "model"}
        ``x = L(theta_hat)`` (true endpoint) or ``x = phi_fk(theta_hat)``.

    Returns
    -------
    casadi.Function
    """
    if outcome not in _OUTCOMES:
        raise ValueError(f"outcome must be one of {_OUTCOMES}, got {outcome!r}")
    p = arm_params or ArmParams()
    xd = ca.SX.sym("x_d", 2)
    W_ik = ca.SX.sym("W_ik", ik.n_out, ik.grid.n_nodes)
    W_fk = ca.SX.sym("W_fk", fk.n_out, fk.grid.n_nodes)
    alpha = ca.SX.sym("alpha")
    theta, _, e, d = _distal_direction(fk, ik, xd, W_ik, W_fk, outcome, p)
    return ca.Function(f"ik_distal_{outcome}", [W_ik, xd, W_fk, alpha],
                       [W_ik + alpha * d, e, theta],
                       ["W_ik", "x_d", "W_fk", "alpha"], ["W_ik_next", "err", "theta_hat"])


def joint_step_function(fk: RBFNet, ik: RBFNet, arm_params: ArmParams | None = None,
                        outcome="arm", fk_samples="mesh"):
    """One step with both nets learning at once (7.3.2, last paragraph).

    ``(W_fk, W_ik, x_d, theta, alpha_fk, alpha_ik) -> (W_fk', W_ik', e_fk, e_ik,
    theta_hat)``: the forward net takes a supervised step (3.6)/(7.3) and the inverse net
    a distal step (3.9)/(7.4) through the forward net's weights before its update.

    Parameters
    ----------
    fk, ik : RBFNet
        Forward and inverse nets (their grids and sizes).
    arm_params : ArmParams, optional
        Arm of the true endpoint (4.1).
    outcome : {"arm", "model"}
        The ``x`` of the distal error, as in :func:`distal_step_function`.
    fk_samples : {"mesh", "actions"}
        Forward-net sample: ``(theta, x_d)`` with ``theta = IK(x_d)`` given as input, or
        the inverse net's action ``(theta_hat, L(theta_hat))``.

    Returns
    -------
    casadi.Function
    """
    if fk_samples not in _JOINT:
        raise ValueError(f"fk_samples must be one of {_JOINT}, got {fk_samples!r}")
    p = arm_params or ArmParams()
    xd, th = ca.SX.sym("x_d", 2), ca.SX.sym("theta", 2)
    W_ik = ca.SX.sym("W_ik", ik.n_out, ik.grid.n_nodes)
    W_fk = ca.SX.sym("W_fk", fk.n_out, fk.grid.n_nodes)
    a_fk, a_ik = ca.SX.sym("alpha_fk"), ca.SX.sym("alpha_ik")
    theta_hat, _, e_ik, d = _distal_direction(fk, ik, xd, W_ik, W_fk, outcome, p)
    if fk_samples == "mesh":
        u_fk, t_fk = th, xd
    else:
        u_fk, t_fk = theta_hat, arm_mod.fk(theta_hat, p)
    g = fk.grid.activations(u_fk)
    e_fk = t_fk - ca.mtimes(W_fk, g)
    return ca.Function(f"kin_joint_{outcome}_{fk_samples}",
                       [W_fk, W_ik, xd, th, a_fk, a_ik],
                       [W_fk + a_fk * ca.mtimes(e_fk, g.T), W_ik + a_ik * d, e_fk, e_ik,
                        theta_hat],
                       ["W_fk", "W_ik", "x_d", "theta", "alpha_fk", "alpha_ik"],
                       ["W_fk_next", "W_ik_next", "e_fk", "e_ik", "theta_hat"])


def init_ik(ik: RBFNet, kp: KinematicParams | None = None, arm_params=None, how=None):
    """Set the inverse net's initial weights.

    ``"zero"``: all zeros (section 7.3). ``"home"``: least-squares weights making
    ``psi_ik`` as close as the net allows to the constant IK(home) on a 4x-refined grid of
    D_ik (a starting point, not training data).

    Parameters
    ----------
    ik : RBFNet
        Inverse net; its weights are replaced.
    kp : KinematicParams, optional
        Home position and the default ``ik_init``.
    arm_params : ArmParams, optional
        Arm for IK(home).
    how : {"home", "zero"}, optional
        Initialisation (default ``kp.ik_init``).

    Returns
    -------
    RBFNet
        ``ik``.
    """
    kp = kp or KinematicParams()
    how = how or kp.ik_init
    if how == "zero":
        ik.W = np.zeros_like(ik.W)
        return ik
    if how != "home":
        raise ValueError(f"ik_init must be one of {_INITS}, got {how!r}")
    q_home = Arm(arm_params).ik(np.array(kp.home))
    axes = [np.linspace(a, b, 4 * (n - 1) + 1) for a, b, n in
            zip(ik.grid.lower, ik.grid.upper, ik.grid.nodes)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, ik.grid.n_in)
    stats = ik.stats
    ik.fit_lstsq(pts, np.tile(q_home, (len(pts), 1)))
    ik.stats = stats  # initialisation points are not evaluations of the model
    return ik


_DISTAL = {}


def _distal_pass(fk, ik, arm_params, outcome):
    key = ("distal", fk.grid, ik.grid, arm_params, outcome)
    if key not in _DISTAL:
        _DISTAL[key] = CompiledPass(distal_step_function(fk, ik, arm_params, outcome), 1, 1)
    return _DISTAL[key]


def _joint_pass(fk, ik, arm_params, outcome, fk_samples):
    key = ("joint", fk.grid, ik.grid, arm_params, outcome, fk_samples)
    if key not in _DISTAL:
        _DISTAL[key] = CompiledPass(
            joint_step_function(fk, ik, arm_params, outcome, fk_samples), 2, 2)
    return _DISTAL[key]


def train_ik(ik: RBFNet, fk: RBFNet, kp: KinematicParams | None = None, arm_params=None,
             passes=None, order=None, outcome=None, rng=None, progress=None):
    """Train the inverse net by the distal teacher (3.9) through a fixed forward net.

    Parameters
    ----------
    ik : RBFNet
        Inverse net, trained in place from its current weights (see :func:`init_ik`).
    fk : RBFNet
        Forward net (not changed); its domain statistics count the joint angles
        ``theta_hat`` at which it is asked for a Jacobian.
    kp : KinematicParams, optional
        Mesh, step size and defaults for the arguments below.
    arm_params : ArmParams, optional
        Arm of the true endpoint (4.1).
    passes : int, optional
        Number of passes (default ``kp.ik_passes``).
    order : {"shuffle", "mesh_x", "mesh_y"}, optional
        Presentation order (default ``kp.order``).
    outcome : {"arm", "model"}, optional
        The ``x`` of the distal error (default ``kp.outcome``).
    rng : numpy.random.Generator, optional
        Shuffling generator (default seeded with ``kp.seed``).
    progress : callable, optional
        ``progress(iterable, total=, label=)`` wrapper.

    Returns
    -------
    dict
        ``rms_mm`` (passes, 2): training RMS distal error per pass [mm];
        ``outside_fk`` (passes,): fraction of ``theta_hat`` outside D_fk;
        ``min_elbow`` (passes,): smallest ``theta_hat[1]`` of the pass [rad].
    """
    kp = kp or KinematicParams()
    passes = kp.ik_passes if passes is None else passes
    order, outcome = order or kp.order, outcome or kp.outcome
    rng = rng if rng is not None else np.random.default_rng(kp.seed)
    run = _distal_pass(fk, ik, arm_params or ArmParams(), outcome)
    X = workspace_mesh(kp)
    hist = {"rms_mm": [], "outside_fk": [], "min_elbow": []}
    for _ in _passes(passes, progress, f"ik ({outcome}, {order})"):
        idx = presentation_order(X, order, rng)
        ik.stats.record(ik.grid, X[idx])
        (W,), (err, theta) = run([ik.W], [X[idx]], [fk.W, kp.alpha_ik],
                                 {"alpha_ik": kp.alpha_ik})
        ik.W = W
        _record_theta(fk, theta, hist)
        hist["rms_mm"].append(1e3 * _rms_rows(err))
    return {k: np.array(v) for k, v in hist.items()}


def _record_theta(fk, theta, hist):
    fk.stats.record(fk.grid, theta)
    hist["outside_fk"].append(float(fk.grid.outside(theta).mean()) if len(theta) else 0.0)
    hist["min_elbow"].append(float(theta[:, 1].min()) if len(theta) else np.nan)


def train_both(fk: RBFNet, ik: RBFNet, kp: KinematicParams | None = None, arm_params=None,
               passes=None, order=None, outcome=None, fk_samples=None, rng=None,
               progress=None):
    """Train both nets at once from their current weights (7.3.2, last paragraph).

    Parameters
    ----------
    fk, ik : RBFNet
        Forward and inverse nets, trained in place.
    kp : KinematicParams, optional
        Mesh, step sizes and defaults for the arguments below.
    arm_params : ArmParams, optional
        Arm of the true endpoint (4.1) and of the mesh's IK.
    passes : int, optional
        Number of passes (default ``kp.passes``).
    order : {"shuffle", "mesh_x", "mesh_y"}, optional
        Presentation order (default ``kp.order``).
    outcome : {"arm", "model"}, optional
        The ``x`` of the distal error (default ``kp.outcome``).
    fk_samples : {"mesh", "actions"}, optional
        Forward-net samples (default ``kp.joint_fk_samples``).
    rng : numpy.random.Generator, optional
        Shuffling generator (default seeded with ``kp.seed``).
    progress : callable, optional
        ``progress(iterable, total=, label=)`` wrapper.

    Returns
    -------
    dict
        ``fk_rms_mm`` and ``ik_rms_mm`` (passes, 2) training RMS per pass [mm], and
        ``outside_fk``, ``min_elbow`` as in :func:`train_ik`.
    """
    kp = kp or KinematicParams()
    p = arm_params or ArmParams()
    passes = kp.passes if passes is None else passes
    order, outcome = order or kp.order, outcome or kp.outcome
    fk_samples = fk_samples or kp.joint_fk_samples
    rng = rng if rng is not None else np.random.default_rng(kp.seed)
    run = _joint_pass(fk, ik, p, outcome, fk_samples)
    X = workspace_mesh(kp)
    Q = Arm(p).ik(X)
    hist = {"fk_rms_mm": [], "ik_rms_mm": [], "outside_fk": [], "min_elbow": []}
    for _ in _passes(passes, progress, f"fk+ik ({outcome}, {fk_samples}, {order})"):
        idx = presentation_order(X, order, rng)
        ik.stats.record(ik.grid, X[idx])
        if fk_samples == "mesh":
            fk.stats.record(fk.grid, Q[idx])
        (Wf, Wi), (e_fk, e_ik, theta) = run(
            [fk.W, ik.W], [X[idx], Q[idx]], [kp.alpha_fk, kp.alpha_ik],
            {"alpha_fk": kp.alpha_fk, "alpha_ik": kp.alpha_ik})
        fk.W, ik.W = Wf, Wi
        _record_theta(fk, theta, hist)
        hist["fk_rms_mm"].append(1e3 * _rms_rows(e_fk))
        hist["ik_rms_mm"].append(1e3 * _rms_rows(e_ik))
    return {k: np.array(v) for k, v in hist.items()}


def fk_errors(fk: RBFNet, x, arm_params=None):
    """Forward-net errors ``x - phi_fk(IK(x))`` at hand positions ``x``, (7.3).

    Parameters
    ----------
    fk : RBFNet
        Forward net.
    x : array-like
        Hand positions (N, 2) [m].
    arm_params : ArmParams, optional
        Arm of the exact IK.

    Returns
    -------
    ndarray
        (N, 2) [m].
    """
    x = check_finite("x", x).reshape(-1, 2)
    return x - fk.predict(Arm(arm_params).ik(x))


def ik_errors(ik: RBFNet, x, arm_params=None):
    """Inverse-net endpoint errors ``x_d - L(psi_ik(x_d))`` with the exact (4.1), as in
    Fig. 7-2.

    Parameters
    ----------
    ik : RBFNet
        Inverse net.
    x : array-like
        Desired hand positions (N, 2) [m].
    arm_params : ArmParams, optional
        Arm of (4.1).

    Returns
    -------
    ndarray
        (N, 2) [m].
    """
    x = check_finite("x", x).reshape(-1, 2)
    return x - Arm(arm_params).fk(ik.predict(x))


def rms_mm(err):
    """RMS of errors per axis in millimetres, ``{"x": ..., "y": ...}``.

    Parameters
    ----------
    err : array-like
        Errors (N, 2) [m].
    """
    r = 1e3 * _rms_rows(np.asarray(err, float).reshape(-1, 2))
    return {"x": float(r[0]), "y": float(r[1])}


class KinematicModels(NamedTuple):
    """A trained pair: ``(fk, ik, info)``; ``info`` holds parameters and validation.

    Parameters
    ----------
    fk : RBFNet
        Forward kinematic net theta -> x.
    ik : RBFNet
        Inverse kinematic net x_d -> theta.
    info : dict
        Metadata stored with the nets (parameters, validation RMS, how obtained).
    """

    fk: RBFNet
    ik: RBFNet
    info: dict


def _meta_key(kp, arm_params):
    return {"kinematic_params": asdict(kp), "arm_params": asdict(arm_params or ArmParams())}


def _jsonable(d):
    import json
    return json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist")
                                 else str(o)))


def _pair_id(fk, ik):
    """Hash of both nets' weights: stored in both files, so that a forward and an inverse
    net from different trainings are never loaded as one pair."""
    import hashlib
    h = hashlib.sha256()
    for net in (fk, ik):
        h.update(np.ascontiguousarray(net.W, dtype=float).tobytes())
    return h.hexdigest()[:16]


def save_models(out_dir, fk: RBFNet, ik: RBFNet, kp: KinematicParams | None = None,
                arm_params=None, **metadata):
    """Save both nets as ``out_dir/fk.npz`` and ``out_dir/ik.npz`` (:meth:`RBFNet.save`,
    each with a checksum and the id of the pair).

    Parameters
    ----------
    out_dir : str or Path
        Folder (created if needed), e.g. ``out/models``.
    fk, ik : RBFNet
        The nets.
    kp : KinematicParams, optional
        Parameters they were trained with (stored; :func:`load_or_train` compares them).
    arm_params : ArmParams, optional
        Arm they were trained on (stored likewise).
    **metadata
        JSON-serialisable extras (e.g. validation RMS).

    Returns
    -------
    tuple of Path
        The two files.
    """
    out_dir = Path(out_dir)
    key = _jsonable(_meta_key(kp or KinematicParams(), arm_params))
    extra = _jsonable(metadata)
    paths = out_dir / "fk.npz", out_dir / "ik.npz"
    pair = _pair_id(fk, ik)
    fk.save(paths[0], **key, **extra, pair=pair)
    ik.save(paths[1], **key, **extra, pair=pair)
    return paths


def _load_checked(out_dir, kp, arm_params):
    """``(models, damaged)``: the nets (None if missing, trained with other parameters
    or damaged) and ``[(path, reason)]`` of the files that are damaged."""
    out_dir = Path(out_dir)
    paths = out_dir / "fk.npz", out_dir / "ik.npz"
    if not all(p.exists() for p in paths):
        return None, []
    loaded, damaged = [], []
    for path, grid in zip(paths, (fk_grid(kp), ik_grid(kp))):
        try:
            net, meta = RBFNet.load(path)
        except ValueError as exc:
            damaged.append((path, str(exc)))
            continue
        loaded.append((path, grid, net, meta))
    key = _jsonable(_meta_key(kp, arm_params))
    if any(any(m.get(k) != v for k, v in key.items()) for *_, m in loaded):
        return None, damaged           # trained with other parameters: retrain
    for path, grid, net, meta in loaded:   # the right parameters but not the right net
        if net.grid != grid or net.n_out != 2:
            damaged.append((path, f"{path}: holds a net on {net.grid} with {net.n_out} "
                                  f"outputs, the parameters need {grid} with 2"))
    if damaged:
        return None, damaged
    (_, _, fk, mf), (_, _, ik, mi) = loaded
    pair = _pair_id(fk, ik)
    if not mf.get("pair") == mi.get("pair") == pair:
        why = (f"{paths[0]} and {paths[1]} are not one trained pair (pair ids "
               f"{mf.get('pair')}, {mi.get('pair')}; weights give {pair})")
        return None, [(p, why) for p in paths]
    return KinematicModels(fk, ik, {**mf, "loaded_from": str(out_dir)}), []


def load_models(out_dir, kp: KinematicParams | None = None, arm_params=None):
    """Load the nets saved by :func:`save_models` if they match ``kp`` and the arm.

    Parameters
    ----------
    out_dir : str or Path
        Folder holding ``fk.npz`` and ``ik.npz``.
    kp : KinematicParams, optional
        Expected training parameters.
    arm_params : ArmParams, optional
        Expected arm.

    Returns
    -------
    KinematicModels or None
        ``None`` if a file is missing or was trained with other parameters.

    Raises
    ------
    ValueError
        Naming the file if one is damaged, altered, holds non-finite weights or does not
        belong with the other (:func:`load_or_train` sets such files aside and retrains).
    """
    models, damaged = _load_checked(out_dir, kp or KinematicParams(), arm_params)
    if damaged:
        raise ValueError(damaged[0][1])
    return models


def load_or_train(out_dir, kp: KinematicParams | None = None, arm_params=None,
                  quick=False, progress=None):
    """The kinematic nets of section 7.3: loaded from ``out_dir`` or trained and saved.

    A damaged file (unreadable, altered, non-finite weights, not one of the pair) is
    reported on stderr by path in one line, set aside as ``fk.bad`` / ``ik.bad``, and
    both nets are retrained.

    Training: forward net from zero (:func:`train_fk`), then the inverse net by the
    distal teacher through it (:func:`init_ik`, :func:`train_ik`), all per ``kp``.

    Parameters
    ----------
    out_dir : str or Path
        Folder of ``fk.npz`` / ``ik.npz`` (e.g. ``out/models``).
    kp : KinematicParams, optional
        Parameters (thesis defaults; :func:`quick_params` of them if ``quick``).
    arm_params : ArmParams, optional
        Arm.
    quick : bool
        Use :func:`quick_params` (seconds instead of about a minute).
    progress : callable, optional
        ``progress(iterable, total=, label=)`` wrapper.

    Returns
    -------
    KinematicModels
        ``(fk, ik, info)``; index 1 is the inverse net.
    """
    kp = kp or KinematicParams()
    if quick:
        kp = quick_params(kp)
    # processes that need the nets at once train them once: the others wait, then load
    with file_lock(Path(out_dir) / ".kinematics.lock"):
        return _load_or_train(out_dir, kp, arm_params, progress)


def _load_or_train(out_dir, kp, arm_params, progress):
    found, damaged = _load_checked(out_dir, kp, arm_params)
    if found is not None:
        return found
    for path, reason in damaged:
        bad = path.with_suffix(".bad")
        try:
            path.replace(bad)
        except FileNotFoundError:  # another process set it aside
            pass
        print(f"symmotor: damaged model set aside as {bad} and retrained: {reason}",
              file=sys.stderr)
    t0 = time.time()
    fk = new_fk_net(kp)
    train_fk(fk, kp, arm_params, progress=progress)
    ik = init_ik(new_ik_net(kp), kp, arm_params)
    train_ik(ik, fk, kp, arm_params, progress=progress)
    V = validation_mesh(kp)
    info = {"fk_rms_mm": rms_mm(fk_errors(fk, V, arm_params)),
            "ik_rms_mm": rms_mm(ik_errors(ik, V, arm_params)),
            "train_wall_s": time.time() - t0}
    save_models(out_dir, fk, ik, kp, arm_params, **info)
    return KinematicModels(fk, ik, {**info, **_jsonable(_meta_key(kp, arm_params))})
