"""The lambda multiplier and the at-rest analysis on a new user's set-up.

Two modules with the smallest grids and the quick kinematic nets, 300 reaches without
field and 300 in a viscous field (b_v = 12 N s/m), six targets on a circle of 0.12 m,
soft-max and pooled gating. For each, after training: the lambda fixed point in both
fields with learning frozen (the multiplier by AD beside central differences at steps
1e-2, 1e-3, 1e-4 and the iteration's contraction) and with learning on (the regime of
training), and the at-rest analysis with the variances and usage held at the trained
values. Seed 0; about a minute here (the kinematic nets are trained into MODELS first).

    python analysis/multiplier_check.py [MODELS_DIR] [--big]

``--big`` uses the thesis-size grids (4096-node forward, 729-node inverse nets).
"""
import sys

import numpy as np

import symmotor as sm
from symmotor.analysis.stability import EquilibriumError

args = [a for a in sys.argv[1:] if not a.startswith("--")]
models = args[0] if args else "out/models"
big = "--big" in sys.argv
six = sm.TargetParams(n=6, radius=0.12)
ik = sm.controller_ik(models, quick=True)


def module():
    return sm.empty_module() if big else sm.empty_module(2, 2)


for strategy in ("softmax", "pooled"):
    ctrl = sm.task_controller([module(), module()], ik, lam=[0.5, 0.5], sig2=[1.0, 10.0],
                              strategy=strategy, plant=sm.Plant(field=sm.viscous_field()))
    for name, b_v, seed in (("null", 0.0, 0), ("visc", 12.0, 1)):
        sm.train(ctrl, sm.Block(name, reaches=300, targets=six, field={"b_v": b_v},
                                seed=seed))
        print(f"{strategy}: after the {name} block lambda {np.round(ctrl.lam, 4).tolist()}, "
              f"sigma^2 {np.round(ctrl.sig2, 3).tolist()}, z {np.round(ctrl.z, 2).tolist()}")
    print("| field b_v | learning | fixed point lambda_1 | multiplier (method) | differences "
          "at 1e-2 / 1e-3 / 1e-4 | contraction | error bound | reliable |")
    print("|---|---|---|---|---|---|---|---|")
    for b_v in (0.0, 12.0):
        for learn in (False, True):
            r = sm.lambda_fixed_point(ctrl, field={"b_v": b_v}, targets=six, learn=learn)
            c = r["contraction"]
            print(f"| {b_v:g} | {'on' if learn else 'off'} | {r['lambda'][0]:.4f} | "
                  f"{r['multiplier']:.4g} ({r['multiplier_method']}) | "
                  + " / ".join(f"{v:.4g}" for v in r["differences"]["values"])
                  + f" | {'-' if c is None else f'{c:.4g}'} | {r['multiplier_error']:.2g} | "
                  f"{r['reliable']} |")
    for freeze in (None, ("sigma2", "z"), ("lambda", "sigma2", "z")):
        try:
            a = sm.at_rest_spectrum(ctrl, field={"b_v": 12.0}, freeze=freeze)
            e = a.equilibrium
            print(f"at rest, freeze {freeze}: lambda {np.round(e.lam, 4).tolist()}, "
                  f"residual {e.residual:.2g}, {a.spectrum.counts}, leading "
                  f"{[round(v[0], 4) for v in a.spectrum.leading(2)]}")
        except EquilibriumError as exc:
            print(f"at rest, freeze {freeze}: EquilibriumError: {exc}")
    print()
