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
# # 01 — The two-link arm: Lagrange's equations against Appendix A
#
# The thesis states the arm's equations of motion, $H(\theta)\ddot\theta + C(\theta,
# \dot\theta)\dot\theta = \tau$ (4.4), and prints $H$ and $C$ in (A.2) without a
# derivation. Here we derive them independently with sympy from the Lagrangian, check
# that they agree with (A.2), and then check that the CasADi model `symmotor.Arm` —
# the code every simulation uses — evaluates the same numbers.
#
# Joint angles are relative (Fig. 4-1): $\theta_1$ is the upper arm from the $x$ axis,
# $\theta_2$ the forearm from the upper arm. The arm moves in a plane perpendicular to
# gravity (4.2.2), so the potential energy is constant and $L = T$.

# %%
import numpy as np
import sympy as sp

from symmotor import Arm, ArmParams

t = sp.symbols("t")
m1, m2, l1, l2, l1cm, l2cm, I1, I2 = sp.symbols("m1 m2 l1 l2 l1cm l2cm I1 I2", positive=True)
th = sp.Matrix([sp.Function("theta1")(t), sp.Function("theta2")(t)])
dth, ddth = th.diff(t), th.diff(t, 2)

# %% [markdown]
# ## Kinetic energy
#
# Each link's centre of mass moves with velocity $v_i$; link 1 turns at $\dot\theta_1$,
# link 2 at $\dot\theta_1 + \dot\theta_2$ (absolute), so
# $T = \tfrac12 \sum_i (m_i |v_i|^2 + I_i \omega_i^2)$.

# %%
def unit(a):
    return sp.Matrix([sp.cos(a), sp.sin(a)])


p1 = l1cm * unit(th[0])
p2 = l1 * unit(th[0]) + l2cm * unit(th[0] + th[1])
v1, v2 = p1.diff(t), p2.diff(t)
w1, w2 = dth[0], dth[0] + dth[1]
T = sp.Rational(1, 2) * (m1 * v1.dot(v1) + m2 * v2.dot(v2) + I1 * w1**2 + I2 * w2**2)
L = T  # no potential energy in the horizontal plane

# %% [markdown]
# ## Lagrange's equations
#
# $\tau_i = \frac{d}{dt}\frac{\partial L}{\partial\dot\theta_i} - \frac{\partial L}
# {\partial\theta_i}$. The equations are linear in $\ddot\theta$: the coefficient matrix
# is $H$, and what is left is the velocity term $C\dot\theta$. For display we replace
# the functions of time by plain symbols.

# %%
q1, q2, dq1, dq2, ddq1, ddq2 = sp.symbols("theta1 theta2 thetadot1 thetadot2 "
                                           "thetaddot1 thetaddot2")
plain = {ddth[0]: ddq1, ddth[1]: ddq2, dth[0]: dq1, dth[1]: dq2, th[0]: q1, th[1]: q2}
tau = sp.Matrix([sp.diff(L.diff(dth[i]), t) - L.diff(th[i]) for i in range(2)])
tau = sp.simplify(tau.subs(plain))
ddq, dq = sp.Matrix([ddq1, ddq2]), sp.Matrix([dq1, dq2])

H_lagrange = sp.simplify(tau.jacobian(ddq))
Cdq_lagrange = sp.simplify(tau - H_lagrange * ddq)
H_lagrange

# %%
Cdq_lagrange

# %% [markdown]
# ## Appendix A, (A.2), as printed

# %%
h = m2 * l1 * l2cm * sp.sin(q2)
H_A2 = sp.Matrix([
    [m1 * l1cm**2 + m2 * (l1**2 + l2cm**2 + 2 * l1 * l2cm * sp.cos(q2)) + I1 + I2,
     m2 * (l2cm**2 + l1 * l2cm * sp.cos(q2)) + I2],
    [m2 * (l2cm**2 + l1 * l2cm * sp.cos(q2)) + I2, m2 * l2cm**2 + I2]])
C_A2 = sp.Matrix([[-h * dq2, -h * (dq1 + dq2)],
                  [h * dq1, 0]])

assert sp.simplify(H_lagrange - H_A2) == sp.zeros(2, 2)
assert sp.simplify(Cdq_lagrange - C_A2 * dq) == sp.zeros(2, 1)
print("H (Lagrange) == H (A.2) and C dq (Lagrange) == C (A.2) dq: exactly")

# %% [markdown]
# ## $C$ is not unique
#
# Lagrange's equations fix only the vector $C\dot\theta$; any matrix with the same
# product describes the same arm. Two properties single out the thesis's choice:
# it is the Christoffel-symbol matrix
# $C_{kj} = \sum_i \tfrac12(\partial_i H_{kj} + \partial_j H_{ki} - \partial_k H_{ij})
# \dot\theta_i$, and with it $\dot H - 2C$ is skew-symmetric (which the passivity and
# energy arguments use). A different matrix with the same $C\dot\theta$ loses the skew
# property.

# %%
qs = [q1, q2]
C_christoffel = sp.Matrix(2, 2, lambda k, j: sum(
    sp.Rational(1, 2) * (H_A2[k, j].diff(qs[i]) + H_A2[k, i].diff(qs[j])
                         - H_A2[i, j].diff(qs[k])) * dq[i] for i in range(2)))
assert sp.simplify(C_christoffel - C_A2) == sp.zeros(2, 2)

H_dot = sum((H_A2.diff(qs[i]) * dq[i] for i in range(2)), sp.zeros(2, 2))
N = H_dot - 2 * C_A2
assert sp.simplify(N + N.T) == sp.zeros(2, 2)

C_other = sp.Matrix([[-2 * h * dq2, -h * dq2], [h * dq1, 0]])  # same C dq, other matrix
assert sp.simplify((C_other - C_A2) * dq) == sp.zeros(2, 1)
N_other = H_dot - 2 * C_other
print("Hdot - 2 C_other + its transpose =", sp.simplify(N_other + N_other.T))

# %% [markdown]
# ## The full arm (4.11) and the CasADi model
#
# With the equilibrium-point muscles $\tau = K(\theta_d - \theta) - B\dot\theta$ (4.10)
# and a hand force $F$ entering as $J^\top F$ (4.11), the joint acceleration is
# $\ddot\theta = H^{-1}(K(\theta_d - \theta) - B\dot\theta + J^\top F - C\dot\theta)$,
# with $J$ the Jacobian of the hand position (4.1)-(4.2) — all from the sympy
# derivation above. We substitute the thesis's parameters (7.1)-(7.2) and compare with
# `symmotor.Arm` at random states in $D_{fk}$, joint speeds up to 3 rad/s, $\theta_d$
# within 0.3 rad of $\theta$ and hand forces up to 20 N (a 40 N s/m field at 0.5 m/s).

# %%
P = ArmParams()
values = {m1: P.m1, m2: P.m2, l1: P.l1, l2: P.l2, l1cm: P.l1cm, l2cm: P.l2cm,
          I1: P.I1, I2: P.I2}
qd = sp.Matrix(sp.symbols("theta_d1 theta_d2"))
F = sp.Matrix(sp.symbols("F_x F_y"))
K, B = sp.Matrix(P.K), sp.Matrix(P.B)
q = sp.Matrix(qs)
hand = l1 * unit(q1) + l2 * unit(q1 + q2)
J = hand.jacobian(q)
qdd = H_lagrange.LUsolve(K * (qd - q) - B * dq + J.T * F - Cdq_lagrange)

args = (q1, q2, dq1, dq2, *qd, *F)
numeric = {name: sp.lambdify(args, expr.subs(values), "numpy")
           for name, expr in {"fk": hand, "J": J, "H": H_lagrange, "Cdq": Cdq_lagrange,
                              "qdd": qdd}.items()}

# %%
arm = Arm(P)
rng = np.random.default_rng(1)
worst = dict.fromkeys(numeric, 0.0)
for _ in range(200):
    qi = np.r_[rng.uniform(-1, 2), rng.uniform(0, 3)]
    dqi, qdi, fi = rng.uniform(-3, 3, 2), qi + rng.uniform(-0.3, 0.3, 2), rng.uniform(-20, 20, 2)
    s = np.r_[qi, dqi, qdi, fi]
    ours = {"fk": arm.fk(qi), "J": arm.jacobian(qi), "H": arm.inertia(qi),
            "Cdq": arm.coriolis(qi, dqi) @ dqi, "qdd": arm.accel(qi, dqi, qdi, fi)}
    for name, f in numeric.items():
        ref = np.asarray(f(*s), dtype=float).reshape(np.shape(ours[name]))
        worst[name] = max(worst[name], float(np.abs(ref - ours[name]).max()))

for name, err in worst.items():
    print(f"{name:4s} max |sympy - CasADi| = {err:.2e}")
assert max(worst.values()) < 1e-10

# %% [markdown]
# The CasADi arm (`symmotor.arm`) agrees with the independent Lagrange derivation to
# rounding error for the kinematics (4.1)-(4.2), the inertia matrix and velocity terms
# (A.2), and the muscle-driven, externally forced acceleration (4.11).
