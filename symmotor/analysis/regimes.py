"""Periodic regimes of the gating against a field parameter: which module is responsible
in each context, where regimes fold, hysteresis and stability (chapter 8 "while the arm is
active"; beyond the thesis).

With the weights frozen, the gating state over one cycle of reaches (the controller's
compiled 5 ms steps, (5.4)-(5.6) or the strategy's own update,
:meth:`symmotor.analysis.cyclemap.CycleMap.gating`) is a map of the state and of a field
parameter. Its fixed points are the periodic regimes of the gating; their multipliers say
whether they attract. :class:`GatingCycle` writes the map in coordinates that are smooth
up to the simplex's edges, ``y = [log(lambda_i / lambda_N) (i < N), log sigma_i^2, z]``;
:func:`gating_regimes` continues its fixed points over a range of the parameter
(:func:`symmotor.analysis.continuation.continue_fixed_points`) from every module made
responsible at each end, and summarises them: the responsible module along a quasi-static
ramp up and down, folds, hysteresis, the slowest relaxation, direct runs from the fixed
points beyond and between the folds, the difference Jacobian against forward-mode AD, and
optionally a direct simulation of a slow ramp.

Usage
-----
::

    from symmotor.analysis import regimes
    reg = regimes.gating_regimes(ctrl, "b_c", (0.0, 60.0), scale=10.0)
    reg.summary["folds_b_c"], reg.summary["hysteresis"], reg.summary["responsible_module"]
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.special import softmax

from symmotor.analysis.continuation import continue_fixed_points, numeric_function
from symmotor.analysis.cyclemap import CycleMap
from symmotor.analysis.fixedpoint import newton_fixed_point
from symmotor.analysis.lambdamap import GatingTangent, _alr_rows, alr_tangent
from symmotor.util.parallel import thread_map

__all__ = ["GatingCycle", "GatingRegimes", "gating_regimes", "responsibility_regimes",
           "field_ramp", "JACOBIAN_TOL"]

#: Largest difference between the multipliers of the difference Jacobian and of the AD
#: one accepted at a checked branch point (the differences' relative error is ~1e-7).
JACOBIAN_TOL = 1e-4


def _z_feeds_back(strategy, n, dt):
    """Whether the strategy's own state ``z`` enters the 5 ms update of lambda or sigma^2
    (with learning frozen ``z`` acts nowhere else)."""
    nz = strategy.n_state(n)
    if nz == 0:
        return False
    lam, sig2, sq, z, cue = (ca.SX.sym(k, m) for k, m in
                             (("lam", n), ("sig2", n), ("sq", n), ("z", nz), ("cue", 1)))
    lam2, sig2_2, _ = strategy.step(lam, sig2, sq, z, cue, dt)
    return bool(ca.depends_on(ca.vertcat(lam2, sig2_2), z))


class GatingCycle:
    """The gating state over one cycle of reaches with the weights frozen, as a map of
    ``(y, p)`` in which the field parameter ``parameter`` is ``scale p``.

    Each reach starts from rest at ``start`` and runs the controller's compiled 5 ms
    steps with learning off and gating on
    (:meth:`~symmotor.analysis.cyclemap.CycleMap.gating`). Coordinates: ``y =
    [log(lambda_i / lambda_N) (i < N), log sigma_i^2, z]``, smooth up to the simplex's
    edges; ``z`` is
    included only if it feeds back on lambda or sigma^2 (the consolidating usage integral
    only gates learning, which is frozen here, and grows without bound: it has no fixed
    point and is carried as a passive record).

    Parameters
    ----------
    ctrl : Controller
        Trained modules (left unchanged) and strategy.
    parameter : str
        The field parameter of the map (a name in ``ctrl.plant.field.names``).
    scale : float
        Units of ``p``: the parameter is ``scale p`` (to make steps in state and
        parameter commensurate in continuation).
    field : dict, optional
        Values of the other field parameters.
    cue : float
        Context cue of the reaches (cued strategies only).
    goals, start : array-like, optional
        The cycle's goals and the start of every reach (:class:`~symmotor.analysis.
        cyclemap.CycleMap`; the 8 centre-out targets from the centre by default).

    Examples
    --------
    Two identical modules, variances frozen: the soft-max target is 1/2, so a cycle of
    ``K`` steps maps the log-odds ``l`` of lambda to those of ``1/2 + r^K (lambda_1 -
    1/2)`` with ``r = 1 - dt / tau_lambda``, whatever the field.

    >>> import numpy as np
    >>> from symmotor.analysis.regimes import GatingCycle
    >>> from symmotor.control.gating import Softmax
    >>> from symmotor.model.params import MoveParams
    >>> from symmotor.recipes import random_pair
    >>> ctrl = random_pair(Softmax(tau_sigma=1e300), sig2=[1.0, 1.0], id_scale=0.0,
    ...                    same=True,   # two modules, one set of weights
    ...                    move=MoveParams(duration=0.15, sim_time=0.15))
    >>> gc = GatingCycle(ctrl, "b_c", 10.0, goals=[[0.0, 0.45], [0.1, 0.35]])
    >>> lam = gc.unpack(gc(gc.pack([0.8, 0.2], ctrl.sig2), 2.0))[0]
    >>> r = (1 - ctrl.move.dt / ctrl.strategy.params.tau_lambda) ** (2 * ctrl.move.n_steps)
    >>> bool(abs(lam[0] - (0.5 + r * 0.3)) < 1e-12)
    True
    """

    def __init__(self, ctrl, parameter="b_c", scale=1.0, field=None, cue=0.0, goals=None,
                 start=None):
        names = list(ctrl.plant.field.names)
        if parameter not in names:
            raise ValueError(f"parameter {parameter!r} is not a field parameter of the "
                             f"plant; it has {names}")
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be finite and > 0, got {scale!r}")
        self.ctrl, self.n_modules = ctrl, ctrl.n
        self.sig2_0 = np.asarray(ctrl.sig2, float).copy()
        self.parameter, self.scale = parameter, float(scale)
        self.field = dict(field or {})
        self.cmap = CycleMap(ctrl, field=self.field, goals=goals, start=start, learn=False,
                             gate=True, cue=cue)
        self.goals, self.start = self.cmap.goals, self.cmap.start
        self.cue = float(cue)
        self.z0 = np.asarray(ctrl.z, float).copy()
        self.active_z = _z_feeds_back(ctrl.strategy, ctrl.n, ctrl.move.dt)
        self.n = 2 * ctrl.n - 1 + (self.z0.size if self.active_z else 0)
        self.cycles = 0
        self._count = threading.Lock()
        self._tangent = None

    @property
    def coordinates(self):
        """The names of the coordinates, in words."""
        lam = "log-odds of lambda" if self.n_modules == 2 else "log-ratios of lambda"
        return f"{lam}, log sigma^2" + (", z" if self.active_z else "")

    def pack(self, lam, sig2, z=None):
        """``y`` of a gating state.

        Parameters
        ----------
        lam, sig2 : array-like
            Responsibilities and variances.
        z : array-like, optional
            The strategy's state (the controller's by default; used if it feeds back).
        """
        lam = np.asarray(lam, float)
        with np.errstate(divide="ignore", invalid="ignore"):  # -> inf: the step is refused
            parts = [np.log(lam[:-1] / lam[-1]), np.log(np.asarray(sig2, float))]
        if self.active_z:
            parts.append(np.asarray(self.z0 if z is None else z, float))
        return np.concatenate(parts)

    def unpack(self, y):
        """``(lam, sig2, z)`` of ``y``.

        Parameters
        ----------
        y : array-like
            Coordinates.
        """
        y = np.asarray(y, float)
        N = self.n_modules
        z = y[2 * N - 1:] if self.active_z else self.z0
        return softmax(np.r_[y[:N - 1], 0.0]), np.exp(y[N - 1:2 * N - 1]), z

    def value_of(self, p):
        """The field parameter's value at ``p``."""
        return self.scale * p

    def cycle(self, lam, sig2, z, value):
        """One cycle of the reaches from ``(lam, sig2, z)`` with the field parameter at
        ``value`` (safe to call from several threads at once).

        Parameters
        ----------
        lam, sig2, z : array-like
            Gating state.
        value : float
            The field parameter.
        """
        with self._count:
            self.cycles += 1
        return self.cmap.gating(lam, sig2, z, {**self.field, self.parameter: float(value)})

    def __call__(self, y, p):
        """The map: ``y`` after one cycle at ``p``."""
        lam, sig2, z = self.cycle(*self.unpack(y), self.value_of(p))
        return self.pack(lam, sig2, z)

    def function(self):
        """The map as a :class:`casadi.Function` ``(y, p) -> y'`` with forward-difference
        Jacobians (:func:`~symmotor.analysis.continuation.numeric_function`; n + 1 cycles
        per Jacobian, side by side in threads, relative error ~1e-7)."""
        return numeric_function(self, self.n, 1, h=1e-7, central=False, parallel=True,
                                name="gating_cycle")

    def jacobian_ad(self, y, p):
        """``(J_y, J_p)`` of the map at ``(y, p)`` by forward-mode AD through the
        controller's step (:class:`~symmotor.analysis.lambdamap.GatingTangent`, one
        direction per coordinate and one for ``p``): the exact Jacobian that the
        difference one of :meth:`function` approximates.

        Parameters
        ----------
        y : array-like
            Coordinates.
        p : float
            Parameter.
        """
        N = self.n_modules
        lam, sig2, z = self.unpack(y)
        n, nz = self.n, z.size
        k = n + 1
        if self._tangent is None:
            self._tangent = GatingTangent(self.ctrl, k)
        tan = self._tangent
        Dlam, Dsig, Dz = np.zeros((N, k)), np.zeros((N, k)), np.zeros((nz, k))
        Dlam[:, :N - 1] = alr_tangent(lam)     # d lambda / d log(lambda_i / lambda_N)
        for i in range(N):                     # d sigma^2 / d log sigma_i^2
            Dsig[i, N - 1 + i] = sig2[i]
        if self.active_z:
            Dz[:, 2 * N - 1:n] = np.eye(nz)
        Dh = np.zeros((tan.n_hyper, k))
        Dh[self.ctrl.hyper_names.index(self.parameter), n] = self.scale
        hy = self.ctrl.hyper({**self.field, self.parameter: float(self.value_of(p))},
                             learn=False, gate=True, cue=self.cue)
        for g in self.goals:
            lam, sig2, z, Dlam, Dsig, Dz = tan.reach(self.start, g, lam, sig2, z, Dlam, Dsig,
                                                     Dz, hy, Dh)
        rows = [_alr_rows(lam, Dlam)] + [Dsig[i] / sig2[i] for i in range(N)]
        if self.active_z:
            rows += list(Dz)
        J = np.vstack(rows)
        return J[:, :n], J[:, n]

    def settle(self, y, value, cycles):
        """``y`` after ``cycles`` iterations of the map with the field parameter at
        ``value``.

        Parameters
        ----------
        y : array-like
            Start.
        value : float
            The field parameter.
        cycles : int
            Number of cycles.
        """
        for _ in range(int(cycles)):
            y = self(y, value / self.scale)
        return y


def _lam_of(y, n_modules):
    return softmax(np.r_[np.asarray(y)[:n_modules - 1], 0.0])


def _stable_points(branches, grid, n_modules, scale):
    """At each value of the grid, the responsible modules (1-based) of the stable fixed
    points on the branches (linear interpolation within stable runs)."""
    out = []
    for b in grid:
        found = set()
        for br in branches:
            pb = scale * br.p
            lam = np.array([_lam_of(y, n_modules) for y in br.x])
            for k in range(len(pb) - 1):
                if not (br.stable[k] and br.stable[k + 1]):
                    continue
                lo, hi = sorted((pb[k], pb[k + 1]))
                if lo - 1e-9 <= b <= hi + 1e-9:
                    w = 0.0 if hi == lo else (b - pb[k]) / (pb[k + 1] - pb[k])
                    found.add(int(np.argmax((1 - w) * lam[k] + w * lam[k + 1])) + 1)
        out.append(sorted(found))
    return out


def _quasi_static(stable_modules):
    """Responsible module along a quasi-static ramp over the grid: the previous one while
    it remains among the stable regimes, else the first stable one."""
    out, cur = [], None
    for mods in stable_modules:
        if cur not in mods:
            cur = mods[0] if mods else None
        out.append(cur)
    return out


def responsibility_regimes(branches, grid, n_modules, scale=1.0, key="b_c"):
    """Which module is responsible along branches of gating fixed points.

    Parameters
    ----------
    branches : list of Branch
        Fixed points in the coordinates of :class:`GatingCycle` (first ``N - 1`` entries
        the log-ratios of lambda), parameter ``value / scale``.
    grid : array-like
        Values of the field parameter.
    n_modules : int
        N.
    scale : float
        Units of the branches' parameter.
    key : str
        Name of the field parameter (in the key of the folds).

    Returns
    -------
    dict
        ``stable``: per grid value, the responsible modules (1-based) of the stable
        regimes; ``up`` / ``down``: the responsible module along a quasi-static ramp up /
        down (the previous module while its regime exists, else the first stable one);
        ``hysteresis``: whether up and down differ anywhere; ``folds_<key>``.

    Examples
    --------
    ``x' = a + x - x**3`` as the log-odds of lambda_1 against ``a``: folds at
    ``a = +-2 / sqrt(27)``, both modules' regimes stable between them.

    >>> import casadi as ca
    >>> import numpy as np
    >>> from symmotor.analysis.continuation import continue_equilibria
    >>> from symmotor.analysis.regimes import responsibility_regimes
    >>> x, a = ca.SX.sym("x"), ca.SX.sym("a")
    >>> F = ca.Function("F", [x, a], [a + x - x**3])
    >>> branch = continue_equilibria(F, [-1.3], -1.0, 1.0, max_points=400)
    >>> reg = responsibility_regimes([branch], [-0.5, 0.0, 0.5], 2, key="a")
    >>> reg["stable"], reg["up"], reg["down"], reg["hysteresis"]
    ([[2], [1, 2], [1]], [2, 2, 1], [2, 1, 1], True)
    >>> np.round(reg["folds_a"], 6).tolist()
    [-0.3849, 0.3849]
    """
    stable = _stable_points(branches, grid, n_modules, scale)
    up, down = _quasi_static(stable), _quasi_static(stable[::-1])[::-1]
    return {"stable": stable, "up": up, "down": down,
            "hysteresis": bool(any(u != d for u, d in zip(up, down) if u and d)),
            f"folds_{key}": sorted(float(scale * sp.p) for br in branches
                                   for sp in br.special if sp.kind == "fold")}


def field_ramp(ctrl, parameter, values, cycles, field=None, cue=0.0, goals=None,
               start=None):
    """Direct simulation of a slow ramp: ``cycles`` cycles of the reaches in fixed order
    at each value of the field parameter in turn, learning off, gating on (a copy of
    ``ctrl``, through :func:`symmotor.control.training.train`).

    Parameters
    ----------
    ctrl : Controller
        Left unchanged.
    parameter : str
        Field parameter.
    values : array-like
        Its values in turn.
    cycles : int
        Cycles per value.
    field : dict, optional
        The other field parameters.
    cue : float
        Context cue.
    goals, start : array-like, optional
        The cycle's goals and start (the 8 centre-out targets by default).

    Returns
    -------
    list
        lambda at the end of each block.
    """
    from symmotor.control.protocol import Block
    from symmotor.control.training import train

    c = ctrl.replace()
    where = {} if goals is None else {"targets": np.atleast_2d(np.asarray(goals, float)),
                                      "center": tuple(np.asarray(start, float))}
    n_goals = 8 if goals is None else len(where["targets"])
    lam = []
    for k, b in enumerate(values):
        block = Block(f"ramp{k}", reaches=n_goals * int(cycles),
                      field={**dict(field or {}), parameter: float(b)}, order="fixed",
                      learn=False, gate=True, cue=cue, **where)
        train(c, block)
        lam.append(c.lam.tolist())
    return lam


@dataclass(frozen=True, eq=False)
class GatingRegimes:
    """Result of :func:`gating_regimes`.

    Parameters
    ----------
    summary : dict
        JSON-safe results (see :func:`gating_regimes`).
    branches : list of Branch
        The continued fixed points (parameter in the units of ``cycle.scale``).
    cycle : GatingCycle
        The map.
    """

    summary: dict
    branches: list
    cycle: GatingCycle


def _trace(gc, P, lo, hi, warm, newton, opts, eps, log):
    """Branches from each module made responsible at each end of ``[lo, hi]``, settled by
    ``warm`` cycles: a branch is traced from every candidate whose regime (end, module) no
    branch found so far contains."""
    N, scale = gc.n_modules, gc.scale
    branches, errors, tried = [], [], set()
    for b in (lo, hi):
        for m in range(N):
            lam0 = np.full(N, eps)
            lam0[m] = 1 - (N - 1) * eps
            y = gc.settle(gc.pack(lam0, gc.sig2_0, gc.z0), b, warm)
            module = int(np.argmax(gc.unpack(y)[0])) + 1
            if (b, module) in tried or any(
                    module in regimes for regimes in _stable_points(branches, [b], N, scale)):
                continue
            tried.add((b, module))
            log(f"gating fixed points from {gc.parameter} = {b:g} (module {module} "
                f"responsible), {gc.cycles} cycles so far")
            sol = newton_fixed_point(lambda v: P.value(v, [b / scale]),
                                     lambda v, f: P.jacobians(v, [b / scale], f)[0], y,
                                     max_iter=newton, tol=1e-8, max_step=5.0, halvings=5)
            if not sol.converged:
                errors.append(f"from {gc.parameter} = {b:g}, module {module}: no fixed point "
                              f"found (residual {sol.residual:.3g} after {newton} damped "
                              "Newton steps)")
                continue
            try:
                br = continue_fixed_points(P, sol.y, b / scale, (lo + hi - b) / scale, **opts)
            except ValueError as exc:
                errors.append(f"from {gc.parameter} = {b:g}, module {module}: {exc}")
                continue
            branches.append(br)
    return branches, errors


def _regime_point(branches, b, module, n_modules, scale):
    """The stable fixed point nearest ``b`` whose responsible module is ``module``."""
    best = None
    for br in branches:
        for y, p, st in zip(br.x, br.p, br.stable):
            if st and int(np.argmax(_lam_of(y, n_modules))) + 1 == module:
                d = abs(scale * p - b)
                if best is None or d < best[0]:
                    best = (d, y)
    return None if best is None else best[1]


def _hold(gc, branches, regimes, grid, cycles, offset, key):
    """Inside the bistable range each stable regime, started at its fixed point, persists;
    beyond each fold the regime that ends there gives way to the other."""
    folds = regimes[f"folds_{key}"]
    if len(folds) < 2 or not regimes["hysteresis"]:
        return []
    lo, hi = folds[0], folds[-1]
    inside = 0.5 * (lo + hi)
    mods = sorted({m for ms, b in zip(regimes["stable"], grid) if lo < b < hi for m in ms})
    plan = [(inside, m, "inside", m) for m in mods]
    low_regime, high_regime = regimes["up"][0], regimes["down"][-1]
    plan += [(lo - offset, high_regime, "below the lower fold", low_regime),
             (hi + offset, low_regime, "above the upper fold", high_regime)]
    runs = []
    for b, module, where, expected in plan:
        y = _regime_point(branches, inside, module, gc.n_modules, gc.scale)
        if y is None:
            continue
        lam = gc.unpack(gc.settle(y, b, cycles))[0]
        end = int(np.argmax(lam)) + 1
        runs.append({key: float(b), "where": where, "start_module": int(module),
                     "end_module": end, "expected_module": int(expected),
                     "confirmed": end == expected, "lambda_end": lam.tolist(),
                     "cycles": int(cycles)})
    return runs


def _switch(values, modules):
    """``[before, after]`` of each change of the responsible module along ``values``."""
    return [[float(values[k]), float(values[k + 1])] for k in range(len(values) - 1)
            if modules[k] != modules[k + 1]]


def _lambda_summary(branches, n_modules, scale, key):
    """lambda_1 over the stable points, whether every stable regime is partitioned
    (largest lambda >= 0.75), and the values where lambda_1 = 1/2 on a stable run."""
    lam1, crossings, part = [], [], True
    for br in branches:
        lam = np.array([_lam_of(y, n_modules) for y in br.x])
        l1 = lam[:, 0]
        st = np.asarray(br.stable)
        lam1 += l1[st].tolist()
        part = part and bool(np.all(lam[st].max(axis=1) >= 0.75))
        for k in range(len(l1) - 1):
            if st[k] and st[k + 1] and (l1[k] - 0.5) * (l1[k + 1] - 0.5) < 0:
                w = (0.5 - l1[k]) / (l1[k + 1] - l1[k])
                crossings.append(float(scale * (br.p[k] + w * (br.p[k + 1] - br.p[k]))))
    return {"lambda1_range": [min(lam1), max(lam1)] if lam1 else None,
            "partitioned": bool(lam1) and part, f"lambda1_half_{key}": crossings}


def _jacobian_checks(gc, P, branches, key, tol):
    """At the first point of every branch, the multipliers of the difference Jacobian
    (what the continuation used) against those of the AD one, and ``dP/dp`` likewise."""
    import time
    out = []
    for br in branches:
        t0 = time.time()
        y, p = np.asarray(br.x[0], float), float(br.p[0])
        Jf, Jpf = P.jacobians(y, [p])
        t1 = time.time()
        Ja, Jpa = gc.jacobian_ad(y, p)
        mf, ma = np.linalg.eigvals(Jf), np.linalg.eigvals(Ja)
        diff = float(max(np.min(np.abs(mf - m)) for m in ma))
        dp = float(np.max(np.abs(np.ravel(Jpf) - Jpa)) / max(1.0, np.max(np.abs(Jpa))))
        out.append({key: float(gc.scale * p),
                    "multipliers_abs_ad": sorted(np.abs(ma).tolist(), reverse=True),
                    "multiplier_difference": diff, "dp_relative_difference": dp,
                    "reliable": bool(diff <= tol and dp <= tol),
                    "wall_s": {"differences": t1 - t0, "ad": time.time() - t1}})
    return out


def gating_regimes(ctrl, parameter="b_c", p_range=(0.0, 60.0), scale=1.0, *, field=None,
                   cue=0.0, goals=None, start=None, warm=6, newton=4, grid=7,
                   hold_cycles=2, hold_offset=1.0, ramp=None, ramp_cycles=1, eps=0.02,
                   theta_min=1e-2, jacobian_tol=JACOBIAN_TOL, step=0.3, max_step=2.0,
                   max_points=30, log=None, cycle=None):
    """The periodic regimes of the gating of a trained controller against a field
    parameter, continued over ``p_range``: folds, hysteresis and stability.

    From each module made responsible (lambda = ``1 - (N - 1) eps`` for it, ``eps`` for
    the others) at each end of the range, the map of :class:`GatingCycle` is iterated
    ``warm`` cycles, its fixed point found by damped Newton
    (:func:`~symmotor.analysis.fixedpoint.newton_fixed_point`, steps of at most 5 log
    units, difference Jacobian) and continued to the other end
    (:func:`~symmotor.analysis.continuation.continue_fixed_points`, chord corrections,
    folds located to 1e-3 in arclength); a candidate whose regime a branch already holds
    is skipped. The summary follows the regimes on a grid (:func:`responsibility_regimes`)
    and checks them directly: runs of ``hold_cycles`` cycles from the fixed points inside
    the bistable range (each regime persists) and ``hold_offset`` beyond each fold (the
    regime that ends there gives way); the difference Jacobian against forward-mode AD at
    each branch's start; with ``ramp``, a direct simulation of a slow ramp up and down
    (:func:`field_ramp`, run side by side with the continuation).

    Parameters
    ----------
    ctrl : Controller or None
        Trained modules (left unchanged), any number, any strategy (None with ``cycle``
        and no ``ramp``).
    parameter : str
        Field parameter (e.g. ``"b_c"``).
    p_range : (float, float)
        Its range, low to high.
    scale : float
        Units of the continuation parameter (:class:`GatingCycle`).
    field : dict, optional
        Values of the other field parameters.
    cue : float
        Context cue.
    goals, start : array-like, optional
        The cycle's goals and start (the 8 centre-out targets by default).
    warm : int
        Cycles before Newton at each candidate.
    newton : int
        Damped Newton steps at each candidate.
    grid : int
        Number of grid values over ``p_range`` for the responsible module.
    hold_cycles : int
        Cycles of each direct run from a fixed point.
    hold_offset : float
        Distance of the direct runs beyond the folds (parameter units).
    ramp : array-like, optional
        Values of a direct slow ramp up (then back down the same values).
    ramp_cycles : int
        Cycles per ramp value.
    eps : float
        The other modules' share of a candidate start.
    theta_min : float
        Neimark-Sacker points with a smaller angle [rad] are reported as a multiplier
        pair at 1 (a fold's real multiplier meeting a near-neutral one), not listed.
    jacobian_tol : float
        Largest multiplier difference of the Jacobian check for ``reliable``.
    step, max_step, max_points : float, float, int
        Continuation options (initial and largest pseudo-arclength step, points per
        branch).
    log : callable, optional
        ``log(message)`` for progress.
    cycle : GatingCycle, optional
        The map to use instead of the one of ``ctrl`` (any object with the interface of
        :class:`GatingCycle`: ``n_modules``, ``sig2_0``, ``z0``, ``n``, ``scale``,
        ``parameter``, ``active_z``, ``coordinates``, ``cycles``, ``pack``, ``unpack``,
        ``settle``, ``function``, ``jacobian_ad``; e.g. a subclass for a plant that is not
        a :class:`~symmotor.control.controller.Controller`'s). ``parameter``, ``scale``
        and ``field`` are then the map's.

    Returns
    -------
    GatingRegimes
        ``summary`` with (``<key>`` the parameter's name): ``folds_<key>``,
        ``hysteresis``, ``responsible_module`` (``<key>`` grid, ``module`` along a ramp
        up, ``module_ramp_down``, ``stable_modules``), ``other_special_points``,
        ``branches`` (``<key>``, ``lambda``, ``sigma2``, ``stable``, ``multipliers_abs``,
        ``stop``), ``errors``, ``ramp`` (with ``ramp``), ``hold``,
        ``hold_confirms_folds``, ``lambda1_range``, ``partitioned``,
        ``lambda1_half_<key>``, ``slowest_multiplier`` (largest modulus below 1 over
        the stable points: the slowest relaxation per cycle), ``state``, ``cycles_run``,
        ``map_evaluations``, ``jacobian_checks``, ``reliable``.

    Raises
    ------
    ValueError
        If ``p_range`` is not increasing, or the parameter is not a field parameter.

    Examples
    --------
    Two identical modules (same weights, same errors) have one regime, lambda = (1/2,
    1/2), whatever the field: no fold, no hysteresis, and every branch found from either
    module is that regime, stable.

    >>> import numpy as np
    >>> from symmotor.analysis.regimes import gating_regimes
    >>> from symmotor.model.params import MoveParams
    >>> from symmotor.recipes import random_pair
    >>> ctrl = random_pair(sig2=[1.0, 1.0], id_scale=0.0,
    ...                    same=True,   # two modules, one set of weights
    ...                    move=MoveParams(duration=0.1, sim_time=0.1))
    >>> reg = gating_regimes(ctrl, "b_c", (0.0, 20.0), scale=10.0, warm=40, newton=15,
    ...                      grid=3, goals=[[0.0, 0.45]], max_points=8)
    >>> s = reg.summary
    >>> s["folds_b_c"], s["hysteresis"], s["errors"]
    ([], False, [])
    >>> all(np.allclose(b["lambda"], 0.5, atol=1e-6) and all(b["stable"])
    ...     for b in s["branches"])
    True
    """
    lo, hi = (float(v) for v in p_range)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"p_range must be two finite values, low < high; got {p_range}")
    log = log or (lambda message: None)
    if cycle is None:
        gc = GatingCycle(ctrl, parameter, scale, field=field, cue=cue, goals=goals,
                         start=start)
    else:
        if ramp is not None and ctrl is None:
            raise ValueError("a ramp simulates a controller: pass ctrl with ramp")
        gc = cycle
        parameter, scale = gc.parameter, gc.scale
    key, N = parameter, gc.n_modules
    P = gc.function()
    opts = {"step": step, "max_step": max_step, "max_points": max_points, "tol": 1e-7,
            "max_newton": 10,
            "locate_tol": 1e-3,  # in arclength: a fold's value is quadratic in it
            "imag_tol": 1e-3}    # a pair split off a real pair at a fold is not oscillatory
    jobs = [lambda: _trace(gc, P, lo, hi, warm, newton, opts, eps, log)]
    if ramp is not None:
        values = np.asarray(ramp, float)
        ramp_b = np.r_[values, values[-2::-1]]
        jobs.append(lambda: field_ramp(ctrl, parameter, ramp_b, ramp_cycles, field, cue,
                                       goals, start))
    # The slow ramp (direct simulation) is independent of the continuation: side by side.
    done = thread_map(lambda run: run(), jobs)
    branches, errors = done[0]
    values_grid = np.linspace(lo, hi, grid)
    regimes = responsibility_regimes(branches, values_grid, N, scale, key)
    up, down, hysteresis = regimes["up"], regimes["down"], regimes["hysteresis"]
    others = [{"kind": sp.kind, key: float(scale * sp.p), **sp.data}
              for br in branches for sp in br.special if sp.kind != "fold"
              and not (sp.kind == "neimark_sacker" and abs(sp.data["theta"]) < theta_min)]
    res = {f"folds_{key}": regimes[f"folds_{key}"], "hysteresis": hysteresis,
           "responsible_module": {key: values_grid.tolist(), "module": up,
                                  "module_ramp_down": down,
                                  "stable_modules": regimes["stable"]},
           "other_special_points": others,
           "branches": [{key: (scale * br.p).tolist(),
                         "lambda": [_lam_of(y, N).tolist() for y in br.x],
                         "sigma2": [np.exp(y[N - 1:2 * N - 1]).tolist() for y in br.x],
                         "stable": br.stable.tolist(),
                         "multipliers_abs": np.abs(br.eigenvalues).tolist(),
                         "stop": br.stop} for br in branches],
           "errors": errors}
    if ramp is not None:
        ramp_lam = done[1]
        ramp_mod = [int(np.argmax(v)) + 1 for v in ramp_lam]
        n_up = len(values)
        sim_up, sim_down = ramp_mod[:n_up], ramp_mod[n_up - 1:][::-1]
        sim_hyst = bool(any(u != d for u, d in zip(sim_up, sim_down)))
        on_grid = [int(np.argmin(np.abs(values_grid - b))) for b in values]
        agrees = bool(sim_hyst == hysteresis and all(
            sim_up[k] == up[j] and sim_down[k] == down[j] for k, j in enumerate(on_grid)))
        res["ramp"] = {key: ramp_b.tolist(), "lambda_end_of_block": ramp_lam,
                       "module": ramp_mod, "cycles_per_value": ramp_cycles,
                       "hysteresis": sim_hyst, "agrees_with_continuation": agrees,
                       "switch_up_between": _switch(values, sim_up),
                       "switch_down_between": _switch(values, sim_down)}
    hold = _hold(gc, branches, regimes, values_grid, hold_cycles, hold_offset, key)
    mus = [float(np.max(np.abs(ev))) for br in branches
           for ev, st in zip(br.eigenvalues, br.stable) if st]
    res.update({"hold": hold,
                "hold_confirms_folds": bool(hold) and all(h["confirmed"] for h in hold),
                **_lambda_summary(branches, N, scale, key),
                "slowest_multiplier": max(mus) if mus else None,
                "state": {"coordinates": gc.coordinates, "z_passive": not gc.active_z,
                          "dimension": gc.n},
                "cycles_run": gc.cycles, "map_evaluations": P.evaluations})
    # After the counts above: the checks' own cycles are not the continuation's.
    res["jacobian_checks"] = checks = _jacobian_checks(gc, P, branches, key, jacobian_tol)
    res["reliable"] = bool(checks) and all(c["reliable"] for c in checks)
    return GatingRegimes(res, branches, gc)
