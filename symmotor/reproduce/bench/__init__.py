"""``symmotor bench``: the compiled controller against a vectorised numpy step, and the
cost of the distal teacher's gradient (the thesis's two compute limits, 7.6 and 7.4.2).

What is measured
----------------
controller
    The full controller at thesis scale (2 modules, 4096-node forward and 729-node
    inverse dynamic nets, a 49-node inverse kinematic net, learning and gating on, 5 ms
    updates, RK4 arm between them with the inverse models recomputed at every stage)
    for a fixed number of reaches, through :meth:`Controller.run_move` with
    ``jit="kernel"`` (:class:`symmotor.kernel.inplace.InplaceKernel`). In the same run, the
    same reaches through :class:`NumpyReference`, the benchmark's reference
    implementation: a straightforward numpy step vectorised over nodes. Both must give
    the same trajectory and weights within :data:`STATE_TOL`.
distal
    One evaluation of both dynamic nets (inverse net, then forward net at its command,
    and the cost (7.6)) against the gradient of (7.6) with respect to the inverse net's
    weights by reverse AD, and against the thesis's route (3.4, 7.6): the Jacobian
    ``dxhat/dw`` formed explicitly as the node-by-node contributions
    ``V (dg_fd/du) (du/dw)`` - an ``N_fd x N_id n_out`` array - then multiplied by the
    error.
growth
    The same figures for 3^6, 4^6 and 5^6 forward-net nodes.

Numbers depend on the machine and on its load; :func:`machine_info` records both.

The modules: :mod:`~symmotor.reproduce.bench.controller` (the controller and batch
figures), :mod:`~symmotor.reproduce.bench.reference` (the numpy step),
:mod:`~symmotor.reproduce.bench.gradient` (the distal figures),
:mod:`~symmotor.reproduce.bench.machine` (the machine) and
:mod:`~symmotor.reproduce.bench.run` (growth, the whole run, the report). Their public
names are imported here.
"""
from symmotor.reproduce.bench import controller, gradient, machine, reference, run
from symmotor.reproduce.bench.controller import *  # noqa: F401,F403
from symmotor.reproduce.bench.reference import *  # noqa: F401,F403
from symmotor.reproduce.bench.machine import *  # noqa: F401,F403
from symmotor.reproduce.bench.gradient import *  # noqa: F401,F403
from symmotor.reproduce.bench.run import *  # noqa: F401,F403

__all__ = [*controller.__all__, *reference.__all__, *machine.__all__, *gradient.__all__,
           *run.__all__]
