"""Numerical continuation and bifurcation detection on CasADi derivatives.

Recipe:

1. Write the rate ``F(x, p)`` (equilibria, ``F = 0``) or the map ``P(x, p)`` (fixed points,
   ``P(x, p) = x``, e.g. a cycle map) as a :class:`casadi.Function` of an n-vector ``x`` and
   a scalar ``p``.
2. Trace the branch from a known solution ``(x0, p0)`` towards ``p_stop`` with
   :func:`continue_equilibria` or :func:`continue_fixed_points`: a pseudo-arclength
   predictor-corrector on ``G(x, p) = 0`` (``G = F`` or ``G = P - x``) whose tangent and
   Newton steps solve the bordered system ``[G_x G_p; t^T]`` built by CasADi AD, with
   adaptive steps.
3. Read the :class:`Branch`: ``p``, ``x``, eigenvalues and ``stable`` for every point, and the
   :class:`SpecialPoint` s (``fold``, ``hopf``; for maps ``fold``, ``flip``,
   ``neimark_sacker``), located by Brent's method (bisection/secant) on a sign-changing
   test function and inserted into the arrays where they lie.
   :meth:`Branch.segments` splits the branch into runs of equal stability for plotting.
4. Follow a special point in a second parameter with :func:`continue_special_point`, which
   continues the extended system ``G = 0, (A - lambda) v = 0, <v0, v> = 1`` (``A = G_x`` or
   ``P_x``, ``lambda`` the critical eigenvalue) with the same predictor-corrector.
5. A map known only numerically (a cycle of simulated reaches, say) becomes a Function
   with :func:`numeric_function`: difference Jacobians, and chord corrections that reuse
   the Jacobian of the previous branch point, so that a branch point costs about one
   Jacobian. For a large state, pass ``eigenvalues`` (e.g. Arnoldi on Jacobian-vector
   products, :func:`symmotor.analysis.stability.arnoldi`) for the stability of each point.

An SX Function is differentiated in SX (expanded); an MX Function (e.g. one built from
the controller's networks) in MX.

The modules: :mod:`~symmotor.analysis.continuation.branches` (steps 2 and 3),
:mod:`~symmotor.analysis.continuation.special` (special points and their test
functions), :mod:`~symmotor.analysis.continuation.curves` (step 4),
:mod:`~symmotor.analysis.continuation.numeric` (step 5) and
:mod:`~symmotor.analysis.continuation.corrector` (the predictor-corrector they share).
Their public names are imported here.
"""
from symmotor.analysis.continuation import branches, curves, numeric, special
from symmotor.analysis.continuation.branches import *  # noqa: F401,F403
from symmotor.analysis.continuation.curves import *  # noqa: F401,F403
from symmotor.analysis.continuation.numeric import *  # noqa: F401,F403
from symmotor.analysis.continuation.special import *  # noqa: F401,F403

__all__ = [*branches.__all__, *special.__all__, *curves.__all__, *numeric.__all__]
