# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 04 — Your own experiment
#
# The thesis's set-up is one choice among many. This notebook builds an experiment of
# its own from the names symmotor exports at its top level — the code cell below is the
# README's "Your own experiment" block, verbatim (a test checks that they agree):
#
# 1. a **field** of one's own: the curl field of (6.1)/(7.8) plus a user-written spring
#    that pulls the hand back toward the midline `x = 0`, each with a named, symbolic
#    parameter (`b_c`, `k_mid`), so one compiled controller serves every value;
# 2. **three targets** instead of eight, 15 cm from home;
# 3. a **gating strategy** of one's own: the thesis's soft-max, subclassed, with a
#    constant of its own (`inertia`: the fraction of the soft-max rate it ignores);
# 4. a **protocol** of two blocks (no field, then the curl field with the spring),
#    training, and validation with learning frozen;
# 5. the **at-rest spectrum** of the trained controller (all its 4 + 2·2·(64+64) + 4
#    states, through the low-rank factorisation of chapter 8's Jacobian), and the
#    **cycle-map multiplier** of the responsibilities over one cycle of the three reaches.
#
# Small networks (64 nodes each) keep it to seconds; swap in `sizes()` for thesis sizes.

# %%
import casadi as ca
import symmotor as sm

def midline_spring(x, xdot, p):          # a user field: F = (-k_mid x, 0)
    return ca.vertcat(-p["k_mid"] * x[0], 0)

plant = sm.Plant(field=sm.curl_field() + sm.Field("midline", midline_spring, {"k_mid": 0.0}))

class Inert(sm.Softmax):                 # a user strategy with its own constant
    def __init__(self, inertia=0.5, **constants):
        super().__init__(**constants)
        self.inertia = inertia

    def rates(self, lam, sig2, sq_err, z, cue):
        dlam, dsig2, dz = super().rates(lam, sig2, sq_err, z, cue)
        return (1 - self.inertia) * dlam, dsig2, dz

three = sm.TargetParams(n=3, radius=0.15)
context = {"b_c": 30.0, "k_mid": 20.0}
ctrl = sm.task_controller([sm.empty_module(2, 2), sm.empty_module(2, 2)],
                          sm.controller_ik("out/models", quick=True), lam=[0.5, 0.5],
                          sig2=[1.0, 10.0], strategy=Inert(inertia=0.3), plant=plant)
protocol = (sm.Block("null", reaches=24, targets=three)
            + sm.Block("curl", reaches=24, targets=three, field=context, seed=1))
steps = sm.tune_step_sizes(ctrl, protocol)   # the largest alpha_id that learns here
print("step sizes: alpha_id", steps.params.alpha_id, "alpha_fd", steps.params.alpha_fd)
ctrl = ctrl.replace(params=steps.params)
history = sm.train(ctrl, protocol, monitor=sm.ReachMonitor())
print("validation RMS [mm]:", sm.validate(ctrl, field=context, targets=three)["rms_mm"])
spectrum = sm.at_rest_spectrum(ctrl, field=context)
print(spectrum.summary())
cycle = sm.lambda_fixed_point(ctrl, field=context, targets=three)
print(f"lambda cycle map: fixed point {cycle['lambda']}, multiplier {cycle['multiplier']:.3g}")

# %% [markdown]
# The history holds, per block, the recorded errors and per-reach trials (target,
# RMS error, signed maximum perpendicular error, mean responsibilities):

# %%
import matplotlib.pyplot as plt

fig, ax = plt.subplots(figsize=(6, 3))
for block, h in zip(protocol.blocks, history):
    ax.plot(h["trials"]["max_perp_mm"], label=block.name)
ax.set_xlabel("reach within block")
ax.set_ylabel("max perpendicular error [mm]")
ax.legend()
plt.show()

# %% [markdown]
# ## Is each reach of the trained controller stable?
#
# `reach_stability` linearises the learned closed loop along the desired path of one
# reach (the arm under `u = psi_k(x_d) + sum_i lam_i W_i g_id(x, xdot, x_d)`, weights
# frozen): the frozen-time eigenvalues, the growth of the time-varying linearisation over
# the reach, and the largest real part again with each of the inverse nets' feedback
# paths cut (hand position, hand velocity, the learned weights altogether), which names
# the path that destabilises an unstable reach. `train(..., monitor=sm.ReachMonitor())`
# runs the same frozen-time check after every learning reach and records (and prints)
# the reaches that came out unstable.

# %%
import numpy as np

starts, goals = protocol.blocks[1].pairs()
reports = [sm.reach_stability(ctrl, a, g, field=context) for a, g in zip(starts[:3], goals[:3])]
for g, rep in zip(goals, reports):
    print(np.round(g, 3), rep.summary())

fig, ax = plt.subplots(figsize=(6, 3))
for g, rep in zip(goals, reports):
    ax.plot(rep.times, rep.eigenvalues[:, 0].real, label=f"to {np.round(g, 2)}")
ax.axhline(0, color="k", lw=0.5)
ax.set_xlabel("time on the desired path [s]")
ax.set_ylabel("largest Re of the loop [1/s]")
ax.legend()
plt.show()

# %% [markdown]
# ## Gating regimes against a field parameter of one's own
#
# With the weights frozen, the gating state over one cycle of the three reaches is a map
# of the state and of a field parameter; its fixed points are the periodic regimes of the
# responsibilities. `gating_regimes` continues them over a range of the user's own
# parameter, here the midline spring's `k_mid` (in units of 10 N/m, the curl field held
# at the context's `b_c`), from each module made responsible at each end, and reports
# which module is responsible along a slow ramp up and down, the folds and whether there
# is hysteresis. A few continuation points keep it to seconds.

# %%
from symmotor.analysis import gating_regimes
from symmotor.model.trajectory import targets as target_positions

reg = gating_regimes(ctrl, "k_mid", (0.0, 40.0), scale=10.0, field={"b_c": 30.0},
                     goals=target_positions(three), start=three.center, warm=20, newton=12, grid=5,
                     max_points=12)
s = reg.summary
print(f"{len(reg.branches)} branch(es); folds in k_mid:", s["folds_k_mid"], "hysteresis:",
      s["hysteresis"], "slowest multiplier:", s["slowest_multiplier"])
print("responsible module (ramp up) at k_mid =", s["responsible_module"]["k_mid"], ":",
      s["responsible_module"]["module"])

fig, ax = plt.subplots(figsize=(6, 3))
for br, b in zip(reg.branches, s["branches"]):
    lam1 = np.array(b["lambda"])[:, 0]
    for idx, stable in br.runs():
        ax.plot(np.array(b["k_mid"])[idx], lam1[idx], "-" if stable else "--", color="C0")
ax.set_xlabel("k_mid [N/m]")
ax.set_ylabel("lambda_1 at the cycle's start")
ax.set_ylim(-0.02, 1.02)
plt.show()
