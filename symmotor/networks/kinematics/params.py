"""The parameters of the kinematic nets and of their training (section 7.3), the nets' grids,
and the workspace meshes they are trained and validated on."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from symmotor.model.params import check_finite, check_positive
from symmotor.networks.rbf import Grid, RBFNet

__all__ = ["KinematicParams", "quick_params", "fk_grid", "ik_grid", "new_fk_net",
           "new_ik_net", "workspace_mesh", "validation_mesh", "presentation_order"]

_ORDERS = ("shuffle", "mesh_x", "mesh_y")
_OUTCOMES = ("arm", "model")
_INITS = ("home", "zero")
_JOINT = ("mesh", "actions")


def _pair(name, value):
    v = check_finite(name, value)
    if v.shape != (2,):
        raise ValueError(f"{name} must be a pair, got {value!r}")
    return (float(v[0]), float(v[1]))


@dataclass(frozen=True)
class KinematicParams:
    """Kinematic nets and their training, section 7.3 (thesis defaults).

    Parameters
    ----------
    fk_nodes, ik_nodes : tuple of int
        Centres per input of the forward and inverse nets ((7, 7): 49 nodes each).
    fk_lower, fk_upper : tuple of float
        D_fk in joint angles [rad]: (-1, 0) to (2, 3) (7.3.1).
    ik_lower, ik_upper : tuple of float
        D_ik in hand coordinates [m]: (-0.25, 0.10) to (0.25, 0.60) (7.3.2).
    width : float
        Width ratio sigma^2/delta of both nets (1, section 7.2; reading 7 of the README).
    alpha_fk : float
        Step size of the forward net, (3.6) (1, section 7.3.1).
    alpha_ik : float
        Step size of the distal teacher; the thesis gives none, so alpha_fk's value (1)
        is used ("training of the networks would remain consistent", 7.3).
    passes : int
        Passes over the mesh for the forward net, and for the joint run (300).
    ik_passes : int
        Passes for the inverse net with a trained forward net (300, 7.3.2).
    mesh : float
        Training mesh spacing [m] (0.002); validation uses the cell centres.
    workspace_lower, workspace_upper : tuple of float
        Workspace corners [m]: (-0.20, 0.15) and (0.20, 0.55).
    order : {"shuffle", "mesh_x", "mesh_y"}
        Presentation order within a pass (see :mod:`symmotor.networks.kinematics`).
    outcome : {"arm", "model"}
        The ``x`` of the distal error (3.9)/(7.4): true endpoint or forward-net estimate.
    ik_init : {"home", "zero"}
        Initial inverse-net weights: constant IK(home) or zeros (see :mod:`symmotor.networks.kinematics`).
    home : tuple of float
        Hand position whose IK is the "home" initial output [m] (0, 0.35),
        reading 1 of the README.
    joint_fk_samples : {"mesh", "actions"}
        Forward-net samples when both nets learn at once.
    seed : int
        Seed of the shuffling generator.
    """

    fk_nodes: tuple = (7, 7)
    ik_nodes: tuple = (7, 7)
    fk_lower: tuple = (-1.0, 0.0)
    fk_upper: tuple = (2.0, 3.0)
    ik_lower: tuple = (-0.25, 0.10)
    ik_upper: tuple = (0.25, 0.60)
    width: float = 1.0
    alpha_fk: float = 1.0
    alpha_ik: float = 1.0
    passes: int = 300
    ik_passes: int = 300
    mesh: float = 0.002
    workspace_lower: tuple = (-0.20, 0.15)
    workspace_upper: tuple = (0.20, 0.55)
    order: str = "shuffle"
    outcome: str = "arm"
    ik_init: str = "home"
    home: tuple = (0.0, 0.35)
    joint_fk_samples: str = "mesh"
    seed: int = 0

    def __post_init__(self):
        for name in ("fk_lower", "fk_upper", "ik_lower", "ik_upper", "workspace_lower",
                     "workspace_upper", "home"):
            object.__setattr__(self, name, _pair(name, getattr(self, name)))
        for name in ("fk_nodes", "ik_nodes"):
            v = tuple(getattr(self, name))
            if len(v) != 2 or any(isinstance(n, bool) or int(n) != n or n < 2 for n in v):
                raise ValueError(f"{name} must be two integers >= 2, got {v!r}")
            object.__setattr__(self, name, tuple(int(n) for n in v))
        for name in ("width", "alpha_fk", "alpha_ik", "mesh"):
            check_positive(name, getattr(self, name))
        for name in ("passes", "ik_passes", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
            object.__setattr__(self, name, int(v))
        lo, hi = np.array(self.workspace_lower), np.array(self.workspace_upper)
        if np.any(hi <= lo):
            raise ValueError(f"workspace_upper={self.workspace_upper} must exceed "
                             f"workspace_lower={self.workspace_lower} in both axes")
        if self.mesh > (hi - lo).min():
            raise ValueError(f"mesh={self.mesh} must be <= the workspace size "
                             f"{(hi - lo).min():.6g} m")
        for name, allowed in (("order", _ORDERS), ("outcome", _OUTCOMES),
                              ("ik_init", _INITS), ("joint_fk_samples", _JOINT)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, "
                                 f"got {getattr(self, name)!r}")


def quick_params(kp: KinematicParams | None = None):
    """Small sizes for ``--quick`` runs and tests: 5 passes over a 1 cm mesh.

    Parameters
    ----------
    kp : KinematicParams, optional
        Parameters to shrink (the defaults if omitted).
    """
    return replace(kp or KinematicParams(), passes=5, ik_passes=5, mesh=0.01)


def fk_grid(kp: KinematicParams | None = None):
    """Grid of the forward kinematic net on D_fk (7.3.1).

    Parameters
    ----------
    kp : KinematicParams, optional
        Nodes, domain and width.
    """
    kp = kp or KinematicParams()
    return Grid(kp.fk_lower, kp.fk_upper, kp.fk_nodes, kp.width)


def ik_grid(kp: KinematicParams | None = None):
    """Grid of the inverse kinematic net on D_ik (7.3.2).

    Parameters
    ----------
    kp : KinematicParams, optional
        Nodes, domain and width.
    """
    kp = kp or KinematicParams()
    return Grid(kp.ik_lower, kp.ik_upper, kp.ik_nodes, kp.width)


def new_fk_net(kp: KinematicParams | None = None):
    """Untrained forward kinematic net ``theta -> x`` (zero weights, section 7.3).

    Parameters
    ----------
    kp : KinematicParams, optional
        Nodes, domain and width.
    """
    return RBFNet(fk_grid(kp), 2, name="fk")


def new_ik_net(kp: KinematicParams | None = None):
    """Inverse kinematic net ``x_d -> theta`` with zero weights (see :func:`init_ik`).

    Parameters
    ----------
    kp : KinematicParams, optional
        Nodes, domain and width.
    """
    return RBFNet(ik_grid(kp), 2, name="ik")


def workspace_mesh(kp: KinematicParams | None = None, spacing=None, offset=False):
    """Cartesian mesh of the workspace (7.3.1), in ``"mesh_x"`` order.

    Rows of constant y from the bottom, x varying fastest; corners included.

    Parameters
    ----------
    kp : KinematicParams, optional
        Workspace corners and the default spacing ``kp.mesh``.
    spacing : float, optional
        Mesh spacing [m] (default ``kp.mesh``).
    offset : bool
        If true, the centres of the mesh's cells instead of its nodes.

    Returns
    -------
    ndarray
        Hand positions, shape (N, 2).
    """
    kp = kp or KinematicParams()
    h = kp.mesh if spacing is None else spacing
    check_positive("spacing", h)
    axes = []
    for lo, hi in zip(kp.workspace_lower, kp.workspace_upper):
        n = int(round((hi - lo) / h))
        pts = lo + h * np.arange(n + 1)
        pts = pts[pts <= hi + 1e-9 * h]
        axes.append(pts[:-1] + h / 2 if offset else pts)
    X, Y = np.meshgrid(axes[0], axes[1], indexing="xy")
    return np.column_stack([X.ravel(), Y.ravel()])


def validation_mesh(kp: KinematicParams | None = None):
    """Validation points: the cell centres of the training mesh (never trained on).

    Parameters
    ----------
    kp : KinematicParams, optional
        Workspace and mesh spacing.
    """
    return workspace_mesh(kp, offset=True)


def presentation_order(x, order, rng):
    """Indices of one pass over the mesh points ``x``.

    ``"mesh_x"``: raster rows of constant y from the bottom, x fastest; ``"mesh_y"``:
    raster columns of constant x from the left, y fastest; ``"shuffle"``: a fresh
    permutation from ``rng``.

    Parameters
    ----------
    x : array-like
        Mesh points (N, 2).
    order : {"shuffle", "mesh_x", "mesh_y"}
        Presentation order.
    rng : numpy.random.Generator
        Source of the permutation.
    """
    x = np.asarray(x, float).reshape(-1, 2)
    if order == "mesh_x":
        return np.lexsort((x[:, 0], x[:, 1]))
    if order == "mesh_y":
        return np.lexsort((x[:, 1], x[:, 0]))
    if order == "shuffle":
        return rng.permutation(len(x))
    raise ValueError(f"order must be one of {_ORDERS}, got {order!r}")
