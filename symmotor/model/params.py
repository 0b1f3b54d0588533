"""Frozen, validated parameter sets with the thesis's defaults.

Every number the thesis fixes lives here once; every field can be
overridden with ``dataclasses.replace`` or the constructor, and every constructor checks
its values and names the offending value and the limit in a ``ValueError``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ArmParams", "TargetParams", "MoveParams", "check_finite",
           "check_spd"]


def check_finite(name, value):
    """Raise ``ValueError`` if ``value`` (scalar or array) holds NaN or inf."""
    if type(value) in (float, int):  # a Python number: no array reduction (~5 us)
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
        return np.asarray(value, dtype=float)
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def check_positive(name, value):
    """Raise ``ValueError`` unless ``value`` is a finite number > 0."""
    check_finite(name, value)
    if not value > 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def check_spd(name, mat):
    """Raise ``ValueError`` unless ``mat`` is a symmetric positive-definite 2-D matrix."""
    m = check_finite(name, mat)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {m.shape}")
    if not np.allclose(m, m.T, rtol=0, atol=1e-12 * max(1.0, np.abs(m).max())):
        raise ValueError(f"{name} must be symmetric, got {m.tolist()}")
    lam_min = float(np.linalg.eigvalsh(m).min())
    if lam_min <= 0:
        raise ValueError(f"{name} must be positive definite: smallest eigenvalue "
                         f"{lam_min:.6g} <= 0 for {m.tolist()}")
    return m


def _as_matrix(value):
    return tuple(tuple(float(v) for v in row) for row in value)


@dataclass(frozen=True)
class ArmParams:
    """Two-link planar arm, section 7.1 and (7.1)-(7.2).

    Parameters
    ----------
    l1, l2 : float
        Link lengths [m] (0.305, 0.305).
    l1cm, l2cm : float
        Distance of each link's centre of mass from its proximal joint [m] (0.131, 0.131).
    m1, m2 : float
        Link masses [kg] (2.244, 1.428).
    I1, I2 : float
        Link moments of inertia about the centre of mass [kg m^2] (17.396e-3, 11.070e-3).
    K : 2x2 tuple
        Joint stiffness of the equilibrium-point muscles [N m/rad], (7.1); symmetric
        positive definite.
    B : 2x2 tuple
        Joint viscosity [N m s/rad], (7.2); symmetric positive definite.
    """

    l1: float = 0.305
    l2: float = 0.305
    l1cm: float = 0.131
    l2cm: float = 0.131
    m1: float = 2.244
    m2: float = 1.428
    I1: float = 17.396e-3
    I2: float = 11.070e-3
    K: tuple = ((40.0, 20.0), (20.0, 50.0))
    B: tuple = ((4.0, 2.0), (2.0, 5.0))

    def __post_init__(self):
        for name in ("l1", "l2", "m1", "m2", "I1", "I2"):
            check_positive(name, getattr(self, name))
        for name, link in (("l1cm", "l1"), ("l2cm", "l2")):
            v, lim = getattr(self, name), getattr(self, link)
            check_finite(name, v)
            if not 0 <= v <= lim:
                raise ValueError(f"{name} must lie in [0, {link}={lim}], got {v!r}")
        object.__setattr__(self, "K", _as_matrix(check_spd("K", self.K)))
        object.__setattr__(self, "B", _as_matrix(check_spd("B", self.B)))

    @property
    def reach(self):
        """(inner, outer) radius of the annulus the hand can reach [m]."""
        return abs(self.l1 - self.l2), self.l1 + self.l2


@dataclass(frozen=True)
class TargetParams:
    """Centre-out target geometry, section 6.2 and reading 1 of the README.

    Parameters
    ----------
    center : (float, float)
        Home position [m]; (0, 0.35) by default (the text's (0, 0.15) is a misprint).
    radius : float
        Distance of the targets from the centre [m] (0.20).
    n : int
        Number of targets, equally spaced, target 1 top-most, numbered clockwise (8).
    rotation_deg : float
        Clockwise rotation of the whole set [deg]; 22.5 gives the validation targets.
    """

    center: tuple = (0.0, 0.35)
    radius: float = 0.20
    n: int = 8
    rotation_deg: float = 0.0

    def __post_init__(self):
        c = check_finite("center", self.center)
        if c.shape != (2,):
            raise ValueError(f"center must be a pair (x, y), got {self.center!r}")
        object.__setattr__(self, "center", (float(c[0]), float(c[1])))
        check_positive("radius", self.radius)
        if int(self.n) != self.n or self.n < 1:
            raise ValueError(f"n must be an integer >= 1, got {self.n!r}")
        check_finite("rotation_deg", self.rotation_deg)


@dataclass(frozen=True)
class MoveParams:
    """Timing of one reach, sections 6.2 and 7.4.

    Parameters
    ----------
    duration : float
        Minimum-jerk movement time [s] (1.0).
    sim_time : float
        Simulated time per reach, from rest [s] (1.2); must be >= ``duration``.
    dt : float
        Control and training interval [s] (0.005).
    """

    duration: float = 1.0
    sim_time: float = 1.2
    dt: float = 0.005

    def __post_init__(self):
        for name in ("duration", "sim_time", "dt"):
            check_positive(name, getattr(self, name))
        if self.sim_time < self.duration:
            raise ValueError(f"sim_time must be >= duration={self.duration}, "
                             f"got {self.sim_time!r}")
        n = self.sim_time / self.dt
        if abs(n - round(n)) > 1e-9:
            raise ValueError(f"sim_time={self.sim_time} must be a whole number of "
                             f"dt={self.dt} steps")

    @property
    def n_steps(self):
        """Number of control intervals per reach (240 by default)."""
        return int(round(self.sim_time / self.dt))

    @property
    def times(self):
        """Sample times 0, dt, ..., sim_time (n_steps + 1 points)."""
        return np.linspace(0.0, self.sim_time, self.n_steps + 1)


#: Domain D_fd of the forward dynamic models (x, y, xdot, ydot, u1, u2), section 7.4.1.
FD_DOMAIN = ((-0.25, 0.10, -0.5, -0.5, -1.0, 0.0), (0.25, 0.60, 0.5, 0.5, 2.0, 3.0))
#: Domain D_id of the inverse dynamic models (x, y, xdot, ydot, x_d, y_d), section 7.4.2.
ID_DOMAIN = ((-0.25, 0.10, -0.5, -0.5, -0.20, 0.15), (0.25, 0.60, 0.5, 0.5, 0.20, 0.55))
