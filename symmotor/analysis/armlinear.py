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
           "feedback_error_step_limit", "learning_loop_map", "LearningLoopBoundary",
           "learning_loop_boundary", "StepSizes", "propose_step_sizes"]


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


def _expm_symbolic(M, squarings=9, order=12):
    """``exp(M)`` of a symbolic matrix in CasADi operations (so that continuation can
    differentiate it twice; :func:`scipy.linalg.expm` takes numbers only): the Taylor
    polynomial of ``M / 2**squarings``, squared back (accurate to rounding for
    ``|M| / 2**squarings`` well below 1)."""
    n = M.shape[0]
    A = M / 2.0 ** squarings
    E, term = ca.DM.eye(n), ca.DM.eye(n)
    for k in range(1, order + 1):
        term = ca.mtimes(term, A) / k
        E = E + term
    for _ in range(squarings):
        E = ca.mtimes(E, E)
    return E


def learning_loop_map(g_norm2, plant=None, posture_q=None, dt=0.005, parameter="b_c",
                      scale=10.0, alpha_scale=0.01):
    """The feedback-error loop (7.7) at rest as a map ``P(xi, a, c)`` with the step size
    and a field parameter symbolic.

    ``xi = [s; u]`` (arm state deviation and the inverse model's output), and with the
    zero-order hold ``(Ad, Bd)`` of the arm linearised at ``posture_q`` with the field
    parameter ``parameter = scale c``, ``P = [[Ad - k Bd C, Bd], [-k C, I]] xi`` with
    ``k = alpha ||g||^2`` and ``alpha = alpha_scale a``: the loop of
    :func:`feedback_error_step_limit`, whose stability boundary
    :func:`learning_loop_boundary` continues.

    Parameters
    ----------
    g_norm2 : float
        ``||g||^2`` of the inverse model's activation vector at the posture.
    plant : Plant, optional
        The arm and its field (the thesis's arm in the curl field by default).
    posture_q : array-like, optional
        Joint angles of the rest posture (home, the target centre, by default).
    dt : float
        Learning interval [s].
    parameter : str
        The field parameter ``c`` sets.
    scale, alpha_scale : float
        Units of ``c`` and ``a``.

    Returns
    -------
    casadi.Function
        ``(xi, a, c) -> P``.

    Examples
    --------
    At ``c = 0`` the map's spectral radius is the one of
    :func:`feedback_error_step_limit`'s loop:

    >>> import casadi as ca
    >>> import numpy as np
    >>> from symmotor.analysis.armlinear import learning_loop_map
    >>> from symmotor.model.arm import Arm
    >>> q = Arm().ik([0.0, 0.35])
    >>> P = learning_loop_map(4.2, posture_q=q)
    >>> xi = ca.SX.sym("xi", 6)
    >>> L = ca.Function("L", [xi], [ca.jacobian(P(xi, 5.0, 0.0), xi)])(np.zeros(6))
    >>> round(float(np.max(np.abs(np.linalg.eigvals(np.asarray(L))))), 4)
    1.0146
    """
    from symmotor.model.arm import Arm
    from symmotor.model.params import TargetParams

    plant = plant or Plant()
    q = np.asarray(Arm(plant.arm).ik(TargetParams().center) if posture_q is None
                   else posture_q, float)
    names = list(plant.field.names)
    if parameter not in names:
        raise ValueError(f"parameter {parameter!r} is not a field parameter of the plant; "
                         f"it has {names}")
    a, c = ca.SX.sym("a"), ca.SX.sym("c")
    pf = [ca.SX(float(v)) for v in np.asarray(plant.values()).ravel()]
    pf[names.index(parameter)] = scale * c
    s, qe = ca.SX.sym("s", 4), ca.SX.sym("qe", 2)
    y = arm_mod.fk(s[:2], plant.arm)
    ode = plant.rhs(s, qe, ca.vertcat(*pf), y, y)[0]
    lin = ca.Function("lin", [s, qe, c], [ode, ca.jacobian(ode, s), ca.jacobian(ode, qe)])
    rest = np.r_[q, 0.0, 0.0]
    ode0, _, B0 = lin(rest, q, 0.0)  # q_eq with zero joint acceleration
    qe0 = q - np.linalg.solve(np.asarray(B0)[2:], np.asarray(ode0).ravel()[2:])
    _, A, B = lin(rest, qe0, c)
    M = ca.blockcat([[A, B], [ca.SX.zeros(2, 6)]])
    E = _expm_symbolic(M * dt)
    Ad, Bd = E[:4, :4], E[:4, 4:]
    C = ca.horzcat(ca.SX.eye(2), ca.SX.zeros(2, 2))
    k = alpha_scale * a * float(g_norm2)
    L = ca.blockcat([[Ad - k * ca.mtimes(Bd, C), Bd], [-k * C, ca.SX.eye(2)]])
    xi = ca.SX.sym("xi", 6)
    return ca.Function("loop", [xi, a, c], [ca.mtimes(L, xi)], ["xi", "a", "c"], ["xi_next"])


@dataclass(frozen=True, eq=False)
class LearningLoopBoundary:
    """The learning loop's stability boundary (:func:`learning_loop_boundary`).

    Parameters
    ----------
    summary : dict
        JSON-safe results.
    branch : Branch or None
        The loop's fixed point ``xi = 0`` continued in the step size at the first field
        value (None without a loss of stability).
    """

    summary: dict
    branch: object


def learning_loop_boundary(g_norm2, plant=None, posture_q=None, parameter="b_c",
                           values=(0.0, 20.0, 40.0, 60.0), alpha_p=(0.1, 5.0),
                           task_alpha=None, dt=0.005, scale=10.0, alpha_scale=0.01):
    """The stability boundary of the feedback-error loop (7.7) in (field parameter, step
    size), continued.

    The loop's fixed point ``xi = 0`` of :func:`learning_loop_map` is continued in the
    step size at the first of ``values`` (``alpha = alpha_scale p``, ``p`` over
    ``alpha_p``) to where it loses stability (a Neimark-Sacker or flip point), and that
    point is continued in the field parameter
    (:func:`~symmotor.analysis.continuation.continue_special_point`) in pieces that land
    on each of ``values``, where it is checked against the bisection of the spectral
    radius (:func:`feedback_error_step_limit`). Along the curve the crossing
    multipliers must be the largest (a true boundary). With ``task_alpha`` the fixed
    point is also continued in the field parameter at that step size: the field value
    beyond which it destabilises the loop.

    Parameters
    ----------
    g_norm2 : float
        ``||g||^2`` of the inverse model at the posture.
    plant : Plant, optional
        The arm and its field.
    posture_q : array-like, optional
        Joint angles of the rest posture (home by default).
    parameter : str
        The field parameter.
    values : sequence of float
        Its values, increasing: the curve's start, the ends of its pieces and the
        checks.
    alpha_p : (float, float)
        Range of the step-size continuation in units of ``alpha_scale``.
    task_alpha : float, optional
        A step size whose loss of stability in the field parameter is located.
    dt : float
        Learning interval [s].
    scale, alpha_scale : float
        Units of the field parameter and of the step size in continuation.

    Returns
    -------
    LearningLoopBoundary
        ``summary``: ``<parameter>`` and ``alpha_id`` along the curve, ``kind``,
        ``angle_rad`` and ``frequency_hz`` of the crossing multipliers,
        ``largest_other_modulus``, ``g_norm2``, ``checks`` (``<parameter>``,
        ``continued``, ``bisection``, ``relative_difference``), with ``task_alpha``
        ``tasks_alpha_id`` and ``tasks_alpha_unstable_above_<parameter>``, and
        ``wall_s``; or ``error`` if the loop keeps its stability over ``alpha_p``.

    Examples
    --------
    >>> from symmotor.analysis.armlinear import (feedback_error_step_limit,
    ...                                          learning_loop_boundary)
    >>> from symmotor.model.arm import Arm
    >>> q = Arm().ik([0.0, 0.35])
    >>> b = learning_loop_boundary(4.2, posture_q=q, values=(0.0, 20.0)).summary
    >>> ref = feedback_error_step_limit(4.2, posture_q=q, field={"b_c": 20.0}).alpha_limit
    >>> b["kind"], b["b_c"][-1], bool(abs(b["alpha_id"][-1] - ref) < 1e-6 * ref)
    ('neimark_sacker', 20.0, True)
    """
    import time

    from symmotor.analysis.continuation import (SpecialPoint, continue_fixed_points,
                                                continue_special_point)
    from symmotor.model.arm import Arm
    from symmotor.model.params import TargetParams

    t0 = time.time()
    values = [float(v) for v in values]
    if len(values) < 2 or any(b <= a for a, b in zip(values, values[1:])):
        raise ValueError(f"values must be two or more increasing numbers, got {values}")
    plant_ = plant or Plant()
    q = np.asarray(Arm(plant_.arm).ik(TargetParams().center) if posture_q is None
                   else posture_q, float)
    P3 = learning_loop_map(g_norm2, plant, q, dt, parameter, scale, alpha_scale)
    xi, a = ca.SX.sym("xi", 6), ca.SX.sym("a")
    P1 = ca.Function("loop0", [xi, a], [P3(xi, a, values[0] / scale)])
    branch = continue_fixed_points(P1, np.zeros(6), alpha_p[0], alpha_p[1], step=0.05,
                                   max_step=0.25)
    crossing = next((sp for sp in branch.special if sp.kind != "fold"), None)
    if crossing is None:
        lo, hi = alpha_scale * alpha_p[0], alpha_scale * alpha_p[1]
        return LearningLoopBoundary({"error": f"no loss of stability in alpha_id in "
                                              f"({lo:g}, {hi:g})",
                                     parameter: [], "alpha_id": []}, None)
    # Continue in pieces that land on each checked value exactly.
    p1, p2, theta = [], [], []
    point, start = crossing, values[0]
    for stop in values[1:]:
        curve = continue_special_point(P3, point, start / scale, stop / scale, map=True,
                                       step=0.05, max_step=0.25)
        keep = slice(0 if not p1 else 1, None)
        p1 += (alpha_scale * curve.p1[keep]).tolist()
        p2 += (scale * curve.p2[keep]).tolist()
        theta += np.angle(curve.eigenvalue[keep]).tolist()
        if curve.stop != "p_stop":
            break
        point = SpecialPoint(crossing.kind, float(curve.p1[-1]), curve.x[-1], 0, {})
        start = stop
    p1, p2 = np.array(p1), np.array(p2)
    # Along the curve, the crossing multiplier must be the largest (a true boundary).
    c = ca.SX.sym("c")
    jac = ca.Function("L", [a, c], [ca.jacobian(P3(xi, a, c), xi)])  # P is linear in xi
    others = []
    for al, b in zip(p1, p2):
        mods = np.sort(np.abs(np.linalg.eigvals(np.asarray(jac(al / alpha_scale,
                                                               b / scale), float))))[::-1]
        others.append(float(mods[2] if crossing.kind == "neimark_sacker" else mods[1]))
    checks = []
    for b in values:
        j = int(np.argmin(np.abs(p2 - b)))
        if abs(p2[j] - b) > 1e-9:
            continue
        ref = feedback_error_step_limit(g_norm2, plant=plant, posture_q=q,
                                        field={parameter: b}, dt=dt).alpha_limit
        checks.append({parameter: b, "continued": float(p1[j]), "bisection": ref,
                       "relative_difference": abs(p1[j] - ref) / ref})
    res = {parameter: p2.tolist(), "alpha_id": p1.tolist(), "kind": crossing.kind}
    if task_alpha is not None:
        # The field value beyond which the step destabilises the loop, located directly
        # by continuing the loop's fixed point in the field parameter at that step.
        c = ca.SX.sym("c")
        at_task = ca.Function("loop_tasks", [xi, c], [P3(xi, task_alpha / alpha_scale, c)])
        in_b = continue_fixed_points(at_task, np.zeros(6), values[0] / scale,
                                     values[-1] / scale, step=0.05, max_step=0.25)
        lost = [scale * sp.p for sp in in_b.special if sp.kind != "fold"]
        res.update({"tasks_alpha_id": task_alpha,
                    f"tasks_alpha_unstable_above_{parameter}":
                        float(lost[0]) if lost else None})
    res.update({"angle_rad": theta,
                "frequency_hz": (np.abs(theta) / (2 * np.pi * dt)).tolist(),
                "largest_other_modulus": max(others) if others else None,
                "g_norm2": g_norm2, "checks": checks, "wall_s": time.time() - t0})
    return LearningLoopBoundary(res, branch)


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
    The limit is the loop's at rest, where the measured and the desired hand velocity are
    both zero: it is the same for either ``params.id_velocity``. Along a reach the learned weights can destabilise the
    arm through the inverse nets' hand-velocity input at smaller steps than this (a
    property of what was learned, not of the step alone):
    :func:`symmotor.analysis.reach.reach_stability` tells, and
    ``train(..., monitor=ReachMonitor())`` flags such reaches while training runs;
    ``ControllerParams(id_velocity="desired")`` removes that path.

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
        u = q if ctrl.ik is None else ctrl.ik.predict(x)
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

