"""Kinematic models of section 7.3: a forward net theta -> x and an inverse net x -> theta.

Forward kinematic model (7.3.1)
    ``x_hat = phi_fk(theta, W_fk)``, a 7 x 7 GRBF net (3.3) on D_fk (theta1 in [-1, 2],
    theta2 in [0, 3] rad). Trained online by supervised gradient descent (3.5)-(3.6) on the
    cost (7.3), ``1/2 ||x - x_hat||^2``, with alpha_fk = 1, from zero weights, over the
    2 mm Cartesian mesh of the workspace mapped to joint angles by the exact inverse
    kinematics (section 4.2.1).
Inverse kinematic model (7.3.2)
    ``theta_hat = psi_ik(x_d, W_ik)``, a 7 x 7 net on D_ik (x in [-.25, .25], y in
    [.10, .60] m). Trained by the distal supervised teacher (3.9) on the cost (7.4),
    ``1/2 ||x_d - x||^2``: the gradient with respect to W_ik is
    ``-(d psi / d W)^T (d phi_fk / d theta)^T (x_d - x)``, the forward *net* standing in
    for the unknown Jacobian of the arm. CasADi forms it by reverse-mode AD of the
    composed expression ``phi_fk(psi_ik(x_d, W_ik), W_fk)``; it costs a few network
    evaluations, not N_fk * N_ik products (section 3.4).

Readings and choices (all options of :class:`KinematicParams`):

``outcome``
    What ``x`` in (3.9)/(7.4) is. ``"arm"`` (default): the actual endpoint ``L(theta_hat)``
    of (4.1), "mapped forward from the inverse kinematic model's estimate" (7.3.2), with
    the forward net supplying only the Jacobian, as (3.9) is written. ``"model"``: the
    forward net's estimate ``phi_fk(theta_hat)``, i.e. the gradient of
    ``1/2 ||x_d - phi_fk(psi_ik(x_d, W))||^2``; the inverse net then inverts the forward
    net and inherits its error.
``order``
    Presentation order within a pass. The thesis presents the mesh but does not say in
    which raster order: ``"mesh_x"`` (rows of constant y from the bottom, x fastest) and
    ``"mesh_y"`` (columns of constant x from the left, y fastest) are both offered;
    ``"shuffle"`` (default) draws a fresh permutation each pass from a seeded generator.
    the presentation order, not the net, limits the forward model's
    accuracy - a raster sweep leaves the weights biased toward the last rows/columns.
``ik_init``
    ``"zero"`` is the thesis's "all weights initialised to zero" (section 7.3); the
    distal teacher then starts from theta = (0, 0), the straight-arm edge of D_fk, and can
    run away to a negative elbow. ``"home"`` (default) starts the inverse
    net at the constant IK(home): least-squares weights for the constant target
    IK(0, 0.35) on the domain's grid points - an initial condition, not training data.
``joint_fk_samples``
    When both nets learn at once: the forward net trains on the mesh pairs
    ``(IK(x_d), x_d)`` as in 7.3.1 (``"mesh"``, default) or on the inverse net's own
    actions ``(theta_hat, L(theta_hat))`` (``"actions"``, the canonical distal teacher).

Validation (reported in mm per axis) is on the centres of the training mesh's cells,
points the nets were never shown: forward ``x - phi_fk(IK(x))``; inverse
``x_d - L(psi_ik(x_d))`` with the exact (4.1).

The modules: :mod:`~symmotor.networks.kinematics.params` (parameters, grids, meshes),
:mod:`~symmotor.networks.kinematics.training`, :mod:`~symmotor.networks.kinematics.errors`
(validation) and :mod:`~symmotor.networks.kinematics.store` (save, load, load or train).
Their public names are imported here.
"""
from symmotor.networks.kinematics import errors, params, store, training
from symmotor.networks.kinematics.params import *  # noqa: F401,F403
from symmotor.networks.kinematics.training import *  # noqa: F401,F403
from symmotor.networks.kinematics.errors import *  # noqa: F401,F403
from symmotor.networks.kinematics.store import *  # noqa: F401,F403

__all__ = [*params.__all__, *training.__all__, *errors.__all__, *store.__all__]
