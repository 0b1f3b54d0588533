"""Test helper: the small two-module controller every kernel test runs, the configurations
the kernels are checked in, and one comparison of a back end against the interpreted path."""
import numpy as np

from symmotor.control.controller import Controller, ControllerParams
from symmotor.model.params import MoveParams
from symmotor.model.trajectory import targets
from symmotor.recipes import random_modules

MOVE = MoveParams(duration=0.2, sim_time=0.2)
START = (0.0, 0.35)

#: (strategy, ControllerParams) of the configurations each kernel is checked in.
CONFIGS = [("softmax", ControllerParams()),
           ("softmax", ControllerParams(id_rule="distal", alpha_id=1e-4)),
           ("softmax", ControllerParams(substeps=2, fd_error="own")),
           ("bayes", ControllerParams()),
           ("cued", ControllerParams())]


def make(strategy="softmax", params=None, lam=(0.7, 0.3), ik=None, plant=None):
    """Two small modules with seeded non-zero weights."""
    mods = random_modules(len(lam), seed=3, fd_scale=0.5)
    return Controller(mods, ik=ik, params=params or ControllerParams(), strategy=strategy,
                      move=MOVE, lam=list(lam), sig2=[0.3] * len(lam), plant=plant)


def assert_same_runs(a, b, jit_b, moves=2, field=None, atol=1e-12, weight_rtol=None, **kw):
    """``b`` through back end ``jit_b`` against ``a`` interpreted over ``moves`` reaches:
    every record, lambda, sigma^2 and z within ``atol``; the weights within ``atol`` or,
    with ``weight_rtol``, within ``weight_rtol`` times the largest weight."""
    field = {"b_c": 40.0} if field is None else field
    for g in targets()[:moves]:
        ra = a.run_move(START, g, field=field, jit=False, **kw)
        rb = b.run_move(START, g, field=field, jit=jit_b, **kw)
        for key in ra:
            np.testing.assert_allclose(rb[key], ra[key], rtol=0, atol=atol)
    for ma, mb in zip(a.modules, b.modules):
        for wa, wb in ((ma.id.W, mb.id.W), (ma.fd.W, mb.fd.W)):
            if weight_rtol is None:
                np.testing.assert_allclose(wb, wa, rtol=0, atol=atol)
            else:
                assert np.abs(wb - wa).max() <= weight_rtol * max(np.abs(wa).max(), 1e-300)
    for va, vb in ((a.lam, b.lam), (a.sig2, b.sig2), (a.z, b.z)):
        np.testing.assert_allclose(vb, va, rtol=0, atol=atol)
