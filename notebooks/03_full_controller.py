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
# # 03 — Chapter 8 on the full controller, at a small size
#
# Chapter 8 asks whether the controller has a stable state in which it keeps two
# behaviours, and answers by linearising a 12-state toy system, because the real
# equations (8.1)–(8.9) were out of reach by hand. Here the machine does it for the real
# arm and real networks, with the library's `symmotor.analysis.atrest` (at rest) and
# `symmotor.analysis.cyclemap` (along motion). To run in seconds the networks are the
# smallest grids (2 centres per input, 64 nodes each) and the exact inverse kinematics
# stands in for the learned one; the `full_controller` section does the same analysis
# with the trained thesis-size networks (19,308 states).
#
# Two modules are "trained" briefly: module 1 in context one (no field), module 2, a copy
# of module 1, in the 20 N s/m curl field — the pair of task 4.

# %%
import copy
import time

import numpy as np

from symmotor.analysis import atrest, cyclemap, restspectrum
from symmotor.control.controller import Controller
from symmotor.control.coupled import StateLayout
from symmotor.util.plotting import plt
from symmotor.control.protocol import Block
from symmotor.control.training import train
from symmotor.recipes import empty_module

t_start = time.time()
one = Controller([empty_module(2, 2)], strategy="fixed", lam=[1.0], sig2=[1.0])
train(one, Block("context one", reaches=24, field={"b_c": 0.0}, seed=0))
two = Controller([copy.deepcopy(one.modules[0])], strategy="fixed", lam=[1.0],
                 sig2=list(one.sig2))
train(two, Block("curl 20", reaches=24, field={"b_c": 20.0}, seed=1))
pair = Controller([copy.deepcopy(one.modules[0]), copy.deepcopy(two.modules[0])],
                  lam=[0.5, 0.5], sig2=[float(one.sig2[0]), float(two.sig2[0])])
layout = StateLayout.of(pair)
print("state dimension", layout.size)
print({name: s.stop - s.start for name, s in layout.blocks.items()})

# %% [markdown]
# ## The continuous form and the home posture
#
# The thesis's learning rules (8.4), (8.7) have constant steps; the controller adds
# boundary layers (no learning while an error is within `tol / lambda_i`). We analyse the
# continuous form with the layers **off**; with them on, every weight row of the
# Jacobian is exactly zero at rest (checked below), so nothing can be said about the
# weights at all.
#
# At rest with $x_d$ = home, an equilibrium needs: the arm at rest with $u = \theta$,
# $\psi_k(x_d) = \psi_k(x)$ (so $x = x_d$), the blended estimate exact
# ($\sum_i \lambda_i \hat{\ddot x}_i = \ddot x = 0$), $\lambda$ equal to its soft max
# (8.10) and, from (8.9), $\sigma_i^2 = \|e_i\|^2/2$. The last one is decisive: every
# soft-max exponent is then $-\|e_i\|^2/\sigma_i^2 = -2$, so **$\lambda_i = 1/N$ at every
# at-rest equilibrium**, and the blended estimate is exact only if the module errors are
# opposite, $e_1 = -e_2$ — the "mirror pairs" found on the toy system, now in the real
# one. Newton moves the weights only along the directions the learning itself moves them
# ($\lambda_j e_k g^T$) and holds the rest fixed.

# %%
cont = atrest.continuous_form(pair)
problem = atrest.at_rest_problem(cont)
X, info = atrest.at_rest_equilibrium(problem, lam0=[0.5, 0.5])
print(f"residual {info.residual:.1e}, lambda {np.round(info.lam, 12)}, "
      f"sigma^2 {np.round(info.sig2, 5)}, module errors {np.round(info.module_errors, 5)}")
b = layout.blocks
print("|v1 - v2| =", np.linalg.norm(X[b["v1"]] - X[b["v2"]]))

# %% [markdown]
# ## The complete spectrum from 14 products
#
# The rates see the weights only through $u = \psi_k(x_d) + \sum_j \lambda_j W_j g_{id}$
# and $\hat{\ddot x}_i = V_i g_{fd}$. With the observation
# $c(\mathcal X) = [\text{arm}, \lambda, \sigma^2, u, \hat{\ddot x}_1, \hat{\ddot x}_2]$
# ($m = 14$) the Jacobian factors as $A = \hat J D$, $D = \partial c/\partial\mathcal X$,
# so its spectrum is that of the $14\times14$ matrix $S = D\hat J$ plus $n - m$ exact
# zeros: the weight directions orthogonal to the activation vectors. At this size we can
# check it against the dense Jacobian.

# %%
lr = restspectrum.low_rank_spectrum(problem, X)
dense = restspectrum.dense_spectrum(problem, X, tol=lr.tol)
nc = restspectrum.neutral_count(layout)
print("low rank:", lr.counts, " dense:", dense.counts)
print("analytic structural zeros n - m =", nc["total"], "+ zeros of S:",
      lr.neutral_blocks["reduced"])
for z, s in zip(lr.reduced, lr.shares):
    top = sorted(zip(lr.block_names, s), key=lambda t: -t[1])[:2]
    print(f"{z.real:10.4f}{z.imag:+9.4f}j  ", ", ".join(f"{n} {v:.2f}" for n, v in top))

# %% [markdown]
# The eigenvalues with a large share in `lambda` are the responsibility directions: the
# sum $\lambda_1 + \lambda_2$ relaxes at $-1/\tau_\lambda$, while the difference can be
# unstable at rest — the variances are small there ($\sigma_i^2 = \|e_i\|^2/2$), so the
# soft max is very sensitive to the command's effect on the errors. Block attribution:

# %%
names = [n for n in ("arm", "w1", "w2", "v1", "v2", "lambda", "sigma2")]
cols = [lr.block_names.index(n) for n in names]
fig, ax = plt.subplots(figsize=(6, 4))
ax.imshow(lr.shares[:, cols], aspect="auto", cmap="viridis", vmin=0, vmax=1)
ax.set_xticks(range(len(names)), names)
ax.set_yticks(range(lr.m), [f"{z.real:.3g}{z.imag:+.2g}j" for z in lr.reduced], fontsize=7)
ax.set_title("share of each eigenvector per block")
plt.show()

# %% [markdown]
# With the boundary layers on, the same equilibrium has every weight row of the Jacobian
# identically zero:

# %%
on = atrest.at_rest_problem(atrest.continuous_form(pair, boundary_layers=True))
res = restspectrum.boundary_layer_spectrum(on, X)
print("weight rows of A d:", res["weight_row_norm"], "; neutral:", res["counts"]["neutral"],
      "of", layout.size)
print("arm alone, learning frozen, lambda = [1, 0]:",
      restspectrum.arm_block_spectrum(pair, [1.0, 0.0])["eigenvalues"])

# %% [markdown]
# ## Along motion: one cycle of the 8 centre-out reaches
#
# The thesis's argument is about an active arm. The cycle map $\Phi$ takes the slow state
# $y = [w, v, \lambda, \sigma^2]$ through the 8 reaches (each from rest at the centre) with
# the controller's own compiled 5 ms steps. Its Jacobian–vector products (monodromy
# products) come from forward-mode AD through the reaches or from central differences;
# they agree:

# %%
cmap = cyclemap.CycleMap(cont, field={"b_c": 0.0})
y0 = cmap.with_state(cmap.pack(), lam=[0.5, 0.5])
v = np.random.default_rng(0).standard_normal(cmap.dim)
ad = cmap.jacobian_operator(y0, method="ad") @ v
fd = cmap.jacobian_operator(y0, method="fd") @ v
print("slow state", cmap.dim, "; |AD - FD| / |AD| =", np.linalg.norm(ad - fd) / np.linalg.norm(ad))

# %% [markdown]
# **The periodic reaching cycle of the gating.** With the weights frozen, $\lambda$ and
# $\sigma^2$ settle to a periodic cycle under the repeated reaches; its Floquet
# multipliers (eigenvalues of the exact $4\times4$ monodromy block) say whether it
# attracts. One is known exactly: $\lambda_1+\lambda_2-1$ shrinks by $(1 -
# \Delta t/\tau_\lambda)$ every 5 ms step.

# %%
frozen = cyclemap.CycleMap(cont, field={"b_c": 0.0}, learn=False)
pc = cyclemap.periodic_cycle(frozen, y0, warm=3, method="ad")
steps = len(frozen.goals) * cont.move.n_steps
print("lambda* =", pc.y[frozen.blocks["lambda"]], " sigma2* =", pc.y[frozen.blocks["sigma2"]])
print("multipliers", np.round(pc.multipliers, 5), " known:",
      (1 - cont.move.dt / cont.strategy.params.tau_lambda) ** steps)

# %% [markdown]
# With $\sigma^2$ held fixed (the thesis's idealisation: $\tau_{\sigma^2}$ is two orders
# slower than $\tau_\lambda$) the responsibility can stay partitioned; with $\sigma^2$
# free it is pulled towards $1/N$, because each variance tracks its own module's error.

# %%
fz = atrest.continuous_form(pair, freeze_sigma2=True)
fz_map = cyclemap.CycleMap(fz, field={"b_c": 0.0}, learn=False)
pcf = cyclemap.periodic_cycle(fz_map, y0, blocks=("lambda",), warm=3)
print("sigma^2 frozen: lambda* =", pcf.y[fz_map.blocks["lambda"]],
      " multipliers", np.round(pcf.multipliers, 5))

# %% [markdown]
# **Learning on.** The multipliers of the whole cycle map at the .5/.5 state and at a
# partitioned one. At this size the monodromy matrix fits densely (one AD product per
# column); at thesis size the section takes its leading eigenvalues by Arnoldi on the
# same products. Multipliers of modulus 1 are weight directions the cycle never sees;
# $\log\mu / T$ are the exponents of the averaged slow dynamics.

# %%
M = cmap.jacobian_operator(y0, method="ad").matmat(np.eye(cmap.dim))
mu = np.linalg.eigvals(M)
mu = mu[np.argsort(-np.abs(mu))]
print(".5/.5: leading |mu| =", np.round(np.abs(mu[:4]), 4), " exponents log|mu|/T =",
      np.round(np.log(np.abs(mu[:4])) / cmap.period, 4),
      " |mu| within 1e-9 of 1:", int(np.sum(np.abs(np.abs(mu) - 1) < 1e-9)))
part = cmap.with_state(y0, lam=[0.99, 0.01])
G = cmap.block_jacobian(part, ["lambda", "sigma2"], method="ad")
print("partitioned: multipliers of the (lambda, sigma^2) block",
      np.round(np.linalg.eigvals(G), 4))

# %%
fig, ax = plt.subplots(figsize=(6, 3))
for lam in ([0.5, 0.5], [0.99, 0.01]):
    _, hist = cyclemap.iterate_cycles(cmap, cmap.with_state(y0, lam=lam), 12)
    ax.plot(hist["lambda"][:, 0], "o-", label=f"from {lam}")
ax.plot(pc.history["lambda"][:, 0], "k:", label="weights frozen")
ax.set_xlabel("cycle")
ax.set_ylabel(r"$\lambda_1$")
ax.legend()
plt.show()
print(f"notebook ran in {time.time() - t_start:.1f} s")

# %% [markdown]
# What the numbers say at this size (the section repeats it with the trained thesis-size
# networks): an at-rest equilibrium exists with $v_1 \ne v_2$ and $\lambda = 1/N$
# exactly, so "responsibility is constant only when $v_1 = v_2$" is false for the full
# controller, as it was for the toy system; the pull of $\lambda$ towards $1/N$ comes from
# the variance filter (5.6), which normalises each module's error by its own recent
# error, not from the modules becoming equal.
