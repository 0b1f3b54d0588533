"""Validation errors of the kinematic nets against the exact kinematics of the arm (4.1),
and their RMS in millimetres."""
from __future__ import annotations

import numpy as np

from symmotor.model.arm import Arm
from symmotor.model.params import check_finite
from symmotor.networks.rbf import RBFNet

__all__ = ["fk_errors", "ik_errors", "rms_mm"]


def _rms_rows(err):
    return np.sqrt(np.mean(np.asarray(err) ** 2, axis=0)) if len(err) else np.zeros(2)


def fk_errors(fk: RBFNet, x, arm_params=None):
    """Forward-net errors ``x - phi_fk(IK(x))`` at hand positions ``x``, (7.3).

    Parameters
    ----------
    fk : RBFNet
        Forward net.
    x : array-like
        Hand positions (N, 2) [m].
    arm_params : ArmParams, optional
        Arm of the exact IK.

    Returns
    -------
    ndarray
        (N, 2) [m].
    """
    x = check_finite("x", x).reshape(-1, 2)
    return x - fk.predict(Arm(arm_params).ik(x))


def ik_errors(ik: RBFNet, x, arm_params=None):
    """Inverse-net endpoint errors ``x_d - L(psi_ik(x_d))`` with the exact (4.1), as in
    Fig. 7-2.

    Parameters
    ----------
    ik : RBFNet
        Inverse net.
    x : array-like
        Desired hand positions (N, 2) [m].
    arm_params : ArmParams, optional
        Arm of (4.1).

    Returns
    -------
    ndarray
        (N, 2) [m].
    """
    x = check_finite("x", x).reshape(-1, 2)
    return x - Arm(arm_params).fk(ik.predict(x))


def rms_mm(err):
    """RMS of errors per axis in millimetres, ``{"x": ..., "y": ...}``.

    Parameters
    ----------
    err : array-like
        Errors (N, 2) [m].
    """
    r = 1e3 * _rms_rows(np.asarray(err, float).reshape(-1, 2))
    return {"x": float(r[0]), "y": float(r[1])}
