"""Linearisations of the equilibrium-point arm (4.11) in a force field (the plant).

Arm-specific stability questions, answered on the 4-state arm alone with CasADi AD (the
generic toolkit is :mod:`symmotor.analysis.stability`):

* :func:`arm_linearisation`: the ``control.StateSpace`` of the arm about a posture (at
  rest or in motion, frozen time), input the equilibrium point, output the hand;
* :func:`arm_poles_over_workspace`: poles, damping ratios and natural frequencies over a
  grid of hand positions;
* :func:`critical_curl_gain`: the smallest gain of each sign of a field parameter (the
  curl field's ``b_c`` by default) that destabilises the linearised arm;
* :func:`feedback_error_step_limit`: the largest stable step size of feedback-error
  learning (7.7) as a discrete 5 ms loop around the linearised arm.

Usage
-----
1. Linearise the arm at a posture (joint angles; :meth:`symmotor.model.arm.Arm.ik` gives
   them from a hand position), optionally with field values (the curl field of gain
   ``b_c`` by default) and moving with joint velocity ``velocity``::

       from symmotor.analysis import armlinear
       sys = armlinear.arm_linearisation(posture_q=(0.0, 1.5), field={"b_c": 40.0})
       sys.poles()                  # all Re < 0: the arm is stable there

2. Survey the workspace (``n`` x ``n`` grid of hand positions)::

       w = armlinear.arm_poles_over_workspace(n=3, field={"b_c": 40.0})
       w.zeta.min(), w.wn.max()

3. Ask how strong a field the arm tolerates, at rest (gyroscopic: none is found) and in
   motion at a hand speed [m/s]::

       armlinear.critical_curl_gain(speed=1.0).to_dict()

4. Bound the inverse model's learning rate by the 5 ms loop, given ``||g||^2`` of its
   activation vector::

       armlinear.feedback_error_step_limit(4.2).alpha_limit
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from symmotor.model import arm as arm_mod
from symmotor.model.params import check_finite
from symmotor.model.plant import Plant

__all__ = ["arm_linearisation", "WorkspacePoles", "arm_poles_over_workspace",
           "CriticalGain", "critical_curl_gain", "LearningLoopLimit",
           "feedback_error_step_limit", "StepSizes", "propose_step_sizes"]


@functools.lru_cache(maxsize=16)
def _arm_model(plant: Plant):
    """CasADi functions of the EP-controlled arm (4.11) in the plant's field (parameter
    vector ``p``; the reach's path is the posture itself)."""
    q, dq, qe = ca.SX.sym("q", 2), ca.SX.sym("dq", 2), ca.SX.sym("q_eq", 2)
    pf = ca.SX.sym("p", plant.n_p)
    s = ca.vertcat(q, dq)
    y = arm_mod.fk(q, plant.arm)
    ode = plant.rhs(s, qe, pf, y, y)[0]
    lin = ca.Function("arm_lin", [q, dq, qe, pf],
                      [ode, ca.jacobian(ode, s), ca.jacobian(ode, qe), ca.jacobian(y, s)],
                      ["q", "dq", "q_eq", "p"], ["ode", "A", "B", "C"])
    return lin


def arm_linearisation(plant=None, posture_q=(0.0, 1.5), field=None, velocity=None,
                      q_eq=None):
    """Linearisation of the equilibrium-point arm (4.11) in the plant's field, by AD.

    ``H theta'' + C theta' + B theta' + K theta = K theta_eq + J^T F`` with the field's
    force ``F`` (the curl ``F = b_c [[0, -1], [1, 0]] J theta'`` (6.1)/(7.8) by default),
    state ``[theta, theta']``, input ``theta_eq``, output the hand position (4.1).

    Parameters
    ----------
    plant : Plant or None
        The thesis's arm in the curl field if None.
    posture_q : array-like, shape (2,)
        Joint angles of the operating point [rad].
    field : dict, optional
        Field parameter values, e.g. ``{"b_c": 40.0}`` [N s/m] (positive:
        counter-clockwise, reading 2 of the README).
    velocity : array-like, shape (2,), or None
        Joint velocity of the operating point [rad/s]; None: at rest.
    q_eq : array-like, shape (2,), or None
        Equilibrium-point input; if None, the one giving zero joint acceleration (at rest:
        ``q_eq = posture_q``; in motion a frozen-time, zero-acceleration operating point).

    Returns
    -------
    control.StateSpace
        States ``theta1, theta2, dtheta1, dtheta2``; inputs ``theta_eq1, theta_eq2``;
        outputs ``x, y``.

    Examples
    --------
    At rest in a 40 N s/m curl field the arm is stable (the field does no work):

    >>> import numpy as np
    >>> from symmotor.analysis.armlinear import arm_linearisation
    >>> sys = arm_linearisation(posture_q=(0.0, 1.5), field={"b_c": 40.0})
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (4, 2, 2)
    >>> print(np.round(np.sort_complex(sys.poles()), 3))
    [-124.608+0.j     -38.112+0.j      -4.168-5.738j   -4.168+5.738j]
    """
    import control

    plant = plant or Plant()
    pv = plant.values(**(field or {}))
    q = check_finite("posture_q", posture_q).ravel()
    dq = np.zeros(2) if velocity is None else check_finite("velocity", velocity).ravel()
    if q.shape != (2,) or dq.shape != (2,):
        raise ValueError(f"posture_q and velocity must have 2 entries, got {q.shape} and "
                         f"{dq.shape}")
    lin = _arm_model(plant)
    if q_eq is None:
        # qdd is affine in q_eq: one exact Newton step from q_eq = q gives qdd = 0.
        ode, _, B, _ = lin(q, dq, q, pv)
        Bq = np.asarray(B)[2:]
        qe = q - np.linalg.solve(Bq, np.asarray(ode).ravel()[2:])
    else:
        qe = check_finite("q_eq", q_eq).ravel()
    _, A, B, C = lin(q, dq, qe, pv)
    return control.ss(np.asarray(A), np.asarray(B), np.asarray(C), np.zeros((2, 2)),
                      states=["theta1", "theta2", "dtheta1", "dtheta2"],
                      inputs=["theta_eq1", "theta_eq2"], outputs=["x", "y"])


@dataclass(frozen=True, eq=False)
class WorkspacePoles:
    """Poles of the linearised arm over a grid of hand positions.

    Parameters
    ----------
    positions : ndarray, shape (N, 2)
        Hand positions [m].
    q : ndarray, shape (N, 2)
        Joint angles (elbow theta2 > 0).
    poles : ndarray of complex, shape (N, 4)
    wn : ndarray, shape (N, 4)
        Natural frequencies [rad/s] (``control.damp``).
    zeta : ndarray, shape (N, 4)
        Damping ratios.
    field : dict
        Field values used.
    """

    positions: np.ndarray
    q: np.ndarray
    poles: np.ndarray
    wn: np.ndarray
    zeta: np.ndarray
    field: dict

    def to_dict(self):
        """JSON-safe form."""
        return {"positions": self.positions.tolist(), "q": self.q.tolist(),
                "poles": [[[float(z.real), float(z.imag)] for z in row] for row in self.poles],
                "wn": self.wn.tolist(), "zeta": self.zeta.tolist(), "field": dict(self.field)}


def arm_poles_over_workspace(plant=None, xs=None, ys=None, field=None, n=5):
    """Poles, damping ratios and natural frequencies of the arm at rest over the workspace.

    Parameters
    ----------
    plant : Plant or None
        The thesis's arm in the curl field if None.
    xs, ys : array-like or None
        Grid of hand coordinates [m]; ``n`` points over the workspace of section 7.3,
        x in [-0.20, 0.20], y in [0.15, 0.55], if None.
    field : dict, optional
        Field parameter values.
    n : int
        Grid points per axis when ``xs``/``ys`` are None.

    Returns
    -------
    WorkspacePoles
    """
    import control

    plant = plant or Plant()
    xs = np.linspace(-0.20, 0.20, n) if xs is None else check_finite("xs", xs).ravel()
    ys = np.linspace(0.15, 0.55, n) if ys is None else check_finite("ys", ys).ravel()
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel()])
    arm = arm_mod.Arm(plant.arm)
    qs = arm.ik(pos).reshape(-1, 2)
    poles, wn, zeta = [], [], []
    for q in qs:
        w, z, pl = control.damp(arm_linearisation(plant, q, field), doprint=False)
        order = np.lexsort((pl.imag, pl.real))
        poles.append(pl[order])
        wn.append(w[order])
        zeta.append(z[order])
    return WorkspacePoles(pos, qs, np.array(poles), np.array(wn), np.array(zeta),
                          dict(field or {}))


@dataclass(frozen=True)
class CriticalGain:
    """Smallest gains of a field parameter that make the linearised arm lose stability.

    Parameters
    ----------
    positive : float or None
        Smallest value > 0 with a pole at Re >= 0; None if none up to ``limit``.
    negative : float or None
        Smallest |value| with value < 0 doing so; None if none up to ``limit``.
    limit : float
        Largest |value| searched.
    speed : float
        Hand speed of the operating point [m/s] (0: at rest).
    hand : tuple
        Hand position [m].
    resolution : float
        Scan step before bisection: an instability window narrower than this may be missed.
    """

    positive: float | None
    negative: float | None
    limit: float
    speed: float
    hand: tuple
    resolution: float

    def to_dict(self):
        """JSON-safe form."""
        return {"positive": self.positive, "negative": self.negative, "limit": self.limit,
                "speed": self.speed, "hand": list(self.hand), "resolution": self.resolution}


def critical_curl_gain(plant=None, hand=(0.0, 0.35), speed=0.0, directions=8,
                       limit=500.0, n_scan=200, tol=1e-3, parameter="b_c"):
    """Smallest |b_c| (each sign) at which the linearised arm has a pole with Re >= 0.

    At rest the curl force does no work (``x'^T R x' = 0``): it is gyroscopic, and with the
    positive-definite K and B the arm stays stable for any b_c, so None is expected. In
    motion (hand speed ``speed`` in each of ``directions`` headings, frozen-time
    linearisation of :func:`arm_linearisation`) the field's dependence on the posture can
    destabilise it. Scan ``|b_c|`` on ``n_scan`` steps up to ``limit``, then bisect the
    first stable-to-unstable step to ``tol``.

    Parameters
    ----------
    plant : Plant or None
        The thesis's arm in the curl field if None.
    hand : array-like, shape (2,)
        Hand position [m].
    speed : float
        Hand speed [m/s], >= 0.
    directions : int
        Number of equally spaced hand-velocity headings tried (worst case taken).
    limit : float
        Largest |b_c| searched [N s/m].
    n_scan : int
        Scan steps over ``(0, limit]``.
    tol : float
        Bisection tolerance on b_c [N s/m].
    parameter : str
        The field parameter scanned (the curl gain ``b_c`` by default); the others keep
        their defaults.

    Returns
    -------
    CriticalGain
    """
    plant = plant or Plant()
    plant.values(**{parameter: 0.0})  # the parameter exists
    hand = check_finite("hand", hand).ravel()
    if not speed >= 0:
        raise ValueError(f"speed must be >= 0, got {speed!r}")
    if not limit > 0:
        raise ValueError(f"limit must be > 0, got {limit!r}")
    if int(directions) != directions or directions < 1:
        raise ValueError(f"directions must be an integer >= 1, got {directions!r}")
    arm = arm_mod.Arm(plant.arm)
    q = arm.ik(hand)
    J = arm.jacobian(q)
    heads = np.arange(directions) * 2 * np.pi / directions if speed > 0 else [0.0]
    dqs = [np.linalg.solve(J, speed * np.array([np.cos(a), np.sin(a)])) for a in heads]

    def unstable(b):
        return any(np.linalg.eigvals(arm_linearisation(plant, q, {parameter: b}, dq).A)
                   .real.max() >= 0 for dq in dqs)

    step = limit / n_scan
    found = {}
    for sign, key in ((1.0, "positive"), (-1.0, "negative")):
        lo, hit = 0.0, None
        for i in range(1, n_scan + 1):
            b = i * step
            if unstable(sign * b):
                hit = b
                break
            lo = b
        if hit is not None:
            while hit - lo > tol:
                mid = 0.5 * (lo + hit)
                lo, hit = (lo, mid) if unstable(sign * mid) else (mid, hit)
        found[key] = None if hit is None else float(hit)
    return CriticalGain(found["positive"], found["negative"], float(limit), float(speed),
                        (float(hand[0]), float(hand[1])), float(step))


@dataclass(frozen=True)
class LearningLoopLimit:
    """Largest stable feedback-error step size of the 5 ms learning loop.

    Attributes
    ----------
    alpha_limit : float
        Step size at which the loop's spectral radius reaches 1 (None if stable up to
        ``alpha_max``).
    g_norm2 : float
        Squared norm of the inverse model's activation vector used.
    spectral_radius : dict
        Spectral radius at a few step sizes, ``{alpha: rho}``.
    """

    alpha_limit: float | None
    g_norm2: float
    spectral_radius: dict

    def to_dict(self):
        """JSON-safe form."""
        return {"alpha_limit": self.alpha_limit, "g_norm2": self.g_norm2,
                "spectral_radius": {str(k): v for k, v in self.spectral_radius.items()}}


def feedback_error_step_limit(g_norm2, plant=None, posture_q=(0.0, 1.5), field=None,
                              dt=0.005, alpha_max=1.0, probes=(0.01, 0.02, 0.05, 0.1)):
    """Stability limit of feedback-error learning (7.7) as a discrete integral loop.

    Every ``dt`` the inverse model's weights move by ``alpha u~ g^T``, so its output moves
    by ``alpha ||g||^2 u~`` with ``u~ ~ theta_d - theta`` (7.7); the arm then evolves for
    ``dt`` under the new equilibrium command. Linearising the arm about ``posture_q``
    (:func:`arm_linearisation`, zero-order hold over ``dt``) gives the loop
    ``[s; u]_{k+1} = [[Ad - a Bd C, Bd], [-a C, I]] [s; u]_k`` with ``a = alpha ||g||^2``
    and ``C`` the joint-angle rows; the limit is the ``alpha`` where its spectral radius
    reaches 1 (bisection).

    Parameters
    ----------
    g_norm2 : float
        ``||g||^2`` of the inverse model at a representative input.
    plant : Plant, optional
        The arm and its field (the thesis's arm in the curl field).
    posture_q : array-like
        Joint angles of the linearisation.
    field : dict, optional
        Field parameter values, e.g. ``{"b_c": 40.0}``.
    dt : float
        Learning interval [s].
    alpha_max : float
        Upper end of the search.
    probes : tuple of float
        Step sizes at which the spectral radius is reported.

    Returns
    -------
    LearningLoopLimit
        The limit (to 60 bisection steps), ``||g||^2`` and the spectral radius at
        ``probes``.

    Examples
    --------
    The inverse-model step of the tasks is far beyond the limit at the home posture:

    >>> from symmotor.analysis.armlinear import feedback_error_step_limit
    >>> from symmotor.model.arm import Arm
    >>> lim = feedback_error_step_limit(4.2, posture_q=Arm().ik([0.0, 0.35]),
    ...                                 probes=(0.01, 0.05))
    >>> round(lim.alpha_limit, 4)
    0.0214
    >>> {a: round(r, 4) for a, r in lim.spectral_radius.items()}
    {0.01: 0.9878, 0.05: 1.0146}
    """
    from scipy.linalg import expm
    sys = arm_linearisation(plant, posture_q, field)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    M = np.zeros((6, 6))
    M[:4, :4], M[:4, 4:] = A, B
    E = expm(M * dt)
    Ad, Bd = E[:4, :4], E[:4, 4:]
    C = np.hstack([np.eye(2), np.zeros((2, 2))])

    def rho(alpha):
        a = alpha * g_norm2
        L = np.block([[Ad - a * Bd @ C, Bd], [-a * C, np.eye(2)]])
        return float(np.max(np.abs(np.linalg.eigvals(L))))

    probe = {float(a): rho(a) for a in probes}
    if rho(alpha_max) < 1:
        return LearningLoopLimit(None, float(g_norm2), probe)
    lo, hi = 0.0, alpha_max
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rho(mid) < 1 else (lo, mid)
    return LearningLoopLimit(hi, float(g_norm2), probe)


@dataclass(frozen=True, eq=False)
class StepSizes:
    """Step sizes proposed by :func:`propose_step_sizes`.

    Attributes
    ----------
    alpha_id : float
        Inverse-model step: ``margin`` times the smallest feedback-error loop limit over
        the reach end points.
    alpha_fd : float
        Forward-model step: one update removes the fraction ``fd_fraction`` of the error at
        the end point with the largest ``||g_fd||^2``.
    limits : list of dict
        Per end point: ``x`` [m], ``g_id_norm2``, ``alpha_limit`` (None: stable to 1),
        ``g_fd_norm2``.
    """

    alpha_id: float
    alpha_fd: float
    limits: list

    def to_dict(self):
        """JSON-safe form."""
        return {"alpha_id": self.alpha_id, "alpha_fd": self.alpha_fd,
                "limits": list(self.limits)}


def propose_step_sizes(ctrl, points, field=None, margin=0.5, fd_fraction=0.076):
    """Step sizes for a controller's nets on a plant, reaches and field of one's own.

    The feedback-error loop (7.7) of the inverse model is stable below the limit of
    :func:`feedback_error_step_limit`, which depends on the posture, the field and the
    net's activation norm ``||g_id||^2`` at the hand (at rest: input ``(x, 0, x)``); the
    proposal keeps ``margin`` of the smallest limit over ``points``. The forward model's
    step is set so that one update removes ``fd_fraction`` of the error where
    ``||g_fd||^2`` (input ``(x, 0, u(x))``, ``u`` the controller's kinematic model) is
    largest: the thesis's tasks use 0.076 (``alpha_fd = 0.02``; its 0.2 removes 76 % and
    makes the net track rather than model, see "Three choices" of the documentation).

    Parameters
    ----------
    ctrl : Controller
        Its plant, kinematic model and module 0's grids are used.
    points : array-like, shape (n, 2)
        Hand positions the reaches start and end at [m] (centre and targets).
    field : dict, optional
        Field parameter values of the context to be learned.
    margin : float
        Fraction of the smallest loop limit, in (0, 1].
    fd_fraction : float
        Fraction of the error one forward update removes, in (0, 1).

    Returns
    -------
    StepSizes

    Notes
    -----
    The limit is the loop's at rest. Along a reach the learned weights can destabilise the
    arm through the inverse nets' hand-velocity input at smaller steps than this (a
    property of what was learned, not of the step alone):
    :func:`symmotor.analysis.reach.reach_stability` tells, and
    ``train(..., monitor=ReachMonitor())`` flags such reaches while training runs.

    Examples
    --------
    >>> import numpy as np
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.recipes import empty_module
    >>> from symmotor.analysis.armlinear import propose_step_sizes
    >>> ctrl = Controller([empty_module(3, 3)], lam=[1.0], strategy="fixed")
    >>> home = np.array([0.0, 0.35])
    >>> steps = propose_step_sizes(ctrl, [home, home + [0.1, 0.0]], field={"b_c": 40.0})
    >>> 0 < steps.alpha_id < 0.0087 and 0 < steps.alpha_fd < 0.1
    True
    """
    from symmotor.model.arm import Arm
    pts = check_finite("points", points).reshape(-1, 2)
    if not 0 < margin <= 1:
        raise ValueError(f"margin must be in (0, 1], got {margin!r}")
    if not 0 < fd_fraction < 1:
        raise ValueError(f"fd_fraction must be in (0, 1), got {fd_fraction!r}")
    arm, module = Arm(ctrl.arm_params), ctrl.modules[0]
    rows = []
    for x in pts:
        q = arm.ik(x)
        g_id = module.id.activations(np.r_[x, 0.0, 0.0, x])
        u = arm.ik(x) if ctrl.ik is None else ctrl.ik.predict(x)
        g_fd = module.fd.activations(np.r_[x, 0.0, 0.0, u])
        g2 = float(np.sum(g_id ** 2))
        lim = feedback_error_step_limit(g2, plant=ctrl.plant, posture_q=q, field=field,
                                        dt=ctrl.move.dt, probes=())
        rows.append({"x": x.tolist(), "g_id_norm2": g2, "alpha_limit": lim.alpha_limit,
                     "g_fd_norm2": float(np.sum(g_fd ** 2))})
    finite = [r["alpha_limit"] for r in rows if r["alpha_limit"] is not None]
    alpha_id = margin * (min(finite) if finite else 1.0)
    alpha_fd = fd_fraction / max(r["g_fd_norm2"] for r in rows)
    return StepSizes(float(alpha_id), float(alpha_fd), rows)

