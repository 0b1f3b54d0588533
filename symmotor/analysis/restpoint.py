"""Rest-point maps: the arm at rest under the frozen blended command (5.8), continued
against a blend of modules or a field parameter, with Hopf points located and confirmed
by a kicked nonlinear run (learning frozen; beyond the thesis).

The arm rows of (8.1) under ``u = psi_k(x_d) + sum_i lambda_i W_i g_id(x, xdot, x_d)``,
``x_d`` the home position, from the controller's own
:meth:`~symmotor.control.controller.Controller.arm_rhs` with the weights held
(:func:`rest_function`), are continued by
:func:`~symmotor.analysis.continuation.continue_equilibria` (:func:`rest_point_map`).
A Hopf point where the rest point changes stability is confirmed by integrating the
nonlinear arm after a kick on both sides of it (:func:`confirm_hopf`): the oscillation
decays on the stable side and grows on the other, at the rates the eigenvalues predict.
The arm block of the coupled system at the same point is
:func:`symmotor.analysis.restspectrum.arm_block_spectrum`.

Usage
-----
::

    from symmotor.analysis import restpoint
    rp = restpoint.rest_point_map(ctrl)                       # lambda = (1 - s, s)
    rp.hopf(), rp.summary()
    conf = restpoint.confirm_hopf(rp.function, rp.branch, rp.changing_hopf(), T=12.0)
    summary, in_s, alone = restpoint.rest_point_maps(ctrl, "b_c", 60.0, 10.0)  # all of it
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from symmotor.analysis.continuation import continue_equilibria
from symmotor.model.arm import Arm
from symmotor.model.params import TargetParams
from symmotor.model.simulate import make_integrator

__all__ = ["rest_function", "rest_start", "RestPointMap", "rest_point_map",
           "rest_point_maps", "kicked_growth_rate", "confirm_hopf"]


def _home(home):
    return np.asarray(TargetParams().center if home is None else home, float)


def rest_function(ctrl, lam=None, field=None, home=None, parameter="b_c", scale=1.0,
                  blend=None):
    """The arm at rest under the frozen blended command (5.8) as ``F(x, p)``.

    ``x`` is the arm state ``(theta, theta_dot)`` and ``F`` the arm rows of (8.1) from the
    controller's :meth:`~symmotor.control.controller.Controller.arm_rhs` with the inverse
    models' weights held, ``x_d`` = home (its velocity zero, which inverse nets that see
    the desired velocity, ``params.id_velocity="desired"``, are fed). With ``lam=None`` the parameter is the blend
    ``s``: ``lambda = (1 - s, s)`` for two modules, or ``(1 - s) a + s b`` for
    ``blend=(a, b)``, in the field ``field``; otherwise ``lambda`` is fixed and the
    parameter sets the field parameter ``parameter`` to ``scale p``.

    Parameters
    ----------
    ctrl : Controller
        Supplies the equations and the weights.
    lam : array-like, optional
        Fixed responsibilities (the parameter is then the field parameter).
    field : dict, optional
        Field parameter values (other than the continued one).
    home : array-like, optional
        Home hand position [m] (the target centre).
    parameter : str
        The continued field parameter when ``lam`` is given.
    scale : float
        Its units: ``parameter = scale p``.
    blend : (array-like, array-like), optional
        The two ends of the blend (any number of modules).

    Returns
    -------
    casadi.Function
        ``(x, p) -> xdot``.

    Examples
    --------
    An empty module gives no command: the arm's own passive dynamics, at rest at any
    posture with zero velocity.

    >>> import numpy as np
    >>> from symmotor.analysis.restpoint import rest_function, rest_start
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.recipes import empty_module
    >>> ctrl = Controller([empty_module(2, 2, name=str(i)) for i in range(2)])
    >>> F = rest_function(ctrl)
    >>> x0 = rest_start(ctrl)
    >>> float(np.max(np.abs(np.asarray(F(x0, 0.3)))))
    0.0
    """
    home = _home(home)
    x, p = ca.MX.sym("x", 4), ca.MX.sym("p")
    names = list(ctrl.plant.field.names)
    pf = [ca.MX(float(v)) for v in np.asarray(ctrl.plant.values(**(field or {}))).ravel()]
    if lam is None:
        if blend is not None:
            a, b = (ca.DM(np.asarray(v, float)) for v in blend)
            if a.numel() != ctrl.n or b.numel() != ctrl.n:
                raise ValueError(f"blend ends must have {ctrl.n} entries, got "
                                 f"{a.numel()} and {b.numel()}")
            lam_x = (1 - p) * a + p * b
        elif ctrl.n != 2:
            raise ValueError(f"the blend lambda = (1 - s, s) needs two modules, got "
                             f"{ctrl.n}; pass blend=(a, b)")
        else:
            lam_x = ca.vertcat(1 - p, p)
    else:
        if parameter not in names:
            raise ValueError(f"parameter {parameter!r} is not a field parameter of the "
                             f"plant; it has {names}")
        lam_x = ca.DM(np.asarray(lam, float))
        pf[names.index(parameter)] = scale * p
    Ws = [ca.DM(m.id.W) for m in ctrl.modules]
    Wk = ca.DM(ctrl.ik.W) if ctrl.ik is not None else ca.DM.zeros(0, 0)
    sdot, _ = ctrl.arm_rhs(x, ca.DM(home), Ws, lam_x, Wk, ca.vertcat(*pf),
                           ca.DM(np.r_[home, home]), ca.DM.zeros(2))  # x_d at rest
    return ca.Function("rest", [x, p], [sdot], ["x", "p"], ["xdot"])


def rest_start(ctrl, home=None):
    """The arm at rest at home: joint angles of the home position, zero velocity.

    Parameters
    ----------
    ctrl : Controller
        Supplies the arm.
    home : array-like, optional
        Home hand position [m] (the target centre).

    Examples
    --------
    >>> import numpy as np
    >>> from symmotor.analysis.restpoint import rest_start
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.model.arm import Arm
    >>> from symmotor.recipes import empty_module
    >>> ctrl = Controller([empty_module(2, 2, name=str(i)) for i in range(2)])
    >>> x0 = rest_start(ctrl)
    >>> x0[2:].tolist(), np.round(np.asarray(Arm().fk(x0[:2])).ravel(), 12).tolist()
    ([0.0, 0.0], [0.0, 0.35])
    """
    return np.r_[Arm(ctrl.arm_params).ik(_home(home)), 0.0, 0.0]


def _hand_error_mm(ctrl, X, home=None):
    home = _home(home)
    arm = Arm(ctrl.arm_params)
    return np.array([1e3 * np.linalg.norm(np.asarray(arm.fk(x[:2])).ravel() - home)
                     for x in X])


@dataclass(frozen=True, eq=False)
class RestPointMap:
    """A continued rest point (:func:`rest_point_map`).

    Parameters
    ----------
    branch : Branch
        The equilibria (parameter in the units of ``scale``).
    function : casadi.Function
        ``F(x, p)`` of :func:`rest_function`.
    scale : float
        Units of the branch's parameter.
    key : str
        Name of the parameter in the summaries (``"s"`` for the blend).
    hand_error_mm : ndarray
        Distance of the hand from home at each point [mm].
    """

    branch: object
    function: ca.Function
    scale: float
    key: str
    hand_error_mm: np.ndarray

    def hopf(self):
        """The Hopf points: the parameter, frequency and the stability on either side."""
        br, out = self.branch, []
        for sp in br.special:
            if sp.kind != "hopf":
                continue
            i = sp.index
            before = bool(br.stable[i - 1]) if i > 0 else None
            after = bool(br.stable[i + 1]) if i + 1 < len(br.p) else None
            out.append({self.key: float(self.scale * sp.p),
                        "frequency_hz": sp.data["frequency_hz"],
                        "frequency_rad_s": sp.data["frequency"],
                        "stable_below": before, "stable_above": after})
        return out

    def summary(self):
        """JSON-safe branch: parameter, stability, leading eigenvalue, special points."""
        br = self.branch
        lead = br.eigenvalues[:, 0]
        return {self.key: (self.scale * br.p).tolist(), "stable": br.stable.tolist(),
                "leading_eigenvalue": [[float(z.real), float(z.imag)] for z in lead],
                "stop": br.stop,
                "special": [{"kind": s.kind, self.key: float(self.scale * s.p), **s.data}
                            for s in br.special]}

    def changing_hopf(self):
        """The first Hopf point where the rest point changes stability, or None (a second
        pair crossing while another is unstable cannot be told apart by the growth of
        the oscillation)."""
        br = self.branch
        return next((sp for sp in br.special if sp.kind == "hopf"
                     and 0 < sp.index < len(br.p) - 1
                     and br.stable[sp.index - 1] != br.stable[sp.index + 1]), None)


def rest_point_map(ctrl, p_range=(0.0, 1.0), lam=None, parameter="b_c", scale=1.0,
                   field=None, home=None, blend=None, **options):
    """The rest point at home continued against the blend ``s`` (``lam=None``) or a field
    parameter with ``lam`` fixed (:func:`rest_function`), from the home posture at rest.

    Parameters
    ----------
    ctrl : Controller
        Supplies the equations and the weights.
    p_range : (float, float)
        Start and end of the continuation parameter (``s``, or the field parameter in
        units of ``scale``).
    lam, parameter, scale, field, home, blend
        As in :func:`rest_function`.
    **options
        Options of :func:`~symmotor.analysis.continuation.continue_equilibria`.

    Returns
    -------
    RestPointMap

    Examples
    --------
    The arm alone in a curl field: the rest point at home stays stable from 0 to
    20 N s/m (no Hopf point).

    >>> from symmotor.analysis.restpoint import rest_point_map
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.recipes import empty_module
    >>> ctrl = Controller([empty_module(2, 2, name=str(i)) for i in range(2)])
    >>> rp = rest_point_map(ctrl, (0.0, 2.0), lam=[1.0, 0.0], scale=10.0)
    >>> rp.hopf(), bool(rp.branch.stable.all()), rp.summary()["b_c"][-1]
    ([], True, 20.0)
    """
    F = rest_function(ctrl, lam=lam, field=field, home=home, parameter=parameter,
                      scale=scale, blend=blend)
    x0 = rest_start(ctrl, home)
    branch = continue_equilibria(F, x0, float(p_range[0]), float(p_range[1]), **options)
    key = "s" if lam is None else parameter
    return RestPointMap(branch, F, float(scale) if lam is not None else 1.0, key,
                        _hand_error_mm(ctrl, branch.x, home))


def kicked_growth_rate(F, x_eq, p, T, omega, kick=1e-4, dt=1e-3):
    """Rate [1/s] of the envelope of ``|x(t) - x_eq|`` after a kick, by integrating
    ``xdot = F(x, p)`` (CVODES), fitted over the last two thirds of ``[0, T]``.

    Parameters
    ----------
    F : casadi.Function
        ``(x, p) -> xdot`` (4 states).
    x_eq : array-like
        Equilibrium.
    p : float
        Parameter.
    T : float
        Duration [s].
    omega : float
        Angular frequency of the oscillation [rad/s] (the envelope's window is a period).
    kick : float
        Size of the kick ``kick (1, -1, 0, 0)`` [rad].
    dt : float
        Output interval [s].

    Returns
    -------
    tuple of float
        ``(rate, envelope at the fit's start, envelope at the end)``.

    Examples
    --------
    A damped oscillator ``z' = (-0.1 + i) z`` (and a second, faster decaying pair):

    >>> import casadi as ca
    >>> from symmotor.analysis.restpoint import kicked_growth_rate
    >>> x, p = ca.MX.sym("x", 4), ca.MX.sym("p")
    >>> F = ca.Function("F", [x, p], [ca.vertcat(p * x[0] - x[1], x[0] + p * x[1],
    ...                                           -x[2], -x[3])])
    >>> round(kicked_growth_rate(F, [0.0] * 4, -0.1, 20.0, 1.0)[0], 3)
    -0.1
    """
    x = ca.MX.sym("x", 4)
    times = np.arange(0.0, T + dt / 2, dt)
    integ = make_integrator("confirm", {"x": x, "ode": F(x, p)}, times, method="cvodes")
    x0 = np.asarray(x_eq, float) + kick * np.array([1.0, -1.0, 0.0, 0.0])
    traj = np.asarray(integ(x0=x0)["xf"]).T
    dev = np.linalg.norm(traj - x_eq, axis=1)
    period = 2 * np.pi / max(abs(omega), 1e-9)
    w = max(int(round(period / dt)), 1)
    starts = np.arange(0, len(dev) - w, w)
    env = np.array([dev[k:k + w].max() for k in starts])
    tc = times[1:][starts + w // 2]
    keep = tc >= T / 3
    slope = float(np.polyfit(tc[keep], np.log(env[keep]), 1)[0])
    return slope, float(env[keep][0]), float(env[-1])


def confirm_hopf(F, branch, hopf, T, scale=1.0):
    """Integrate the nonlinear system just below and just above a Hopf point (the
    neighbouring branch points) after a kick: confirmed when the oscillation decays on
    one side and grows on the other, as the stability of each side says.

    Parameters
    ----------
    F : casadi.Function
        ``(x, p) -> xdot`` of the branch.
    branch : Branch
        Equilibria of ``F``.
    hopf : SpecialPoint
        A Hopf point of ``branch``.
    T : float
        Duration of each run [s].
    scale : float
        Converts the parameter for the record.

    Returns
    -------
    dict
        ``at``, ``below`` and ``above`` (``at``, ``predicted_rate``, ``measured_rate``,
        ``amplitude_start``, ``amplitude_end``, ``stable``, ``oscillation``) and
        ``confirmed``.

    Examples
    --------
    The normal form ``z' = (mu + i) z`` (as a 4-state system, a second decaying pair):
    the kicked oscillation decays at rate ``mu`` below the Hopf point at 0 and grows
    above it.

    >>> import casadi as ca
    >>> from symmotor.analysis.continuation import continue_equilibria
    >>> from symmotor.analysis.restpoint import confirm_hopf
    >>> x, mu = ca.MX.sym("x", 4), ca.MX.sym("mu")
    >>> F = ca.Function("F", [x, mu], [ca.vertcat(mu * x[0] - x[1], x[0] + mu * x[1],
    ...                                           -x[2], -2 * x[3])])
    >>> br = continue_equilibria(F, [0.0] * 4, -0.15, 0.25, step=0.1, max_step=0.1)
    >>> c = confirm_hopf(F, br, br.special[0], T=30.0)
    >>> c["confirmed"], c["below"]["oscillation"], round(c["above"]["measured_rate"], 4)
    (True, 'decays', 0.05)
    """
    i = hopf.index
    out = {"at": float(scale * hopf.p)}
    for side, j in (("below", max(i - 1, 0)), ("above", min(i + 1, len(branch.p) - 1))):
        p, x_eq = float(branch.p[j]), branch.x[j]
        lam = branch.eigenvalues[j]
        crit = lam[np.argmin(np.abs(np.abs(lam.imag) - hopf.data["frequency"]))]
        rate, a0, a1 = kicked_growth_rate(F, x_eq, p, T, crit.imag)
        out[side] = {"at": float(scale * p), "predicted_rate": float(crit.real),
                     "measured_rate": rate,
                     "amplitude_start": a0, "amplitude_end": a1,
                     "stable": bool(branch.stable[j]),
                     "oscillation": "decays" if rate < 0 else "grows"}
    out["confirmed"] = bool((out["below"]["measured_rate"] < 0)
                            != (out["above"]["measured_rate"] < 0)
                            and all((out[k]["measured_rate"] < 0) == out[k]["stable"]
                                    for k in ("below", "above")))
    return out


def rest_point_maps(ctrl, parameter="b_c", p_max=60.0, scale=10.0, confirm_t=12.0,
                    field=None, home=None, label=None, **options):
    """The rest point at home against the blend of two modules and against a field
    parameter with each module alone, its Hopf points, and the first one where the rest
    point changes stability confirmed by kicked nonlinear runs (:func:`confirm_hopf`; in
    the blend if there is one, else in the field parameter).

    Parameters
    ----------
    ctrl : Controller
        Two modules (the blend ``lambda = (1 - s, s)``, s from 0 to 1).
    parameter : str
        The field parameter, continued from 0 to ``p_max`` with each module alone.
    p_max : float
        Its largest value.
    scale : float
        Its units in continuation.
    confirm_t : float
        Duration of each confirming run [s].
    field : dict, optional
        The other field parameters.
    home : array-like, optional
        Home hand position [m].
    label : str, optional
        The parameter's name in the confirmation's record (``parameter`` by default).
    **options
        Options of :func:`~symmotor.analysis.continuation.continue_equilibria`.

    Returns
    -------
    summary : dict
        ``hopf``, ``branch_s`` and ``hand_error_mm`` of the blend; ``<parameter>``:
        per module (``module1``, ...) ``lambda``, ``hopf``, ``stable_at_0``,
        ``stable_at_<p_max>`` and ``branch``; with a stability-changing Hopf point
        ``confirmation`` (:func:`confirm_hopf` and ``parameter``), and, in the blend,
        ``arm_block_at_hopf`` (:func:`symmotor.analysis.restspectrum.arm_block_spectrum`).
    in_s : RestPointMap
        The blend.
    alone : dict
        ``{i: RestPointMap}`` of module ``i`` (1-based) alone.

    Examples
    --------
    >>> from symmotor.analysis.restpoint import rest_point_maps
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.recipes import empty_module
    >>> ctrl = Controller([empty_module(2, 2, name=str(i)) for i in range(2)])
    >>> summary, in_s, alone = rest_point_maps(ctrl, p_max=20.0, max_step=0.5)
    >>> summary["hopf"], sorted(summary["b_c"]), "confirmation" in summary
    ([], ['module1', 'module2'], False)
    """
    from symmotor.analysis.restspectrum import arm_block_spectrum

    in_s = rest_point_map(ctrl, (0.0, 1.0), field=field, home=home, **options)
    res = {"hopf": in_s.hopf(), "branch_s": in_s.summary(),
           "hand_error_mm": in_s.hand_error_mm.tolist()}
    modules, alone = {}, {}
    for i in range(ctrl.n):
        lam = [1.0 if j == i else 0.0 for j in range(ctrl.n)]
        rp = rest_point_map(ctrl, (0.0, p_max / scale), lam=lam, parameter=parameter,
                            scale=scale, field=field, home=home, **options)
        alone[i + 1] = rp
        modules[f"module{i + 1}"] = {
            "lambda": lam, "hopf": rp.hopf(), "stable_at_0": bool(rp.branch.stable[0]),
            f"stable_at_{p_max:g}": bool(rp.branch.stable[-1]), "branch": rp.summary()}
    res[parameter] = modules
    source = ("s", in_s)
    if in_s.changing_hopf() is None:
        source = next(((f"{label or parameter}, module {i} alone", rp)
                       for i, rp in alone.items() if rp.changing_hopf() is not None), source)
    name, rp = source
    hopf = rp.changing_hopf()
    if hopf is not None:
        conf = confirm_hopf(rp.function, rp.branch, hopf, confirm_t, rp.scale)
        conf["parameter"] = name
        res["confirmation"] = conf
        if name == "s":  # the arm block of the coupled system at the located point
            s = float(hopf.p)
            res["arm_block_at_hopf"] = arm_block_spectrum(ctrl, [1 - s, s], field=field,
                                                          home=home)
    return res, in_s, alone
