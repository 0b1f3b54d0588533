"""The responsibilities alone: the lambda map over a cycle of reaches with the weights
frozen, its periodic regimes and their multipliers (chapter 8 "while the arm is active").

With the weights frozen and sigma^2 held, the responsibilities at the start of a cycle of
reaches map to those at its end, ``lam -> P(lam)`` (:func:`lambda_cycle_map`, by running
the controller's reaches). A fixed point of ``P`` is a periodic regime of the gating
(:func:`lambda_fixed_point`). For ``N`` modules lambda lies on the simplex and is written
in the ``N - 1`` additive log-ratio coordinates ``log(lambda_i / lambda_N)``
(:func:`alr`; for two modules the log-odds), which are smooth up to the simplex's edges.
The multipliers of a regime are the eigenvalues of the ``(N - 1) x (N - 1)`` Jacobian of
``P`` in these coordinates: all inside the unit circle means the regime attracts. They are
computed by forward-mode AD through the controller's step (:class:`GatingTangent`,
:func:`lambda_cycle_multiplier`) and cross-checked by a step study of central differences
(:func:`step_study`) and the iteration's contraction. With learning on (``learn=True``)
the responsible module also learns within each reach, and the regime can differ (a module
whose forward model tracks the acceleration while it learns keeps a context that its
frozen model loses).

Usage
-----
::

    from symmotor.analysis import lambdamap
    fp = lambdamap.lambda_fixed_point(ctrl, field={"b_c": 40.0}, cue=1.0)
    fp["lambda"], fp["multiplier"], fp["reliable"], fp["differences"], fp["contraction"]
"""
from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.special import softmax

from symmotor.control.controller import Controller
from symmotor.control.protocol import reach_pairs
from symmotor.model.arm import Arm
from symmotor.model.params import TargetParams, check_finite

__all__ = ["alr", "alr_inverse", "alr_tangent", "GatingTangent", "lambda_cycle_map",
           "lambda_cycle_multiplier", "step_study", "lambda_fixed_point"]


# --------------------------------------------------------------------------- coordinates

def alr(lam):
    """Additive log-ratio coordinates of responsibilities on the simplex,
    ``log(lambda_i / lambda_N)`` for ``i < N`` (the log-odds for two modules).

    Parameters
    ----------
    lam : array-like
        ``N >= 2`` responsibilities (entries below 1e-300 are taken as 1e-300).

    Returns
    -------
    ndarray
        ``N - 1`` coordinates.

    Examples
    --------
    >>> from symmotor.analysis.lambdamap import alr, alr_inverse
    >>> alr([0.5, 0.25, 0.25]).tolist()
    [0.6931471805599453, 0.0]
    >>> alr_inverse(alr([0.5, 0.25, 0.25])).round(12).tolist()
    [0.5, 0.25, 0.25]
    """
    lam = np.clip(np.asarray(lam, float), 1e-300, None)
    if lam.ndim != 1 or lam.size < 2:
        raise ValueError(f"lam must hold 2 or more responsibilities, got {lam.tolist()}")
    return np.log(lam[:-1]) - np.log(lam[-1])


def alr_inverse(y):
    """Responsibilities of additive log-ratio coordinates (:func:`alr`): the logistic
    function ``(p, 1 - p)`` for one coordinate, else the soft-max of ``[y, 0]``
    (:func:`scipy.special.softmax`).

    Parameters
    ----------
    y : array-like
        ``N - 1 >= 1`` coordinates.

    Returns
    -------
    ndarray
        ``N`` responsibilities (sum 1).

    Examples
    --------
    >>> from symmotor.analysis.lambdamap import alr_inverse
    >>> alr_inverse([0.0]).tolist(), alr_inverse([0.0, 0.0]).round(12).tolist()
    ([0.5, 0.5], [0.333333333333, 0.333333333333, 0.333333333333])
    """
    y = np.atleast_1d(np.asarray(y, float))
    if y.ndim != 1 or y.size < 1:
        raise ValueError(f"y must hold 1 or more coordinates, got shape {y.shape}")
    if y.size == 1:
        p = 1.0 / (1.0 + np.exp(-y[0]))
        return np.array([p, 1.0 - p])
    return softmax(np.r_[y, 0.0])


def alr_tangent(lam):
    """``d lambda / d y`` of :func:`alr_inverse` at ``lam``: ``lambda_j (delta_ji -
    lambda_i)``, ``N x (N - 1)``.

    Parameters
    ----------
    lam : array-like
        Responsibilities on the simplex.

    Returns
    -------
    ndarray

    Examples
    --------
    The columns are the derivatives of :func:`alr_inverse` (central differences agree):

    >>> import numpy as np
    >>> from symmotor.analysis.lambdamap import alr, alr_inverse, alr_tangent
    >>> lam = np.array([0.5, 0.3, 0.2])
    >>> y, h = alr(lam), 1e-6
    >>> fd = np.column_stack([(alr_inverse(y + h * e) - alr_inverse(y - h * e)) / (2 * h)
    ...                       for e in np.eye(2)])
    >>> bool(np.allclose(alr_tangent(lam), fd, atol=1e-9))
    True
    """
    lam = np.asarray(lam, float)
    n = lam.size
    return np.column_stack([lam * ((np.arange(n) == i) - lam[i]) for i in range(n - 1)])


def _alr_rows(lam, Dlam):
    """``d y / d .`` of tangents ``Dlam`` of lambda at ``lam`` (rows ``N - 1``)."""
    n = lam.size
    return np.vstack([Dlam[i] / lam[i] - Dlam[n - 1] / lam[n - 1] for i in range(n - 1)])


# --------------------------------------------------------------------------- the map

class GatingTangent:
    """Forward-mode AD of the gating state through the controller's own 5 ms step with
    the weights frozen: the exact derivative of the reaches behind
    :func:`lambda_cycle_map`.

    The controller's :meth:`~symmotor.control.controller.Controller.step_function`
    (the equations the compiled kernel runs) is differentiated once by
    ``casadi.jtimes`` along ``k`` directions in ``x = [s, lambda, sigma^2, z]`` and in
    the hyper-parameters (field values, cue); a reach is its steps in turn, the values
    and their tangents carried together. With learning frozen the weights, and so the
    boundary layers of the learning rules, take no part: the map is as smooth as the
    arm, the networks and the gating, and the derivative has no step to choose.

    Parameters
    ----------
    ctrl : Controller
        Supplies the step and the frozen weights (read at each call).
    k : int
        Number of tangent directions.

    Examples
    --------
    Two identical modules, variances frozen: over one reach of ``n_steps`` steps the
    soft-max Euler step (5.5) maps a change of ``lambda_1 - lambda_2`` to
    ``(1 - dt / tau_lambda) ** n_steps`` times itself.

    >>> import numpy as np
    >>> from symmotor.analysis.lambdamap import GatingTangent
    >>> from symmotor.control.gating import Softmax
    >>> from symmotor.model.params import MoveParams
    >>> from symmotor.recipes import random_pair
    >>> ctrl = random_pair(Softmax(tau_sigma=1e300), sig2=[1.0, 1.0], id_scale=0.0,
    ...                    same=True,   # two modules, one set of weights
    ...                    move=MoveParams(duration=0.1, sim_time=0.1))
    >>> tan = GatingTangent(ctrl, k=1)
    >>> hyper = ctrl.hyper(learn=False, gate=True)
    >>> lam, sig2, z, Dlam, Dsig2, Dz = tan.reach(
    ...     [0.0, 0.35], [0.0, 0.45], [0.6, 0.4], [1.0, 1.0], [], [[1.0], [-1.0]],
    ...     [[0.0], [0.0]], np.zeros((0, 1)), hyper)
    >>> r = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** ctrl.move.n_steps
    >>> bool(np.allclose(Dlam.ravel(), [r, -r], rtol=0, atol=1e-14))
    True
    """

    def __init__(self, ctrl: Controller, k=1):
        step = ctrl.step_function()
        n = self.n = ctrl.n
        ins = [ca.MX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
        out = step(*ins)
        il = 1 + 2 * n  # lam, sig2, z follow s and the weights
        x = [ins[0], ins[il], ins[il + 1], ins[il + 2]]
        hyper = ins[-1]
        self.sizes = [v.numel() for v in x]
        self.k = int(k)
        self.n_hyper = hyper.numel()
        y = ca.vertcat(out[0], out[il], out[il + 1], out[il + 2])
        Dx = ca.MX.sym("Dx", sum(self.sizes), self.k)
        Dh = ca.MX.sym("Dh", self.n_hyper, self.k)
        dy = ca.jtimes(y, ca.vertcat(*x, hyper), ca.vertcat(Dx, Dh))
        t, target, Wk = ins[il + 3], ins[il + 4], ins[il + 5]
        self._f = ca.Function("gating_tangent_step",
                              [*x, t, target, *ins[1:il], Wk, hyper, Dx, Dh], [y, dy])
        self.ctrl = ctrl
        self._arm = Arm(ctrl.arm_params)

    def reach(self, start, goal, lam, sig2, z, Dlam, Dsig2, Dz, hyper, Dh=None):
        """One reach from rest at ``start`` (learning frozen): the gating state at its end
        and its tangents.

        Parameters
        ----------
        start, goal : array-like
            Hand start and goal [m].
        lam, sig2, z : array-like
            Gating state at the start.
        Dlam, Dsig2, Dz : array-like
            Its tangents, ``(n, k)``, ``(n, k)``, ``(n_z, k)``.
        hyper : array-like
            :meth:`~symmotor.control.controller.Controller.hyper` of the reach (learning
            off).
        Dh : array-like, optional
            Tangent of ``hyper``, ``(n_hyper, k)`` (zero by default).

        Returns
        -------
        tuple
            ``(lam, sig2, z, Dlam, Dsig2, Dz)`` at the end of the reach.
        """
        c, (ns, nl, nsig, nz) = self.ctrl, self.sizes
        W = [m.id.W for m in c.modules] + [m.fd.W for m in c.modules]
        Wk = c.ik.W if c.ik is not None else np.zeros((0, 0))
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        s = np.r_[self._arm.ik(start), 0.0, 0.0]
        target = np.r_[start, goal]
        st_ = [s, np.asarray(lam, float), np.asarray(sig2, float), np.asarray(z, float)]
        D = np.vstack([np.zeros((ns, self.k)), np.reshape(Dlam, (nl, self.k)),
                       np.reshape(Dsig2, (nsig, self.k)), np.reshape(Dz, (nz, self.k))])
        Dh = np.zeros((self.n_hyper, self.k)) if Dh is None else np.reshape(
            Dh, (self.n_hyper, self.k))
        dt = c.move.dt
        cuts = np.cumsum([0, ns, nl, nsig, nz])
        fixed = [ca.DM(target), *[ca.DM(w) for w in W], ca.DM(Wk), ca.DM(hyper)]
        Dh = ca.DM(Dh)
        for j in range(c.move.n_steps):  # the constant inputs converted once per reach
            y, D = self._f(*st_, j * dt, *fixed, D, Dh)
            y, D = np.asarray(y, float).ravel(), np.asarray(D, float).reshape(-1, self.k)
            st_ = [y[cuts[i]:cuts[i + 1]] for i in range(4)]
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(D))):
            raise FloatingPointError(f"gating tangent not finite in the reach to "
                                     f"{goal.tolist()}")
        return (st_[1], st_[2], st_[3], D[cuts[1]:cuts[2]], D[cuts[2]:cuts[3]],
                D[cuts[3]:cuts[4]])


def lambda_cycle_map(ctrl, lam, field=None, cue=0.0, targets=None, learn=False):
    """Responsibilities after one cycle of reaches (the 8 centre-out targets by default)
    started from ``lam``, sigma^2 held at the controller's values.

    Parameters
    ----------
    ctrl : Controller
        Left unchanged (weights, lambda, sigma^2 and z restored).
    lam : array-like
        Responsibilities at the start of the cycle.
    field : dict, optional
        Field parameter values of the context.
    cue : float
        Context cue.
    targets : TargetParams or array-like, optional
        The cycle's reaches, as in :class:`~symmotor.control.protocol.Block`.
    learn : bool
        Weight learning during the cycle (the weights start every cycle at the
        controller's, so that the map is one of lambda alone). ``False`` (default): the
        frozen models, the map of :func:`lambda_cycle_multiplier`. ``True``: the regime of
        training, in which the responsible module also learns within each reach (and,
        with the plain controller's boundary layers, the map is only piecewise smooth).

    Returns
    -------
    ndarray
        Responsibilities after the last reach.
    """
    starts, goals = reach_pairs(TargetParams() if targets is None else targets)
    saved = ctrl.state
    try:
        ctrl.lam = np.asarray(lam, float).copy()
        for a, g in zip(starts, goals):
            ctrl.run_move(a, g, field=field, learn=bool(learn), gate=True, cue=cue)
            ctrl.sig2 = saved.sig2.copy()
        return ctrl.lam.copy()
    finally:
        ctrl.state = saved


def _logit(lam):
    """The log-odds of two responsibilities, :func:`alr` as a float."""
    return float(alr(lam)[0])


def _from_logit(ell):
    return alr_inverse([ell])


def _check_simplex(lam):
    lam = check_finite("lam", lam).astype(float)
    if lam.ndim != 1 or lam.size < 2 or np.any(lam < 0) or abs(lam.sum() - 1) > 1e-9:
        raise ValueError(f"lam must lie on the simplex (>= 0, sum 1), got {lam.tolist()}")
    return lam


def _leading(mu):
    """The multiplier of largest modulus (a float if real)."""
    m = complex(mu[int(np.argmax(np.abs(mu)))])
    return m.real if m.imag == 0 else m


def lambda_cycle_multiplier(ctrl, lam, field=None, cue=0.0, targets=None, tangent=None):
    """The Jacobian of the lambda cycle map (learning frozen, sigma^2 held) in additive
    log-ratio coordinates (:func:`alr`) by forward-mode AD through the controller's step
    (:class:`GatingTangent`), and its multipliers.

    Parameters
    ----------
    ctrl : Controller
        ``N >= 2`` modules; left unchanged.
    lam : array-like
        Responsibilities at the start of the cycle (on the simplex).
    field : dict, optional
        Field parameter values of the context.
    cue : float
        Context cue.
    targets : TargetParams or array-like, optional
        The cycle's reaches (:func:`lambda_cycle_map`).
    tangent : GatingTangent, optional
        A tangent of ``ctrl`` with ``N - 1`` directions, to reuse.

    Returns
    -------
    dict
        ``multiplier`` (two modules: ``d logit P / d logit lam`` in the log-odds
        ``log(lam_1 / lam_2)``; more: the eigenvalue of largest modulus, a float if
        real) and ``lambda_after`` (``P(lam)``, from the same steps); for more than two
        modules also ``multipliers`` (all ``N - 1`` eigenvalues by decreasing modulus,
        ``[re, im]``) and ``jacobian``.

    Examples
    --------
    Two identical modules (same weights) give the same command for every lambda on the
    simplex and the same errors; with the variances frozen the soft-max target is 1/2,
    so (5.5)'s Euler step shrinks ``lambda_1 - 1/2`` by ``1 - dt / tau_lambda`` every
    step: at ``lambda = (1/2, 1/2)`` the multiplier is that factor to the power of the
    cycle's steps.

    >>> import numpy as np
    >>> from symmotor.analysis import lambdamap
    >>> from symmotor.control.gating import Softmax
    >>> from symmotor.model.params import MoveParams
    >>> from symmotor.recipes import random_pair
    >>> ctrl = random_pair(Softmax(tau_sigma=1e300), sig2=[1.0, 1.0],
    ...                    same=True,   # two modules, one set of weights
    ...                    move=MoveParams(duration=0.15, sim_time=0.15))
    >>> goals = [[0.0, 0.45], [0.1, 0.35]]
    >>> m = lambdamap.lambda_cycle_multiplier(ctrl, [0.5, 0.5], targets=goals)
    >>> known = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** (2 * ctrl.move.n_steps)
    >>> abs(m["multiplier"] - known) < 1e-12
    True
    """
    n = ctrl.n
    lam = _check_simplex(lam)
    if lam.size != n:
        raise ValueError(f"lam has {lam.size} entries, the controller {n} modules")
    tan = GatingTangent(ctrl, n - 1) if tangent is None else tangent
    if tan.k != n - 1:
        raise ValueError(f"tangent has {tan.k} directions, {n - 1} needed for {n} modules")
    starts, goals = reach_pairs(TargetParams() if targets is None else targets)
    hyper = ctrl.hyper(field, learn=False, gate=True, cue=cue)
    z = np.asarray(ctrl.z, float)
    Dlam, Dz = alr_tangent(lam), np.zeros((z.size, n - 1))
    for a, g in zip(starts, goals):
        lam, _, z, Dlam, _, Dz = tan.reach(a, g, lam, ctrl.sig2, z, Dlam,
                                           np.zeros((n, n - 1)), Dz, hyper)
    J = _alr_rows(lam, Dlam)
    if n == 2:
        return {"multiplier": float(J[0, 0]), "lambda_after": lam.tolist()}
    mu = np.linalg.eigvals(J)
    mu = mu[np.argsort(-np.abs(mu), kind="stable")]
    return {"multiplier": _leading(mu), "lambda_after": lam.tolist(),
            "multipliers": [[float(v.real), float(v.imag)] for v in mu],
            "jacobian": J.tolist()}


def step_study(fun, x, steps=(1e-2, 1e-3, 1e-4), rtol=0.1):
    """Central-difference derivative of a map at several steps, with an error estimate
    and a smoothness verdict.

    ``d(h) = (f(x + h) - f(x - h)) / (2 h)`` at each step (for a vector ``x``, the
    Jacobian, column ``j`` from steps ``h e_j``). For a smooth map the error of ``d(h)``
    falls like ``h^2`` until rounding takes over, so neighbouring steps agree; the
    estimate is the step whose value changes least (largest entry) to its neighbour, its
    error estimate that change. A map that is not smooth at ``x`` (a kink, a switch,
    noise above the differences) gives values that disagree at every step.

    Parameters
    ----------
    fun : callable
        ``fun(x) -> float`` (scalar ``x``) or ``-> array`` (vector ``x``).
    x : float or array-like
        Point.
    steps : sequence of float
        Difference steps (at least 2, > 0), largest first.
    rtol : float
        Relative agreement (``|d(h_i) - d(h_j)| <= rtol max(|d|, 1e-2)``, largest
        entries) of every pair of steps for ``smooth``; 0.1 is the 10 % of the steps from
        1e-2 to 1e-4.

    Returns
    -------
    dict
        ``steps``, ``values`` (``d(h)``: floats, or nested lists for a vector ``x``),
        ``estimate`` (a float or an array), ``error`` (its estimate), ``spread``
        (largest difference between any two values) and ``smooth``.

    Examples
    --------
    >>> import numpy as np
    >>> from symmotor.analysis.lambdamap import step_study
    >>> r = step_study(np.sin, 0.3)
    >>> bool(abs(r["estimate"] - np.cos(0.3)) < 1e-8), r["smooth"]
    (True, True)
    >>> step_study(lambda x: abs(x - 1e-3), 0.0)["smooth"]   # a kink inside the steps
    False
    >>> r = step_study(lambda v: np.array([v[0] * v[1], v[1] ** 2]), [2.0, 3.0])
    >>> np.round(r["estimate"], 8).tolist(), r["smooth"]
    ([[3.0, 2.0], [0.0, 6.0]], True)
    """
    steps = [float(h) for h in steps]
    if len(steps) < 2 or not all(np.isfinite(h) and h > 0 for h in steps):
        raise ValueError(f"steps must be two or more finite numbers > 0, got {steps}")
    if np.ndim(x) == 0:
        x = float(x)
        vals = [float((fun(x + h) - fun(x - h)) / (2 * h)) for h in steps]
    else:
        x = check_finite("x", x).astype(float).ravel()
        eye = np.eye(x.size)
        vals = [np.column_stack([(np.asarray(fun(x + h * e), float).ravel()
                                  - np.asarray(fun(x - h * e), float).ravel()) / (2 * h)
                                 for e in eye]) for h in steps]
    gap = lambda a, b: float(np.max(np.abs(np.asarray(a) - np.asarray(b))))  # noqa: E731
    diffs = [gap(vals[i + 1], vals[i]) for i in range(len(vals) - 1)]
    i = int(np.argmin(diffs))
    spread = (float(max(vals) - min(vals)) if isinstance(x, float) else
              max(gap(a, b) for a in vals for b in vals))
    scale = max(max(float(np.max(np.abs(v))) for v in vals), 1e-2)
    finite = all(bool(np.all(np.isfinite(v))) for v in vals)
    return {"steps": steps, "values": vals if isinstance(x, float) else
            [v.tolist() for v in vals], "estimate": vals[i + 1], "error": diffs[i],
            "spread": spread, "smooth": bool(finite and spread <= rtol * scale)}


def _contraction(hist, floor=1e-9):
    """Ratio of successive corrections of an iteration, from its last two corrections
    above ``floor`` (in the iterated coordinates: for vectors, the component of the later
    correction along the earlier one); None with fewer than two."""
    h = np.asarray(hist, float)
    d = np.diff(h, axis=0)
    size = np.abs(d) if d.ndim == 1 else np.linalg.norm(d, axis=1)
    ok = [k for k in range(len(d)) if size[k] > floor]
    pairs = [(ok[j], ok[j + 1]) for j in range(len(ok) - 1) if ok[j + 1] == ok[j] + 1]
    if not pairs:
        return None
    a, b = pairs[-1]
    if d.ndim == 1:
        return float(d[b] / d[a])
    return float(d[b] @ d[a] / (d[a] @ d[a]))


def lambda_fixed_point(ctrl, field=None, cue=0.0, lam0=None, max_cycles=30, tol=1e-6,
                       eps=1e-3, targets=None, learn=False):
    """Fixed point of the lambda cycle map by iteration, and its multipliers.

    The Jacobian of the frozen-learning map (default) in the additive log-ratio
    coordinates (:func:`alr`) is computed by forward-mode AD through the controller's
    step (:func:`lambda_cycle_multiplier`), and cross-checked by a step study of central
    differences at ``10 eps, eps, eps / 10`` (:func:`step_study`) and by the iteration's
    own contraction, the ratio of its last two corrections. With ``learn=True`` (the
    regime of training: the modules learn within each cycle, from the same weights every
    cycle; the plain controller, whose boundary layers make the map only piecewise
    smooth) the Jacobian is the step study's estimate. The result is ``reliable`` when
    the iteration converged, the multipliers are exact (AD) or the step study finds the
    map smooth with an error below 10 %, and the contraction (where there is one) agrees
    with the leading multiplier.

    Parameters
    ----------
    ctrl : Controller
        ``N >= 2`` modules; left unchanged.
    field : dict, optional
        Field parameter values of the context.
    cue : float
        Context cue.
    lam0 : array-like, optional
        Start (the controller's lambda by default).
    max_cycles : int
        Iteration limit.
    tol : float
        Convergence tolerance on the coordinates (or on lambda).
    eps : float
        Middle central-difference step (coordinates) of the step study.
    targets : TargetParams or array-like, optional
        The cycle's reaches (:func:`lambda_cycle_map`).
    learn : bool
        Learning on during the cycles (:func:`lambda_cycle_map`).

    Returns
    -------
    dict
        ``lambda`` (fixed point), ``multiplier`` (two modules: d logit P / d logit lam;
        more: the eigenvalue of largest modulus, a float if real), ``cycles``,
        ``converged``, ``history`` (lambda_1 per cycle), and ``multiplier_method``
        (``"ad"`` or ``"differences"``), ``multiplier_error`` (an error bound: the
        largest distance of the AD Jacobian to the step study's estimate plus that
        estimate's error, or the step study's error), ``differences`` (the step study),
        ``contraction`` (None if the iteration gave fewer than two corrections above
        1e-9), ``contraction_agrees`` (``|contraction - multiplier| <= 0.1 |multiplier|
        + 0.02``, None without a contraction), ``reliable``, ``learn``; for more than two
        modules also ``multipliers`` (``[re, im]`` by decreasing modulus) and
        ``jacobian``.

    Examples
    --------
    Three identical modules, variances frozen: the soft-max target is the simplex's
    centre, every 5 ms Euler step of (5.5) shrinks ``lambda - 1/3`` by ``r = 1 - dt /
    tau_lambda``, so at the centre both multipliers are ``r`` to the power of the
    cycle's steps.

    >>> import numpy as np
    >>> from symmotor.analysis.lambdamap import lambda_fixed_point
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.control.gating import Softmax
    >>> from symmotor.model.params import MoveParams
    >>> from symmotor.recipes import random_modules
    >>> mods = random_modules(3, id_scale=0.0, same=True)
    >>> ctrl = Controller(mods, lam=[0.5, 0.3, 0.2], sig2=[1.0, 1.0, 1.0],
    ...                   strategy=Softmax(tau_sigma=1e300),
    ...                   move=MoveParams(duration=0.15, sim_time=0.15))
    >>> fp = lambda_fixed_point(ctrl, targets=[[0.0, 0.45], [0.1, 0.35]], tol=1e-12,
    ...                         max_cycles=200)
    >>> r = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** (2 * ctrl.move.n_steps)
    >>> bool(np.allclose(fp["lambda"], 1 / 3, atol=1e-9)), fp["reliable"]
    (True, True)
    >>> bool(np.allclose(np.array(fp["multipliers"])[:, 0], r, atol=1e-9))
    True
    """
    n = ctrl.n
    if n < 2:
        raise ValueError(f"the lambda cycle map needs 2 or more modules, got {n}")
    lam = ctrl.lam.copy() if lam0 is None else np.asarray(lam0, float)
    hist, converged = [float(lam[0])], False
    coords = [alr(lam)]
    for k in range(max_cycles):
        new = lambda_cycle_map(ctrl, lam, field, cue, targets, learn)
        hist.append(float(new[0]))
        coords.append(alr(new))
        done = (np.max(np.abs(alr(new) - alr(lam))) < tol
                or np.max(np.abs(new[:-1] - lam[:-1])) < tol)
        lam = new
        if done:
            converged = True
            break
    y = np.clip(alr(lam), -30, 30)  # stay where differences are meaningful
    if n == 2:
        ell = float(y[0])
        fd = step_study(lambda e: _logit(lambda_cycle_map(ctrl, _from_logit(e), field, cue,
                                                          targets, learn)),
                        ell, steps=(10 * eps, eps, eps / 10))
        est = np.array([[fd["estimate"]]])
        contraction = _contraction([float(c[0]) for c in coords])
    else:
        fd = step_study(lambda e: alr(lambda_cycle_map(ctrl, alr_inverse(e), field, cue,
                                                       targets, learn)),
                        y, steps=(10 * eps, eps, eps / 10))
        est = fd["estimate"]
        fd = {**fd, "estimate": est.tolist()}
        contraction = _contraction(coords)
    if learn:
        method, J = "differences", est
        error = fd["error"]
    else:
        method = "ad"
        out = lambda_cycle_multiplier(ctrl, alr_inverse(y), field, cue, targets)
        J = np.array([[out["multiplier"]]]) if n == 2 else np.array(out["jacobian"])
        error = float(np.max(np.abs(J - est))) + fd["error"]
    mu = np.linalg.eigvals(J)
    mu = mu[np.argsort(-np.abs(mu), kind="stable")]
    mult = float(J[0, 0]) if n == 2 else _leading(mu)
    exact_ok = not learn or (fd["smooth"] and error <= 0.1 * max(abs(mult), 1e-2))
    agrees = None if contraction is None else bool(
        abs(contraction - mult) <= 0.1 * abs(mult) + 0.02)
    res = {"lambda": lam.tolist(), "multiplier": mult, "cycles": k + 1,
           "converged": converged, "history": hist, "multiplier_method": method,
           "multiplier_error": float(error), "differences": fd,
           "contraction": contraction, "contraction_agrees": agrees,
           "reliable": bool(converged and exact_ok and agrees is not False),
           "learn": bool(learn)}
    if n > 2:
        res["multipliers"] = [[float(v.real), float(v.imag)] for v in mu]
        res["jacobian"] = J.tolist()
    return res
