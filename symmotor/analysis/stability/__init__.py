"""Equilibria, Jacobians, spectra, Lyapunov tests and Floquet multipliers (chapter 8, App. C).

The thesis analyses stability by Lyapunov's indirect method: linearise the state equations
(8.1)-(8.9) about an equilibrium, (C.1)-(C.4), and inspect the eigenvalues of
``A = dF/dX`` (C.3). This package does that by machine for any ``casadi.Function``
right-hand side, from the 12-state simplified system (8.13) to the full controller. It is
the generic toolkit; the arm's own linearisations are in
:mod:`symmotor.analysis.armlinear`, the full controller's in
:mod:`symmotor.analysis.atrest` and :mod:`symmotor.analysis.cyclemap`.

Usage
-----
1. Write the right-hand side as a ``casadi.Function`` with the state as input 0,
   ``F(x, p, ...) -> xdot``.
2. Find an equilibrium with :func:`find_equilibrium` (Newton via ``casadi.rootfinder``;
   leave coordinates along a neutral manifold out of ``free`` to hold them)::

       x_eq = find_equilibrium(F, guess, p, free=[0, 1])

3. Linearise there: :func:`jacobian` (AD, dense or sparse) or, for states too large for a
   matrix, :func:`jvp` (matrix-free products as a
   :class:`scipy.sparse.linalg.LinearOperator`)::

       A = jacobian(F, x_eq, p)

4. Classify the spectrum and attribute every eigenvector to named blocks of the state
   with :func:`eigen_report` (dense up to ``dense_max`` states, Arnoldi beyond or when
   ``k`` eigenvalues are asked for), then read the verdict of Lyapunov's indirect method
   with :func:`lyapunov_verdict`; for a Hurwitz ``A`` build a certificate with
   :func:`quadratic_lyapunov`::

       rep = eigen_report(A, {"x": slice(0, 2), "v": slice(2, 6)})
       lyapunov_verdict(rep).verdict      # "stable", "unstable" or "inconclusive"

5. For a periodic orbit, build the one-period flow with :func:`period_flow` and take its
   multipliers with :func:`floquet_multipliers` (dense monodromy or Arnoldi on
   monodromy-vector products)::

       rep = floquet_multipliers(period_flow(rhs, T), x0, p, autonomous=True, period=T)

One module per step: :mod:`~symmotor.analysis.stability.jacobians` (AD Jacobians, dense,
sparse or matrix-free), :mod:`~symmotor.analysis.stability.equilibrium` (Newton),
:mod:`~symmotor.analysis.stability.spectrum` (classified, block-attributed spectra and
the seeded Arnoldi iteration :func:`arnoldi` that every Arnoldi computation here and in
the full-controller modules goes through, so that runs repeat to the last digit),
:mod:`~symmotor.analysis.stability.lyapunov` (the indirect method's verdict and
quadratic certificates) and :mod:`~symmotor.analysis.stability.floquet` (periodic
orbits). Their public names are imported here.
"""
from symmotor.analysis.stability import equilibrium, floquet, jacobians, lyapunov, spectrum
from symmotor.analysis.stability.jacobians import *  # noqa: F401,F403
from symmotor.analysis.stability.equilibrium import *  # noqa: F401,F403
from symmotor.analysis.stability.spectrum import *  # noqa: F401,F403
from symmotor.analysis.stability.lyapunov import *  # noqa: F401,F403
from symmotor.analysis.stability.floquet import *  # noqa: F401,F403

__all__ = [*jacobians.__all__, *equilibrium.__all__, *spectrum.__all__, *lyapunov.__all__,
           *floquet.__all__]
