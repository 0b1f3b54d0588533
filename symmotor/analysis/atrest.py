"""The chapter-8 analysis of the full controller (8.1)-(8.9) at rest, by machine.

The thesis could linearise only a 12-state toy system (8.11)-(8.20); this module does the
same for the real arm with the real networks, from the coupled right-hand side of
:func:`symmotor.control.coupled.coupled_function` (one copy of every equation, the
controller's). Along motion (the cycle of centre-out reaches) see
:mod:`symmotor.analysis.cyclemap`.

The set-up (Lyapunov's indirect method, (C.1)-(C.4))
    The home posture, ``x_d`` = home constant, ``xdd_d = 0``. The continuous form is
    analysed with the boundary layers **off** (``tol = ramp = 0``: the constant steps of
    (8.4) and (8.7); see :func:`continuous_form`). With the layers on, every learning
    rate is *exactly* zero while the error is inside its layer (``tol / lambda_i``), so at
    rest all weight rows of the Jacobian vanish identically and every weight direction is
    trivially neutral: nothing is learned about them (:func:`~symmotor.analysis.restspectrum.boundary_layer_spectrum`).

Low rank
    The right-hand side depends on the weights only through a few numbers:
    the command ``u = psi_k(x_d) + sum_j lambda_j W_j g_id`` (5.8)/(8.2) and the module
    estimates ``xdd_hat_i = V_i g_fd`` (5.1)/(8.6). With the *observation*
    ``c(X) = [arm, lambda, sigma^2, z, u, xdd_hat_1..N]`` (``m = 6 + 4N`` numbers, ``z``
    the gating strategy's own state) ``F(X) = F^(c(X))`` and ``A = dF/dX = J^ D`` with
    ``D = dc/dX`` (m x n). By Sylvester's determinant identity the spectrum of ``A`` is
    that of the m x m matrix ``S = D J^`` plus ``n - m`` exact zeros; ``J^ = A P`` for any
    right inverse ``P`` of ``D`` costs m Jacobian-vector products, so the *complete*
    spectrum of the 19,308-state system costs 14 products and a 14 x 14 eigenproblem.
    The ``n - m`` structural zeros are the weight directions orthogonal to the activation
    vectors (rank-one rates ``c g^T``): ``2 N n_id - 2`` in the inverse weights (only
    ``sum_j lambda_j W_j g_id`` is seen) and ``2 n_fd - 2`` in each forward weight block.

Usage
-----
1. Take a trained controller into the continuous form (a deep copy; boundary layers off)
   and hold it at the home posture::

       from symmotor.analysis import atrest
       problem = atrest.at_rest_problem(atrest.continuous_form(ctrl))

2. Find the at-rest equilibrium near the trained weights (projected Newton: the neutral
   weight directions are held)::

       X, info = atrest.at_rest_equilibrium(problem, lam0=[0.5, 0.5])
       info.residual, info.lam

3. Its complete spectrum from the low-rank factorisation, classified and attributed to
   the state blocks (``arnoldi_k > 0`` adds a seeded Arnoldi cross-check), and the
   analytic count of structural zeros::

       from symmotor.analysis import restspectrum
       spec = restspectrum.low_rank_spectrum(problem, X, arnoldi_k=4)
       spec.counts, spec.lambda_modes(), restspectrum.neutral_count(problem.layout)

4. Checks and variants (all in :mod:`symmotor.analysis.restspectrum`): the dense Jacobian
   at small sizes (``dense_spectrum``), the boundary layers on
   (``boundary_layer_spectrum``), the arm alone under the frozen blended command
   (``arm_block_spectrum``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from symmotor.analysis import stability as st
from symmotor.control.controller import Controller
from symmotor.control.coupled import StateLayout, coupled_function
from symmotor.model.arm import Arm
from symmotor.model.params import TargetParams, check_finite

__all__ = ["continuous_form", "AtRestProblem", "at_rest_problem", "observation_function",
           "EquilibriumInfo", "at_rest_equilibrium"]


# --------------------------------------------------------------------------- set-up

def _unit(n, i):
    e = np.zeros(n)
    e[i] = 1.0
    return e



def continuous_form(ctrl: Controller, boundary_layers=False, lam=None, sig2=None,
                    freeze_sigma2=False):
    """A copy of ``ctrl`` in the continuous form of (8.4), (8.7) (chapter 8).

    Parameters
    ----------
    ctrl : Controller
        The trained controller (its modules are deep-copied; it is left unchanged).
    boundary_layers : bool
        Keep the boundary layers and shaped steps of section 5.2 / Fig. 7-16 (True) or
        switch them off, ``tol_id = ramp_id = tol_fd = ramp_fd = 0`` (False, default): the
        constant-step learning rules (8.4), (8.7) that the thesis linearises. With the
        layers on the rates are exactly zero inside a layer and only piecewise smooth.
    lam, sig2 : array-like, optional
        Responsibilities and variances of the copy (``ctrl``'s by default).
    freeze_sigma2 : bool
        Hold the variances fixed (``tau_sigma`` of (5.6) set to 1e300 s): the thesis's own
        idealisation in chapter 8, where tau_sigma is "two orders of magnitude slower"
        than tau_lambda.

    Returns
    -------
    Controller
    """
    p = ctrl.params
    if not boundary_layers:
        p = replace(p, tol_id=0.0, ramp_id=0.0, tol_fd=0.0, ramp_fd=0.0)
    strategy = ctrl.strategy.with_params(tau_sigma=1e300) if freeze_sigma2 else ctrl.strategy
    return ctrl.replace(params=p, strategy=strategy, lam=ctrl.lam if lam is None else lam,
                        sig2=ctrl.sig2 if sig2 is None else sig2, z=ctrl.z)


@dataclass(eq=False)
class AtRestProblem:
    """The coupled system (8.1)-(8.9) held at the home posture.

    Parameters
    ----------
    ctrl : Controller
        Supplies the equations (its current weights are the initial state).
    F : casadi.Function
        ``(X, xd, xdd_d, Wk, hyper, target) -> Xdot`` (6 inputs) from
        :func:`symmotor.control.coupled.coupled_function`.
    layout : StateLayout
        Named blocks of ``X``.
    args : tuple
        ``(xd, xdd_d, Wk, hyper, target)`` (the 5 inputs after ``X``): home, zero desired
        acceleration, the inverse kinematic weights, the hyper-parameters (learning and
        gating on) and the reach's ``(start, goal) = (home, home)``; with
        ``params.id_velocity == "desired"`` also ``xd_dot`` = 0 (the desired velocity the
        inverse nets see).
    home : ndarray
        Home hand position [m].
    q_home : ndarray
        Joint angles of the home posture (elbow up).
    frozen : tuple
        Blocks whose rates are set to zero.
    """

    ctrl: Controller
    F: ca.Function
    layout: StateLayout
    args: tuple
    home: np.ndarray
    q_home: np.ndarray
    frozen: tuple = ()

    def state(self, ctrl=None):
        """Packed state of ``ctrl``'s (default: the problem's) weights, lambda, sigma^2 and
        z, the arm at rest at the home posture.

        Parameters
        ----------
        ctrl : Controller, optional
            Controller whose weights are packed.
        """
        return self.layout.pack(ctrl or self.ctrl, np.r_[self.q_home, 0.0, 0.0])

    def rate(self, X):
        """``F(X)`` as a flat array.

        Parameters
        ----------
        X : array-like
            Packed state.
        """
        return np.asarray(self.F(X, *self.args), float).ravel()


def at_rest_problem(ctrl: Controller, home=None, field=None, frozen=()):
    """The coupled system at the home posture with ``x_d`` = home, ``xdd_d = 0``.

    Parameters
    ----------
    ctrl : Controller
        Controller (typically :func:`continuous_form` of a trained one).
    home : array-like, optional
        Home hand position [m]; the target centre (0, 0.35) by default.
    field : dict, optional
        Field parameter values of the context (e.g. the curl gain ``{"b_c": 40.0}``; at
        rest the curl field does no work, but it enters the linearisation). The reach's
        path is the posture itself (start = goal = home).
    frozen : iterable of str
        Blocks whose rates are set to zero (e.g. ``("sigma2",)`` for the thesis's
        idealisation that the variances are two orders slower than lambda).

    Returns
    -------
    AtRestProblem
    """
    home = np.asarray(TargetParams().center if home is None else check_finite("home", home),
                      float)
    F, layout = coupled_function(ctrl, frozen=tuple(frozen))
    Wk = ctrl.ik.W if ctrl.ik is not None else np.zeros((0, 0))
    args = (home, np.zeros(2), Wk, ctrl.hyper(field, learn=True, gate=True),
            np.r_[home, home])
    if ctrl.params.id_velocity == "desired":   # the inverse nets see x_d's velocity: 0
        args += (np.zeros(2),)
    q_home = Arm(ctrl.arm_params).ik(home)
    return AtRestProblem(ctrl, F, layout, args, home, np.asarray(q_home, float),
                         tuple(frozen))


def observation_function(ctrl: Controller, layout: StateLayout):
    """The observation ``c(X)`` through which the coupled rates see the weights.

    ``c = [arm, lambda, sigma^2, z, u, xdd_hat_1, ..., xdd_hat_N]`` with the motor command
    ``u`` of (5.8)/(8.2) and the module estimates ``xdd_hat_i = V_i g_fd(x, xdot, u)``
    (5.1)/(8.6), built from the controller's own :meth:`Controller.command`.

    Parameters
    ----------
    ctrl : Controller
        Supplies the command and the forward models' grids.
    layout : StateLayout
        Layout of ``X``.

    Returns
    -------
    C : casadi.Function
        ``(X, xd, Wk) -> (c, g_id, g_fd)``; ``g_id``, ``g_fd`` are the activation vectors
        of module 1's inverse and forward nets (shared grids) at ``X``. With
        ``params.id_velocity == "desired"`` the inverse nets see the desired velocity of
        the constant ``xd``, zero.
    blocks : dict
        Name -> slice of ``c``: ``arm``, ``lambda``, ``sigma2``, ``z``, ``u``,
        ``xdd_hat1``...
    """
    X = ca.MX.sym("X", layout.size)
    xd = ca.MX.sym("xd", 2)
    Wk = ca.MX.sym("Wk", *(ctrl.ik.W.shape if ctrl.ik is not None else (0, 0)))
    s, Ws, Vs, lam, sig2, z = layout.unpack(X, ctrl)
    u, x, xdot, g_id = ctrl.command(s[:2], s[2:], xd, Ws, lam, Wk, ca.DM.zeros(2))
    fd_in = ca.vertcat(x, xdot, u)
    g_fd = [m.fd.grid.activations(fd_in) for m in ctrl.modules]
    est = [ca.mtimes(Vs[i], g_fd[i]) for i in range(ctrl.n)]
    parts = [("arm", s), ("lambda", lam), ("sigma2", sig2), ("z", z), ("u", u)]
    parts += [(f"xdd_hat{i + 1}", e) for i, e in enumerate(est)]
    blocks, k = {}, 0
    for name, e in parts:
        blocks[name] = slice(k, k + e.numel())
        k += e.numel()
    C = ca.Function("observation", [X, xd, Wk],
                    [ca.vertcat(*[e for _, e in parts]), g_id[0], g_fd[0]],
                    ["X", "xd", "Wk"], ["c", "g_id", "g_fd"])
    return C, blocks


def _observe(problem, X):
    C, cblocks = observation_function(problem.ctrl, problem.layout)
    xd, Wk = problem.args[0], problem.args[2]  # (xd, xdd_d, Wk, hyper, target)
    c, g_id, g_fd = C(X, xd, Wk)
    D = st.jacobian(C, X, xd, Wk, sparse=True)
    return (np.asarray(c, float).ravel(), np.asarray(g_id, float).ravel(),
            np.asarray(g_fd, float).ravel(), D, cblocks)


def _weight_direction(layout, ctrl, kind, lam, g, per_module=False):
    """Unit columns along which the flow moves the weights of ``kind`` ("w" or "v"):
    ``W_j = lambda_j e_k g^T`` for every module j (rank-one rates of (8.4)/(8.7)), two
    columns; with ``per_module`` (forward models that learn from their own errors) the
    ``e_k g^T`` of each module apart, ``2 N`` columns."""
    b = layout.blocks
    mods = [[j] for j in range(ctrl.n)] if per_module else [list(range(ctrl.n))]
    cols = np.zeros((layout.size, 2 * len(mods)))
    for c, group in enumerate(mods):
        for k in range(2):
            e = np.zeros(2)
            e[k] = 1.0
            for j in group:   # vec(e g^T), column-major
                cols[b[f"{kind}{j + 1}"], 2 * c + k] = lam[j] * np.kron(g, e)
            cols[:, 2 * c + k] /= np.linalg.norm(cols[:, 2 * c + k])
    return cols


# --------------------------------------------------------------------------- equilibria

@dataclass(frozen=True)
class EquilibriumInfo:
    """How an at-rest equilibrium was found and how well it holds.

    Parameters
    ----------
    residual : float
        ``max |F(X_eq)|`` over all rows.
    unknowns : tuple of str
        What Newton solved for.
    fixed : str
        What was held fixed (the neutral directions) and why.
    lam : list
        Responsibilities at the equilibrium.
    sig2 : list
        Variances at the equilibrium.
    hand_error : float
        ``|x - x_d|`` at the equilibrium [m].
    module_errors : list
        ``|xdd - xdd_hat_i|`` per module [m/s^2].
    weight_change : float
        ``|X_eq - X_0|`` over the weight blocks (how far the trained weights moved).
    """

    residual: float
    unknowns: tuple
    fixed: str
    lam: list
    sig2: list
    hand_error: float
    module_errors: list
    weight_change: float

    def to_dict(self):
        """JSON-safe form."""
        return {"residual": self.residual, "unknowns": list(self.unknowns),
                "fixed": self.fixed, "lambda": self.lam, "sigma2": self.sig2,
                "hand_error": self.hand_error, "module_errors": self.module_errors,
                "weight_change": self.weight_change}


def at_rest_equilibrium(problem: AtRestProblem, X0=None, lam0=None, tol=1e-12,
                        residual_tol=1e-9, max_iter=60):
    """An equilibrium ``F(X) = 0`` of (8.1)-(8.9) at rest, near the trained weights.

    Equilibrium needs (chapter 8): the arm at rest with ``u = theta``, the feedback error
    ``psi_k(x_d) - psi_k(x) = 0`` (so ``x = x_d``), the blended estimate exact
    (``xdd = 0 = sum lambda_i xdd_hat_i``), each lambda equal to its soft max (8.10) and,
    unless frozen, ``sigma_i^2 = |e_i|^2 / 2`` (8.9). The weights are not isolated: Newton
    moves them only along the two directions per kind in which the flow itself moves them
    (``lambda_j e_k g^T``, the rank-one rates of (8.4), (8.7)) and holds fixed the
    structurally neutral directions (orthogonal to the activations) and the split
    ``xdd_hat_1 - xdd_hat_2`` between the modules (a neutral family: see the module
    docstring). Unknowns: arm, lambda, sigma^2 (unless frozen), z, two inverse-weight and
    two forward-weight coordinates; equations: the same rows, the weight rows projected
    on those directions (they are rank two: ``F_w = lambda_j u_err g^T``).

    Lambda stays on the simplex: it is solved in its own coordinates first and, if
    Newton fails there or lands off the simplex (the rates of the Bayesian strategies
    have a second root outside it), in log-odds ``log(lambda_i / lambda_N)`` from
    ``lam0`` (on the simplex by construction); a frozen or returned lambda off it raises.
    Under strategies whose forward models learn from their own errors, the forward
    weights move along the blended directions first (a module whose learning gate is
    ~0 keeps its error) and then along each module's own ``e_k g^T``. A strategy state
    ``z`` that only accumulates (its rate does not depend on it and is not zero), and
    variances that (5.6) drives to zero, have no equilibrium at rest and raise one line
    unless frozen (:func:`at_rest_problem`,
    :func:`~symmotor.analysis.restspectrum.at_rest_spectrum`'s ``freeze``).

    Parameters
    ----------
    problem : AtRestProblem
        The system.
    X0 : array-like, optional
        Initial state (default: the controller's weights, arm at rest at home).
    lam0 : array-like, optional
        Initial responsibilities replacing those in ``X0`` (inside the simplex when
        lambda is solved for).
    tol : float
        Newton tolerance on the solved equations.
    residual_tol : float
        Largest accepted ``max |F|`` over every row (relative to 1).
    max_iter : int
        Newton iteration limit.

    Returns
    -------
    X_eq : ndarray
    info : EquilibriumInfo

    Examples
    --------
    Two modules with the smallest grids and random weights: with sigma^2 free, every
    at-rest equilibrium has ``lambda = 1/N`` exactly.

    >>> import numpy as np
    >>> from symmotor.analysis import atrest
    >>> from symmotor.control.controller import Controller
    >>> from symmotor.recipes import random_modules
    >>> mods = random_modules(2)   # seeded small random weights
    >>> ctrl = Controller(mods, lam=[0.5, 0.5], sig2=[0.3, 0.72])
    >>> problem = atrest.at_rest_problem(atrest.continuous_form(ctrl))
    >>> X, info = atrest.at_rest_equilibrium(problem, lam0=[0.5, 0.5])
    >>> info.residual < 1e-9, info.lam
    (True, [0.5, 0.5])
    """
    lay, ctrl = problem.layout, problem.ctrl
    b = lay.blocks
    X0 = problem.state() if X0 is None else check_finite("X0", X0).astype(float).copy()
    if lam0 is not None:
        X0[b["lambda"]] = check_finite("lam0", lam0)
    _, g_id, g_fd, _, _ = _observe(problem, X0)
    lam = X0[b["lambda"]]
    groups = {}
    for blk in ("arm", "lambda", "sigma2", "z"):
        if blk in problem.frozen or b[blk].stop == b[blk].start:
            continue
        idx = np.arange(lay.size)[b[blk]]
        E = np.zeros((lay.size, idx.size))
        E[idx, np.arange(idx.size)] = 1.0
        groups[blk] = (E, [f"{blk}[{i}]" for i in range(idx.size)])
    _check_simplex("lambda" + (" (frozen)" if "lambda" in problem.frozen else ""), lam,
                   strict="lambda" in groups)
    _check_accumulators(problem, X0)
    if "sigma2" in groups and own_errors(ctrl):
        raise st.EquilibriumError(
            f"sigma2 has no positive equilibrium at rest under the {ctrl.strategy.name} "
            "strategy: each forward model learns from its own error, which vanishes at "
            "rest, so (5.6) drives sigma^2 to 0 (where its likelihood is singular); hold "
            "it: at_rest_spectrum(ctrl, freeze=('sigma2',)) keeps the controller's values")
    for kind, g in (("w", g_id), ("v", g_fd)):
        if all(f"{kind}{j + 1}" in problem.frozen for j in range(ctrl.n)):
            continue
        groups[kind] = (_weight_direction(lay, ctrl, kind, lam, g),
                        [f"{kind}: lambda_j e_{k} g^T" for k in (1, 2)])
    # Staged Newton: (1) arm and inverse weights (u = theta, x = x_d), (2) forward
    # weights (blended estimate exact), (3) sigma^2 (linear: sigma^2 = alpha |e|^2),
    # (4) lambda and z, (5) everything at once. Lambda in its own coordinates first, in
    # log-odds (on the simplex by construction) if that fails or leaves the simplex;
    # forward models that learn from their own errors with the blended directions
    # first (a module whose gate is ~0 keeps its error), then each module's own.
    attempts = [(groups, False)]
    if "lambda" in groups:
        attempts.append((groups, True))
    if own_errors(ctrl) and "v" in groups:
        alt = dict(groups, v=(_weight_direction(lay, ctrl, "v", lam, g_fd, per_module=True),
                              [f"v{j + 1}: e_{k} g^T" for j in range(ctrl.n)
                               for k in (1, 2)]))
        attempts += [(alt, False)] + ([(alt, True)] if "lambda" in groups else [])
    X, errors = None, []
    for grp, log_odds in attempts:
        if log_odds:
            grp = dict(grp, **{"lambda": (None, [f"log(lambda_{i + 1} / lambda_{ctrl.n})"
                                                 for i in range(ctrl.n - 1)])})
        try:
            Xa = _staged(problem, X0, grp, tol, max_iter, lam)
        except st.EquilibriumError as exc:
            errors.append(str(exc))
            continue
        ra = float(np.abs(problem.rate(Xa)).max())
        if _on_simplex(Xa[b["lambda"]]) and ra <= residual_tol:
            X, groups = Xa, grp
            break
        errors.append(f"max |F| = {ra:.3g}, lambda {Xa[b['lambda']].tolist()}")
        X, groups = (Xa, grp) if X is None and _on_simplex(Xa[b["lambda"]]) else (X, groups)
    if X is None:
        raise st.EquilibriumError("no at-rest equilibrium found: " + "; ".join(errors))
    names = tuple(n for k in groups for n in groups[k][1])
    _check_simplex("lambda", X[b["lambda"]], strict=False)
    r = problem.rate(X)
    rmax = float(np.abs(r).max())
    if not rmax <= residual_tol:
        worst = int(np.argmax(np.abs(r)))
        blk = next(k for k, s in b.items() if s.start <= worst < s.stop)
        raise st.EquilibriumError(f"projected Newton converged but row {worst} (block "
                                  f"{blk}) has |F| = {rmax:.3g} > {residual_tol}")
    c, _, _, _, cb = _observe(problem, X)
    xdd_hat = [c[cb[f"xdd_hat{i + 1}"]] for i in range(ctrl.n)]
    x = Arm(ctrl.arm_params).fk(X[b["arm"]][:2])
    wblocks = [s for k, s in b.items() if k[0] in "wv"]
    dw = float(np.sqrt(sum(np.sum((X[s] - X0[s]) ** 2) for s in wblocks)))
    fixed = ("weight directions orthogonal to the activations (structurally neutral) and "
             "the split between the modules' estimates xdd_hat_1 - xdd_hat_2 (a neutral "
             "family of equilibria)")
    if problem.frozen:
        fixed += f"; frozen blocks {list(problem.frozen)}"
    info = EquilibriumInfo(rmax, tuple(names), fixed, X[b["lambda"]].tolist(),
                           X[b["sigma2"]].tolist(),
                           float(np.linalg.norm(np.asarray(x).ravel() - problem.home)),
                           [float(np.linalg.norm(e)) for e in xdd_hat], dw)
    return X, info


def _on_simplex(lam, tol=1e-9):
    lam = np.asarray(lam, float)
    return bool(np.all(lam >= 0) and abs(lam.sum() - 1) <= tol)


def _staged(problem, X0, groups, tol, max_iter, lam_ref=None):
    """The stages of :func:`at_rest_equilibrium`; a ``groups["lambda"]`` of ``None``
    columns is solved in log-odds from ``lam_ref`` (:func:`_projected_newton`)."""
    lay = problem.layout
    lam_idx = np.arange(lay.size)[lay.blocks["lambda"]]
    log_odds = "lambda" in groups and groups["lambda"][0] is None
    stages = [("arm", "w"), ("v",), ("sigma2",), ("lambda", "z"), tuple(groups)]
    X = X0.copy()
    for stage in stages:
        use = [k for k in stage if k in groups]
        if not use:
            continue
        lin = [k for k in use if not (k == "lambda" and log_odds)]
        P = (np.column_stack([groups[k][0] for k in lin]) if lin
             else np.zeros((lay.size, 0)))
        if log_odds and "lambda" in use:
            X = _projected_newton(problem, X, P, tol, max_iter, lam_idx, lam_ref)
        else:
            X = X + P @ _projected_newton(problem, X, P, tol, max_iter)
    return X


def _projected_newton(problem, X0, P, tol, max_iter, lam_idx=None, lam_ref=None):
    """Newton on ``P^T F(X0 + P z) = 0`` for ``z`` (columns of P orthonormal per group;
    returns ``z``) or, with ``lam_idx``, also on the rates of the N - 1 log-odds
    ``log(lambda_i / lambda_N)`` (returns ``X(z)`` at the solution).

    ``X(z) = X0 + P z_lin`` with, for ``lam_idx``, lambda replaced by
    ``softmax(log lambda0 + [a, 0])`` (``a``: the last N - 1 unknowns), so that lambda
    stays on the simplex whatever Newton does (the strategies' lambda rates are tangent
    to the simplex on it, so the N - 1 log-odds rates vanish exactly where every lambda
    row does; the rows themselves are checked with the residual). Newton starts from
    ``lam_ref`` (the lambda the equilibrium is sought near; ``X0``'s by default), then
    from log-odds moved by 5, 10, 20 each way, then from ``X0``'s lambda: with several
    equilibria (the gating can be bistable) the first found from the start nearest
    ``lam_ref``."""
    nlin = P.shape[1]
    na = 0 if lam_idx is None else len(lam_idx) - 1
    zsym = ca.MX.sym("z", nlin + na)
    syms = [ca.MX.sym(problem.F.name_in(i), problem.F.sparsity_in(i))
            for i in range(1, problem.F.n_in())]
    Xs = ca.DM(X0) + (ca.mtimes(ca.DM(P), zsym[:nlin]) if nlin else 0)
    if na:
        lam0 = np.asarray(X0[lam_idx], float)
        v = ca.DM(np.log(lam0)) + ca.vertcat(zsym[nlin:], 0)
        w = ca.exp(v - ca.mmax(v))
        sel = np.zeros((X0.size, lam_idx.size))
        sel[lam_idx, np.arange(lam_idx.size)] = 1.0
        Xs = Xs + ca.mtimes(ca.DM(sel), w / ca.sum1(w) - ca.DM(lam0))
    Fx = problem.F(Xs, *syms)
    res = ca.mtimes(ca.DM(P.T), Fx) if nlin else ca.MX(0, 1)
    if na:  # d/dt log(lambda_i / lambda_N): the lambda rows in the log-odds unknowns
        lam = Xs[[int(i) for i in lam_idx]]
        dlog = Fx[[int(i) for i in lam_idx]] / lam
        res = ca.vertcat(res, dlog[:na] - dlog[na])
    G = ca.Function("projected_rate", [zsym, *syms], [res])
    if not na:  # the linear form: the step z (X0 + P z), as Newton always did
        return st.find_equilibrium(G, np.zeros(nlin), *problem.args, tol=tol,
                                   residual_tol=np.inf, max_iter=max_iter,
                                   linear_solver="csparse")
    if na:  # from the reference lambda, then from log-odds moved by 5, 10, 20 each way
        ref = (np.zeros(na) if lam_ref is None else
               np.log(np.asarray(lam_ref, float)[:-1] / lam_ref[-1])
               - np.log(lam0[:-1] / lam0[-1]))
        starts = [ref + d for d in (0.0, 5.0, -5.0, 10.0, -10.0, 20.0, -20.0)]
        starts += [np.zeros(na)] if np.any(ref != 0) else []
        z = _damped_newton(G, nlin + na, problem.args, tol, max_iter, starts)
    return np.asarray(ca.Function("embed", [zsym], [Xs])(z), float).ravel()


#: Largest change of a log-odds of lambda per Newton step of the at-rest solve.
MAX_LOG_ODDS_STEP = 2.0


def _damped_newton(G, n, args, tol, max_iter, starts):
    """Newton on the small system ``G(z, *args) = 0`` with backtracking on ``|G|`` (the
    log-odds of lambda, the last unknowns, make the rates exponential in them, where a
    full step can overshoot into overflow, or jump to another equilibrium: a step moves
    them by at most :data:`MAX_LOG_ODDS_STEP`), from each of ``starts`` in turn (the
    last unknowns' values, the others 0): the first root found (``|G|`` can have a local
    minimum between a start and the root). A start that stalls below
    1e-6 (the rounding floor of an ill-conditioned step) is accepted; every row of F is
    checked afterwards."""
    na = len(starts[0])
    z_ = ca.MX.sym("z", n)
    syms = [ca.MX.sym(G.name_in(i), G.sparsity_in(i)) for i in range(1, G.n_in())]
    g = G(z_, *syms)
    GJ = ca.Function("projected_rate_jac", [z_, *syms], [g, ca.jacobian(g, z_)])

    def at(z):
        r, J = GJ(z, *args)
        return np.asarray(r, float).ravel(), np.asarray(J, float)

    def solve(z):
        r, J = at(z)
        for _ in range(int(max_iter)):
            norm = float(np.linalg.norm(r))
            if not np.isfinite(norm):
                return None, np.inf
            if np.abs(r).max() < tol:
                return z, 0.0
            dz = np.linalg.lstsq(J, -r, rcond=None)[0]
            big = float(np.abs(dz[n - na:]).max())
            if big > MAX_LOG_ODDS_STEP:  # stay local: no jump to another equilibrium
                dz *= MAX_LOG_ODDS_STEP / big
            t = 1.0
            while t > 1e-6:
                zn = z + t * dz
                rn, Jn = at(zn)
                if np.all(np.isfinite(rn)) and np.linalg.norm(rn) < (1 - 1e-4 * t) * norm:
                    break
                t *= 0.5
            else:  # no decrease: at the rounding floor (the residual check decides)
                small = float(np.abs(r).max())
                return (z, small) if small < 1e-6 else (None, small)
            z, r, J = zn, rn, Jn
        return None, float(np.abs(r).max())

    best = np.inf
    for start in starts:
        start = np.asarray(start, float)
        z0 = np.zeros(n)
        z0[n - start.size:] = start
        z, res = solve(z0)
        if z is not None:
            return z
        best = min(best, res)
    raise st.EquilibriumError(f"damped Newton for {G.name()} (lambda on the simplex) did "
                              f"not converge from any start: smallest max |G| = "
                              f"{best:.3g} > tol={tol} (max_iter={max_iter})")


def own_errors(ctrl):
    """Whether ``ctrl``'s forward models learn from their own errors (the strategy's
    ``fd_error``, else the controller's), not the blended one of (5.10)."""
    return (ctrl.strategy.fd_error or ctrl.params.fd_error) == "own"


def _check_simplex(name, lam, strict):
    """``EquilibriumError`` unless ``lam`` is on the simplex (>= 0, or > 0 when it is
    solved for: its log-odds must exist; sum 1 within 1e-9)."""
    lam = np.asarray(lam, float)
    low = bool(np.all(lam > 0)) if strict else bool(np.all(lam >= 0))
    if not (low and abs(lam.sum() - 1) <= 1e-9):
        raise st.EquilibriumError(
            f"{name} = {lam.tolist()} is off the simplex (each "
            f"{'> 0' if strict else '>= 0'}, sum 1 within 1e-9; sum {lam.sum():.12g})")


def _check_accumulators(problem, X0):
    """``EquilibriumError`` (one line) when an entry of the strategy's state ``z`` that
    is solved for has a rate that does not depend on ``z`` and is not zero at ``X0``: an
    accumulator (e.g. the consolidating strategies' competent-use integral,
    ``dz_i/dt = lambda_i c_i``), which grows without bound at rest."""
    lay = problem.layout
    sl = lay.blocks.get("z")
    if "z" in problem.frozen or sl is None or sl.stop == sl.start:
        return
    idx = np.arange(lay.size)[sl]
    A = st.jvp(problem.F, X0, *problem.args)
    rate = problem.rate(X0)[idx]
    dzz = np.column_stack([(A @ _unit(lay.size, i))[idx] for i in idx])
    bad = [k for k in range(idx.size) if not np.any(dzz[k]) and rate[k] != 0]
    if bad:
        name = problem.ctrl.strategy.name
        raise st.EquilibriumError(
            f"the {name} strategy's state z{bad} has no equilibrium at rest: its rate "
            f"[{', '.join(f'{v:.3g}' for v in rate[bad])}] does not depend on z (it accumulates "
            "without bound); hold it: at_rest_spectrum(ctrl, freeze=('z',)) keeps the "
            "controller's values, freeze={'z': [...]} given ones")
