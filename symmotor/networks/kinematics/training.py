"""Training of the kinematic nets: the forward net by supervised gradient descent (7.3.1),
the inverse net by the distal supervised teacher through it (7.3.2), and both at once."""
from __future__ import annotations

import casadi as ca
import numpy as np

from symmotor.model import arm as arm_mod
from symmotor.model.arm import Arm
from symmotor.model.params import ArmParams
from symmotor.networks.kinematics.errors import _rms_rows
from symmotor.networks.kinematics.params import (_INITS, _JOINT, _OUTCOMES, KinematicParams, presentation_order,
                        workspace_mesh)
from symmotor.networks.rbf import CompiledPass, RBFNet

__all__ = ["train_fk", "distal_step_function", "joint_step_function", "init_ik",
           "train_ik", "train_both"]


def _passes(n, progress, label):
    it = range(n)
    return progress(it, total=n, label=label) if progress is not None else it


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
