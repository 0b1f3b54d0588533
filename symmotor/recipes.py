"""The thesis's set-ups as public recipes: sizes, step-size readings, kinematic nets, task
modules, task protocols and task controllers.

Every reproduce section, the benchmark, the analysis scripts and the notebooks build their
controllers from these functions, so a set-up is written once and a user starts from the
same one.

Recipe
------
1. ``ik = controller_ik("out/models")`` trains (about a minute, once) or loads the 7x7
   inverse kinematic net on :data:`CONTROLLER_WORKSPACE`.
2. ``ctrl = task_controller([empty_module(*sizes())], ik, lam=[1.0], sig2=[1.0],
   strategy="fixed")`` is the one-module controller of tasks 1 and 2.
3. ``train(ctrl, thesis_task("task1"), checkpoint="out/checkpoints")`` is task 1;
   :func:`single_module_task` does 2-3 and returns the trained controller.
4. ``ctrl = task3_controller(ik, seed, "pooled", checkpoint="out/checkpoints")`` is task
   3's start (task 1's module beside an empty one) under a gating strategy;
   :func:`two_module_task` also starts task 4.
5. ``ctrl = pool_task(ik, seed, spares=3, checkpoint="out/checkpoints")`` is task 1's
   module beside three empty spares, for several new contexts; the single-module
   reference of another field is :func:`single_module_reference`.

:func:`random_pair` (two small modules with seeded random weights) is the set-up of the
examples and tests of the two-module analyses.

Examples
--------
>>> sizes()
Sizes(fd_nodes=4, id_nodes=3)
>>> sizes(quick=True).fd_nodes
3
>>> b = thesis_task("task2", seed=5)
>>> b.field, b.reaches, b.seed
({'b_c': 40.0}, 650, 6)
>>> ALPHA.tasks_fd, ALPHA.thesis_fd
(0.02, 0.2)
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from symmotor.control.controller import Controller, ControllerParams, Module
from symmotor.control.gating import DEFAULT_STRATEGY, get_strategy
from symmotor.control.protocol import Block
from symmotor.control.training import train
from symmotor.model.arm import Arm
from symmotor.model.params import TargetParams
from symmotor.networks.dynamics import fd_grid, id_grid
from symmotor.networks.kinematics import KinematicParams, load_or_train
from symmotor.networks.rbf import RBFNet

__all__ = ["Sizes", "sizes", "AlphaReadings", "ALPHA", "CONTROLLER_WORKSPACE",
           "THESIS_TASKS", "empty_module", "random_modules", "random_pair",
           "controller_kinematics", "controller_ik", "task_controller", "task_params",
           "thesis_task",
           "single_module_task", "two_module_task", "task3_controller", "home_loop_limit",
           "TunedSteps", "tune_step_sizes", "single_module_reference", "pool_task"]


@dataclass(frozen=True)
class Sizes:
    """Network sizes: centres per input of the forward (``fd_nodes`` ** 6 nodes) and
    inverse (``id_nodes`` ** 6) dynamic nets."""

    fd_nodes: int = 4
    id_nodes: int = 3

    def __iter__(self):
        return iter((self.fd_nodes, self.id_nodes))


def sizes(quick=False):
    """Thesis sizes (4096-node forward, 729-node inverse nets), or 729 / 729 for quick
    runs."""
    return Sizes(3, 3) if quick else Sizes(4, 3)


@dataclass(frozen=True)
class AlphaReadings:
    """How the thesis's step sizes are read.

    Parameters
    ----------
    thesis_fd : float
        The printed forward-model step (0.2). With sigma^2/delta = 1 (||g||^2 ~ 3.8 for a
        4096-node net) one update then removes ~76 % of the error: the net tracks the
        acceleration instead of modelling it (task 1 reports it beside ``tasks_fd``).
    tasks_fd : float
        The forward-model step the tasks use (0.02), which generalises.
    thesis_id : float
        The inverse-model step of the tasks (0.01, as printed).
    preliminary_id : float
        The printed step of the preliminary inverse-model run (0.1), beyond the
        linearised 5 ms loop's limit (:func:`home_loop_limit`).
    """

    thesis_fd: float = 0.2
    tasks_fd: float = 0.02
    thesis_id: float = 0.01
    preliminary_id: float = 0.1


#: The step-size readings used throughout.
ALPHA = AlphaReadings()

#: Hand region the controller's kinematic nets are trained on [m]: the workspace of
#: section 7.3 widened by 2 cm below and 1 cm at the sides and top, within reach. Trained
#: on the thesis's workspace only, the 7x7 inverse net extrapolates below y ~ 0.13 m with
#: a Jacobian of the wrong sign (eigenvalue ~ -2 of d psi_k/dx (dL^-1/dx)^-1 at (0, 0.12)),
#: so the feedback error (7.7) pushes a hand that overshoots target 5 (y = 0.15) further
#: out and the curl-field task runs away. The kinematics section keeps the thesis's region.
CONTROLLER_WORKSPACE = ((-0.22, 0.12), (0.22, 0.56))

#: The thesis's tasks (section 7.5): field values, reaches, seed offset from the run's seed.
THESIS_TASKS = {
    "task1": ({"b_c": 0.0}, 650, 0),
    "task2": ({"b_c": 40.0}, 650, 1),
    "task3": ({"b_c": 40.0}, 500, 2),
    "task3_nudged": ({"b_c": 40.0}, 500, 2),
    "task4": ({"b_c": 20.0}, 200, 2),
}


def empty_module(fd_nodes=4, id_nodes=3, name=""):
    """An empty module (zero weights, section 7.4): a forward net on D_fd with
    ``fd_nodes`` centres per input (4 -> 4096 nodes), an inverse net on D_id (3 -> 729)."""
    return Module(RBFNet(fd_grid(fd_nodes), 2, name=f"fd{name}"),
                  RBFNet(id_grid(id_nodes), 2, name=f"id{name}"))


def random_modules(n=2, fd_nodes=2, id_nodes=2, seed=0, fd_scale=0.05, id_scale=0.01,
                   same=False):
    """``n`` modules of :func:`empty_module` (named ``"0"``, ``"1"``, ...) with seeded
    random weights, for examples and tests that need modules which predict differently.

    The weights are drawn from ``numpy.random.default_rng(seed)`` module by module: the
    forward net's ``fd_scale * N(0, 1)``, then the inverse net's ``id_scale * N(0, 1)``; a
    scale of 0 leaves those weights at zero and draws nothing for them.

    Parameters
    ----------
    n : int
        Number of modules (>= 1).
    fd_nodes, id_nodes : int
        Centres per input of the forward and inverse nets (2: 64 nodes each).
    seed : int
        Seed of the generator.
    fd_scale, id_scale : float
        Standard deviations of the forward and inverse weights (>= 0).
    same : bool
        Every module with the first module's weights (the same command for every lambda,
        the same errors).

    Returns
    -------
    list of Module

    Raises
    ------
    ValueError
        For ``n`` < 1 or a negative or non-finite scale.

    Examples
    --------
    >>> mods = random_modules(2, seed=0)
    >>> [m.fd.name for m in mods], mods[0].fd.W.shape
    (['fd0', 'fd1'], (2, 64))
    >>> bool(np.all(mods[0].fd.W != mods[1].fd.W))
    True
    >>> twins = random_modules(2, id_scale=0.0, same=True)
    >>> bool(np.all(twins[0].fd.W == twins[1].fd.W)), float(np.abs(twins[1].id.W).max())
    (True, 0.0)
    """
    if int(n) != n or n < 1:
        raise ValueError(f"random_modules: n must be an integer >= 1, got {n!r}")
    for key, v in (("fd_scale", fd_scale), ("id_scale", id_scale)):
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"random_modules: {key} must be finite and >= 0, got {v!r}")
    rng = np.random.default_rng(seed)
    mods = [empty_module(fd_nodes, id_nodes, name=str(i)) for i in range(int(n))]
    for m in mods[:1] if same else mods:
        if fd_scale:
            m.fd.W = fd_scale * rng.standard_normal(m.fd.W.shape)
        if id_scale:
            m.id.W = id_scale * rng.standard_normal(m.id.W.shape)
    for m in mods[1:] if same else ():
        m.fd.W, m.id.W = mods[0].fd.W.copy(), mods[0].id.W.copy()
    return mods


def random_pair(strategy=DEFAULT_STRATEGY, lam=(0.5, 0.5), sig2=(0.3, 0.72), seed=0,
                fd_nodes=2, id_nodes=2, fd_scale=0.05, id_scale=0.01, same=False, **kwargs):
    """A controller of two :func:`random_modules` (seeded small random weights): the
    smallest set-up on which every analysis of the two-module controller runs in seconds.

    Parameters
    ----------
    strategy : str or Strategy
        The gating strategy (:data:`~symmotor.control.gating.DEFAULT_STRATEGY` by
        default).
    lam, sig2 : sequence of float
        Initial responsibilities and filtered variances of the two modules (sigma^2 of
        tasks 1 and 2 of the thesis by default).
    seed, fd_nodes, id_nodes, fd_scale, id_scale, same
        Those of :func:`random_modules`.
    **kwargs
        Passed to :class:`~symmotor.control.controller.Controller` (e.g. ``move``,
        ``plant``, ``params``, ``ik``).

    Returns
    -------
    Controller

    Examples
    --------
    >>> ctrl = random_pair()
    >>> ctrl.n, ctrl.lam.tolist(), ctrl.sig2.tolist(), ctrl.strategy.name
    (2, [0.5, 0.5], [0.3, 0.72], 'softmax')
    >>> float(random_pair(seed=1).modules[0].fd.W[0, 0]) != float(ctrl.modules[0].fd.W[0, 0])
    True
    """
    mods = random_modules(2, fd_nodes, id_nodes, seed, fd_scale, id_scale, same)
    return Controller(mods, lam=list(lam), sig2=list(sig2), strategy=strategy, **kwargs)


def controller_kinematics(models_dir, seed=0, quick=False, progress=None):
    """The learned kinematic nets (section 7.3) the controller uses, trained on
    :data:`CONTROLLER_WORKSPACE` or loaded from ``models_dir/controller``.

    Returns
    -------
    symmotor.networks.kinematics.KinematicModels
        ``(fk, ik, info)``.
    """
    kp = KinematicParams(seed=seed, workspace_lower=CONTROLLER_WORKSPACE[0],
                         workspace_upper=CONTROLLER_WORKSPACE[1])
    return load_or_train(Path(models_dir) / "controller", kp, quick=quick, progress=progress)


def controller_ik(models_dir, seed=0, quick=False, progress=None):
    """The inverse kinematic net psi_k of :func:`controller_kinematics`."""
    return controller_kinematics(models_dir, seed, quick, progress).ik


def task_controller(modules, ik, lam, sig2, strategy=DEFAULT_STRATEGY,
                    alpha_fd=ALPHA.tasks_fd, params=None, **kwargs):
    """A controller of the tasks: the learned ``ik``, ``alpha_fd`` (the tasks' reading by
    default), the gating ``strategy`` (:data:`~symmotor.control.gating.DEFAULT_STRATEGY` by
    default) and the thesis's other constants; ``params`` (a
    :class:`~symmotor.control.controller.ControllerParams`, e.g. other step sizes) replaces
    all the learning constants, ``alpha_fd`` included; ``kwargs`` go to
    :class:`~symmotor.control.controller.Controller` (e.g. ``plant``)."""
    if params is None:
        params = ControllerParams(alpha_fd=alpha_fd)
    elif alpha_fd != ALPHA.tasks_fd:
        raise ValueError(f"task_controller: give alpha_fd={alpha_fd!r} inside params, not "
                         f"beside it")
    return Controller(modules, ik=ik, params=params, strategy=strategy, lam=lam, sig2=sig2,
                      **kwargs)


def thesis_task(task, seed=0, quick=False, **changes):
    """The block of ``task`` (:data:`THESIS_TASKS`): its field, reaches in random sets of
    eight, every fourth set recorded; ``quick`` shrinks it to two sets, each recorded.
    ``changes`` replace Block fields (e.g. ``name="task3_bayes", cue=1.0``)."""
    if task not in THESIS_TASKS:
        raise ValueError(f"unknown task {task!r}; tasks: {sorted(THESIS_TASKS)}")
    field, reaches, offset = THESIS_TASKS[task]
    block = Block(task, reaches=16 if quick else reaches, field=dict(field),
                  seed=seed + offset, record_every=1 if quick else 4)
    return replace(block, **changes)


def task_params(alpha_fd=ALPHA.tasks_fd, id_velocity="measured"):
    """The tasks' learning constants: the thesis's, with the tasks' ``alpha_fd`` and the
    inverse nets' velocity input ``id_velocity``
    (:class:`~symmotor.control.controller.ControllerParams`).

    Examples
    --------
    >>> task_params() == ControllerParams(alpha_fd=ALPHA.tasks_fd)
    True
    >>> task_params(id_velocity="desired").id_velocity
    'desired'
    """
    return ControllerParams(alpha_fd=alpha_fd, id_velocity=id_velocity)


def single_module_task(name, ik, seed=0, quick=False, checkpoint=None, progress=None,
                       id_velocity="measured"):
    """Task 1 or 2: one empty module (fixed lambda = 1) trained on :func:`thesis_task`;
    ``id_velocity`` is the inverse nets' velocity input (:func:`task_params`).

    Returns
    -------
    ctrl : Controller
    history : dict
    """
    if name not in ("task1", "task2"):
        raise ValueError(f"single_module_task runs task1 or task2, got {name!r}")
    return _train_single(thesis_task(name, seed, quick), ik, quick, checkpoint, progress,
                         id_velocity)


def two_module_task(ik, lam0, seed=0, quick=False, second_from_task2=False,
                    strategy="softmax", checkpoint=None, progress=None,
                    id_velocity="measured"):
    """The start of tasks 3 and 4 (section 7.5.2): module 1 from task 1 and module 2 from
    task 2 (or empty, sigma^2 = 10), responsibilities ``lam0``.

    Tasks 1 and 2 are trained by :func:`single_module_task` (or loaded from their finished
    checkpoints in ``checkpoint``), each with its own copy of ``ik``. The gating is the
    thesis's soft-max unless ``strategy`` says otherwise: the thesis ran tasks 3 and 4 with
    it, so it is named here rather than taken from
    :data:`~symmotor.control.gating.DEFAULT_STRATEGY`. The strategy's state starts from
    the competent use the trained modules recorded
    (:meth:`~symmotor.control.gating.Strategy.initial_state`).

    Parameters
    ----------
    ik : RBFNet
        The inverse kinematic net (:func:`controller_ik`).
    lam0 : sequence of float
        The two initial responsibilities.
    seed : int
        The run's seed (each task adds its offset, :data:`THESIS_TASKS`).
    quick : bool
        Quick sizes and blocks (:func:`sizes`, :func:`thesis_task`).
    second_from_task2 : bool
        Module 2 from task 2 (task 4) instead of an empty one (task 3).
    strategy : str or Strategy
        The gating strategy (a name or an instance, e.g. with changed constants).
    checkpoint : path, optional
        The checkpoint folder of tasks 1 and 2.
    progress : callable, optional
        Progress callback of :func:`~symmotor.control.training.train`.
    id_velocity : {"measured", "desired"}
        The inverse nets' velocity input of tasks 1, 2 and the pair (:func:`task_params`).

    Returns
    -------
    Controller

    Examples
    --------
    Task 4's start, quick (tasks 1 and 2 train in a few seconds):

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     ctrl = two_module_task(controller_ik(tmp, quick=True), [0.9, 0.1], quick=True,
    ...                            second_from_task2=True, checkpoint=tmp)
    >>> ctrl.lam.tolist(), ctrl.strategy.name, bool(ctrl.sig2[1] != 10.0)
    ([0.9, 0.1], 'softmax', True)
    """
    m1, s1, use = _task1_start(ik, seed, quick, checkpoint, progress, id_velocity)
    use = [use]
    if second_from_task2:
        c2 = single_module_task("task2", copy.deepcopy(ik), seed, quick,
                                checkpoint=checkpoint, progress=progress,
                                id_velocity=id_velocity)[0]
        m2, s2 = copy.deepcopy(c2.modules[0]), float(c2.sig2[0])
        use.append(float(c2.z[0]))
    else:
        m2, s2 = empty_module(*sizes(quick)), 10.0
    strategy = get_strategy(strategy)
    ctrl = task_controller([m1, m2], ik, lam0, [s1, s2], strategy,
                           params=task_params(id_velocity=id_velocity))
    ctrl.z = strategy.initial_state(2, use=use)
    return ctrl


def task3_controller(ik, seed=0, strategy="softmax", quick=False, checkpoint=None,
                     progress=None, id_velocity="measured"):
    """Task 3's start (section 7.5.2): the task-1 module and an empty module of variance
    10, lambda(0) = [.9, .1], gated by ``strategy`` (:func:`two_module_task`).

    Train it on ``thesis_task("task3", seed, quick, cue=1.0)`` (the cue marks the curl
    field for the cued strategy).

    Parameters
    ----------
    ik : RBFNet
        The inverse kinematic net (:func:`controller_ik`).
    seed : int
        The run's seed.
    strategy : str or Strategy
        The gating strategy (default the thesis's soft-max).
    quick : bool
        Quick sizes and blocks.
    checkpoint : path, optional
        The checkpoint folder of task 1 (trained there once, then loaded).
    progress : callable, optional
        Progress callback of :func:`~symmotor.control.training.train`.
    id_velocity : {"measured", "desired"}
        The inverse nets' velocity input (:func:`task_params`), of task 1 and of the pair.

    Returns
    -------
    Controller

    Examples
    --------
    A consolidating pair credits module 1 with its task-1 use and the new module with none
    (quick: task 1 trains in a few seconds):

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     ctrl = task3_controller(controller_ik(tmp, quick=True), strategy="consolidating",
    ...                             quick=True, checkpoint=tmp)
    >>> bool(ctrl.z[0] > 0), float(ctrl.z[1]), float(ctrl.sig2[1]), ctrl.lam.tolist()
    (True, 0.0, 10.0, [0.9, 0.1])
    >>> hist = train(ctrl, thesis_task("task3", quick=True, cue=1.0, reaches=8))
    >>> len(hist["lambda_history"])
    1
    """
    return two_module_task(ik, [0.9, 0.1], seed, quick, False, strategy, checkpoint,
                           progress, id_velocity)


def home_loop_limit(b_c=0.0, id_nodes=3):
    """The feedback-error step-size limit of the linearised 5 ms loop at home
    (:func:`symmotor.analysis.armlinear.feedback_error_step_limit`) for an inverse net
    of ``id_nodes`` centres per input."""
    from symmotor.analysis.armlinear import feedback_error_step_limit
    home = np.array(TargetParams().center)
    g = np.asarray(empty_module(2, id_nodes).id.activation_function(np.r_[home, 0, 0, home]))
    return feedback_error_step_limit(float(g.ravel() @ g.ravel()),
                                     posture_q=Arm().ik(home), field={"b_c": b_c})


@dataclass(frozen=True)
class TunedSteps:
    """What :func:`tune_step_sizes` chose, and why.

    Attributes
    ----------
    params : ControllerParams
        The controller's constants with the chosen ``alpha_id`` and ``alpha_fd``.
    trials : list of dict
        Per ``alpha_id`` tried, largest first: ``alpha_id``, ``learns`` and per learning
        block ``first_mm`` / ``last_mm`` (mean RMS error of its first and last quarter of
        reaches) and ``warnings`` (the kinds of :class:`TrainingWarning` it raised).
    """

    params: ControllerParams
    trials: list


def tune_step_sizes(ctrl, protocol, margin=0.5, halvings=5):
    """Step sizes that make ``ctrl`` learn ``protocol``: the largest ``alpha_id`` at
    which a trial run learns.

    The start is :func:`symmotor.analysis.armlinear.propose_step_sizes` over the reaches'
    end points and every block's field (the feedback-error loop limit at rest, times
    ``margin``, and its forward step); ``alpha_id`` is then halved until a trial run on a
    copy of ``ctrl`` learns: in every learning block the mean error of the last quarter
    of its reaches is below that of the first quarter, and no
    :class:`~symmotor.control.training.TrainingWarning` is raised. The limit at rest does
    not see an instability of the learned loop along the reaches (through the inverse
    nets' hand-velocity input, :func:`symmotor.analysis.reach.reach_stability`); the trial
    runs do. ``ctrl`` is left unchanged.

    Parameters
    ----------
    ctrl : Controller
        The controller to be trained (its present state is the trials' start).
    protocol : Protocol or Block
        The schedule the step sizes are for.
    margin : float
        Fraction of the loop limit to start from, in (0, 1].
    halvings : int
        At most this many halvings after the start.

    Returns
    -------
    TunedSteps

    Raises
    ------
    ValueError
        When no ``alpha_id`` down to ``start / 2**halvings`` learns (the trials name the
        errors).
    """
    import warnings

    from symmotor.analysis.armlinear import propose_step_sizes
    from symmotor.control.protocol import Protocol
    from symmotor.control.training import TrainingWarning
    blocks = (protocol,) if isinstance(protocol, Block) else \
        Protocol(getattr(protocol, "blocks", protocol)).blocks
    points = np.unique(np.vstack([np.vstack(b.pairs()) for b in blocks]), axis=0)
    proposals = [propose_step_sizes(ctrl, points, field=b.field, margin=margin)
                 for b in blocks]
    alpha_id = min(p.alpha_id for p in proposals)
    alpha_fd = min(p.alpha_fd for p in proposals)
    trials = []
    for _ in range(int(halvings) + 1):
        params = replace(ctrl.params, alpha_id=alpha_id, alpha_fd=alpha_fd)
        trial = ctrl.replace(params=params)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TrainingWarning)   # recorded in the history
            hist = train(trial, blocks)
        kinds = sorted({w["kind"] for h in hist for w in h.get("warnings", [])})
        row = {"alpha_id": alpha_id, "warnings": kinds, "blocks": []}
        learns = not kinds
        for b, h in zip(blocks, hist):
            if not b.learn:
                continue
            rms = np.asarray(h["trials"]["rms_mm"], float)
            q = max(len(rms) // 4, 1)
            first, last = float(rms[:q].mean()), float(rms[-q:].mean())
            row["blocks"].append({"block": b.name, "first_mm": first, "last_mm": last})
            learns = learns and last < first
        row["learns"] = bool(learns)
        trials.append(row)
        if learns:
            return TunedSteps(params, trials)
        alpha_id /= 2
    raise ValueError(f"tune_step_sizes: no alpha_id down to {2 * alpha_id:.3g} learns "
                     f"this protocol: {trials}")


def _train_single(block, ik, quick, checkpoint, progress, id_velocity="measured"):
    """One empty module (fixed lambda = 1, sigma^2 = 1) trained on ``block``: the
    single-module tasks' code path. Returns ``(ctrl, history)``."""
    ctrl = task_controller([empty_module(*sizes(quick))], ik, [1.0], [1.0], "fixed",
                           params=task_params(id_velocity=id_velocity))
    hist = train(ctrl, block, checkpoint=checkpoint, progress=progress)
    return ctrl, hist


def _task1_start(ik, seed, quick, checkpoint, progress, id_velocity="measured"):
    """Task 1's trained module as the first module of a multi-module start: ``(module,
    sigma^2, use)``, a copy of the module, its variance and its competent use ``z``
    (:func:`single_module_task`, trained with its own copy of ``ik`` or loaded)."""
    c1 = single_module_task("task1", copy.deepcopy(ik), seed, quick, checkpoint=checkpoint,
                            progress=progress, id_velocity=id_velocity)[0]
    return copy.deepcopy(c1.modules[0]), float(c1.sig2[0]), float(c1.z[0])


def single_module_reference(field, ik, seed=0, quick=False, checkpoint=None, progress=None):
    """An empty module trained alone in ``field`` on task 2's schedule: the single-module
    reference of a context that tasks 1 and 2 do not cover (e.g. the curl field of
    -40 N s/m).

    The block is :func:`thesis_task` ``("task2", seed, quick)`` (650 reaches in random sets
    of eight from ``seed + 1``; quick: 16) with ``field`` instead of task 2's, named
    ``single_<key><value>`` (``single_b_c-40``), trained as :func:`single_module_task`
    trains (one module, fixed lambda = 1, checkpointed in ``checkpoint``). With
    ``{"b_c": 40.0}`` it trains task 2's numbers under another name.

    Parameters
    ----------
    field : dict
        Field parameter values, e.g. ``{"b_c": -40.0}``.
    ik : RBFNet
        The inverse kinematic net (:func:`controller_ik`).
    seed : int
        The run's seed.
    quick : bool
        Quick sizes and block.
    checkpoint : path, optional
        Checkpoint folder (trained there once, then loaded).
    progress : callable, optional
        Progress callback of :func:`~symmotor.control.training.train`.

    Returns
    -------
    ctrl : Controller
    history : dict

    Raises
    ------
    ValueError
        For a ``field`` that is not a non-empty dict.

    Examples
    --------
    The reference of the curl field of -40 N s/m, quick (a few seconds), checkpointed
    under its own name:

    >>> import tempfile
    >>> from pathlib import Path
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     ctrl, hist = single_module_reference({"b_c": -40.0},
    ...                                          controller_ik(tmp, quick=True), quick=True,
    ...                                          checkpoint=tmp)
    ...     files = sorted(p.name.rsplit("-", 1)[0] for p in Path(tmp).glob("single_*.npz"))
    >>> files, hist["sets_done"], ctrl.strategy.name
    (['single_b_c-40'], 2, 'fixed')
    """
    if not isinstance(field, dict) or not field:
        raise ValueError(f"single_module_reference: field must be a non-empty dict of "
                         f"field values, got {field!r}")
    name = "single_" + "_".join(f"{k}{float(v):+g}" for k, v in sorted(field.items()))
    block = thesis_task("task2", seed, quick, field=dict(field), name=name)
    return _train_single(block, ik, quick, checkpoint, progress)


def pool_task(ik, seed=0, quick=False, spares=3, strategy="contextual", checkpoint=None,
              progress=None, lam0=None, spare="empty", id_velocity="measured"):
    """A pool of modules: task 1's module beside ``spares`` spare ones, to meet several new
    contexts.

    Module 1 is task 1's (trained by :func:`single_module_task` or loaded from its finished
    checkpoint, as in :func:`two_module_task`), the spares are :func:`empty_module` s of
    the run's sizes (``spare="empty"``) or copies of module 1 (``spare="task1"``: a new
    context's memory starts from the baseline, COIN's prior state), all with task 3's
    initial variance of an empty module (sigma^2 = 10). The
    strategy's state starts from module 1's recorded competent use and none for the spares
    (:meth:`~symmotor.control.gating.Strategy.initial_state`).

    Parameters
    ----------
    ik : RBFNet
        The inverse kinematic net (:func:`controller_ik`).
    seed : int
        The run's seed.
    quick : bool
        Quick sizes (:func:`sizes`) and task 1's quick block.
    spares : int
        Number of empty modules (>= 1); the controller has ``spares + 1``.
    strategy : str or Strategy
        The gating strategy (a name or an instance).
    checkpoint : path, optional
        The checkpoint folder of task 1.
    progress : callable, optional
        Progress callback of :func:`~symmotor.control.training.train`.
    lam0 : sequence of float, optional
        Initial responsibilities on the simplex (``spares + 1`` entries >= 0 summing to 1);
        default ``[0.9, 0.1, 0, ..., 0]`` (task 3's start, the first spare in the place
        of task 3's empty module).
    spare : {"empty", "task1"}
        What the spare modules start from.
    id_velocity : {"measured", "desired"}
        The inverse nets' velocity input (:func:`task_params`), of task 1 and of the pool.

    Returns
    -------
    Controller

    Raises
    ------
    ValueError
        For ``spares`` < 1, ``lam0`` of the wrong length or off the simplex, or an unknown
        ``spare`` (checked before anything trains).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     ctrl = pool_task(controller_ik(tmp, quick=True), quick=True, checkpoint=tmp)
    >>> ctrl.n, ctrl.lam.tolist(), ctrl.sig2[1:].tolist(), ctrl.strategy.name
    (4, [0.9, 0.1, 0.0, 0.0], [10.0, 10.0, 10.0], 'contextual')
    >>> bool(ctrl.z[0] > 0), ctrl.z[1:4].tolist()   # module 1's competent use, none after
    (True, [0.0, 0.0, 0.0])
    >>> pool_task(None, spares=2, lam0=[0.5, 0.5])
    Traceback (most recent call last):
    ...
    ValueError: pool_task: lam0 must hold 3 responsibilities (module 1 and 2 spares), got [0.5, 0.5]
    """
    if isinstance(spares, bool) or int(spares) != spares or spares < 1:
        raise ValueError(f"pool_task: spares must be an integer >= 1, got {spares!r}")
    if spare not in ("empty", "task1"):
        raise ValueError(f"pool_task: spare must be 'empty' or 'task1', got {spare!r}")
    n = int(spares) + 1
    lam = np.r_[0.9, 0.1, np.zeros(n - 2)] if lam0 is None else None
    if lam is None:
        try:
            lam = np.asarray(lam0, float)
        except (TypeError, ValueError):
            lam = np.full(0, np.nan)
        if lam.shape != (n,):
            raise ValueError(f"pool_task: lam0 must hold {n} responsibilities (module 1 and "
                             f"{n - 1} spares), got {lam0!r}")
        if not (np.all(np.isfinite(lam)) and np.all(lam >= 0) and abs(lam.sum() - 1) <= 1e-9):
            raise ValueError(f"pool_task: lam0 must lie on the simplex (entries >= 0, sum 1), "
                             f"got {lam0!r}")
    m1, s1, use = _task1_start(ik, seed, quick, checkpoint, progress, id_velocity)
    strategy = get_strategy(strategy)
    mods = [m1] + [empty_module(*sizes(quick)) if spare == "empty" else copy.deepcopy(m1)
                   for _ in range(n - 1)]
    ctrl = task_controller(mods, ik, lam.tolist(), [s1] + [10.0] * (n - 1), strategy,
                           params=task_params(id_velocity=id_velocity))
    ctrl.z = strategy.initial_state(n, use=[use])
    return ctrl
