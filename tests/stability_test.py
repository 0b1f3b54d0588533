"""symmotor.analysis.stability (Jacobians, equilibria, spectra and attribution, the shared
classification / shares / Arnoldi helpers, Lyapunov, Floquet) and
symmotor.analysis.armlinear (the arm's linearisations)."""
import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sps

from tests.derivcheck import _fd_jacobian, check_derivatives
from symmotor.analysis import armlinear as al
from symmotor.analysis import stability as st
from symmotor.model.arm import Arm
from symmotor.model.params import ArmParams


def _toy():
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p")
    rhs = ca.vertcat(-x[0] + x[1] ** 2 * p, ca.sin(x[1]) - p * x[2], x[0] * x[2] - x[2] ** 3)
    return ca.Function("toy", [x, p], [rhs], ["x", "p"], ["xdot"])


def _similar_blocks(rng, blocks):
    """Block-diagonal A = blockdiag(S_i D_i S_i^-1) with known eigenvalues per block."""
    mats = []
    for D in blocks:
        S = rng.standard_normal((len(D), len(D))) + 3 * np.eye(len(D))
        mats.append(S @ D @ np.linalg.inv(S))
    return sla.block_diag(*mats)


# ---------------------------------------------------------------- Jacobians

def test_jacobian_and_jvp_match_finite_differences():
    F = _toy()
    x, p = np.array([0.3, -0.7, 1.1]), 1.7
    check_derivatives(F, [x, p])
    fd = _fd_jacobian(F, [x.reshape(3, 1), np.array([[p]])], 0, 0, 1e-6)
    J = st.jacobian(F, x, p)
    np.testing.assert_allclose(J, fd, rtol=1e-7, atol=1e-9)
    Js = st.jacobian(F, x, p, sparse=True)
    assert sps.issparse(Js) and Js.nnz < 9
    np.testing.assert_allclose(Js.toarray(), J, atol=0)
    np.testing.assert_allclose(st.jacobian(F, x, p, wrt=1).ravel(),
                               _fd_jacobian(F, [x.reshape(3, 1), np.array([[p]])], 1, 0,
                                            1e-6).ravel(), rtol=1e-7)
    op = st.jvp(F, x, p)
    v, w = np.array([0.2, -1.0, 0.5]), np.array([1.0, 0.3, -2.0])
    np.testing.assert_allclose(op @ v, J @ v, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(op.rmatvec(w), J.T @ w, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(op @ (v + 2j * w), J @ (v + 2j * w), rtol=1e-12)


def test_jacobian_rejects_bad_arguments():
    F = _toy()
    with pytest.raises(ValueError, match="takes 2 inputs"):
        st.jacobian(F, np.zeros(3))
    with pytest.raises(ValueError, match="needs 3 numbers, got 2"):
        st.jacobian(F, np.zeros(2), 1.0)
    with pytest.raises(TypeError, match="casadi.Function"):
        st.jacobian(lambda x: x, np.zeros(3), 1.0)


# ---------------------------------------------------------------- equilibria

def test_find_equilibrium_isolated_and_on_a_manifold():
    F = _toy()
    x = st.find_equilibrium(F, [0.5, 0.2, 0.0], 2.0)
    assert np.abs(np.asarray(F(x, 2.0))).max() < 1e-10
    # A line of equilibria: x0' = x1 - x0, x1' = x0 - x1 (any x0 = x1), x2' = -x2.
    y = ca.SX.sym("y", 3)
    G = ca.Function("line", [y], [ca.vertcat(y[1] - y[0], y[0] - y[1], -y[2] + y[2] ** 3)])
    with pytest.raises(st.EquilibriumError, match="singular.*leaving them out of `free`"):
        st.find_equilibrium(G, [0.3, 0.1, 0.2])
    eq = st.find_equilibrium(G, [0.3, 0.1, 0.2], free=[1, 2])
    np.testing.assert_allclose(eq, [0.3, 0.3, 0.0], atol=1e-10)
    with pytest.raises(st.EquilibriumError, match="row 0 of F"):
        st.find_equilibrium(G, [0.3, 0.1, 0.2], free=[2])
    with pytest.raises(ValueError, match="as many as free"):
        st.find_equilibrium(G, [0.3, 0.1, 0.2], free=[1, 2], equations=[1])


def test_find_equilibrium_reports_no_root():
    z = ca.SX.sym("z", 2)
    H = ca.Function("noroot", [z], [ca.vertcat(z[0] ** 2 + 1, z[1])])
    with pytest.raises(st.EquilibriumError, match="did not converge.*max_iter=20"):
        st.find_equilibrium(H, [1.3, 1.0], max_iter=20)


# ---------------------------------------------------------------- spectra

def test_eigen_report_attribution_classes_and_multiplicities():
    rng = np.random.default_rng(1)
    a = np.array([[-1.0, 2.0], [-2.0, -1.0]])  # -1 +- 2j
    b = np.diag([0.0, 0.0, 0.5])  # neutral twice, one unstable
    c = np.diag([-3.0, -3.0, -3.0])  # triple
    A = _similar_blocks(rng, [a, b, c])
    blocks = {"a": slice(0, 2), "b": np.arange(2, 5), "c": slice(5, 8)}
    rep = st.eigen_report(A, blocks, tol=1e-9)
    assert rep.counts == {"stable": 5, "neutral": 2, "unstable": 1}
    assert rep.block_names == ("a", "b", "c") and rep.complete and rep.method == "dense"
    np.testing.assert_allclose(rep.shares.sum(axis=1), 1.0, rtol=1e-12)
    truth = {complex(-1, 2): "a", complex(-1, -2): "a", 0j: "b", 0.5: "b", -3: "c"}
    for lam, share in zip(rep.eigenvalues, rep.shares):
        home = min(truth, key=lambda t: abs(t - lam))
        assert abs(home - lam) < 1e-7
        assert share[rep.block_names.index(truth[home])] == pytest.approx(1.0, abs=1e-10)
    mult = {round(c.value.real, 6) + 1j * round(c.value.imag, 6): c.multiplicity
            for c in rep.clusters}
    assert mult == {0.5: 1, 0j: 2, -1 + 2j: 1, -1 - 2j: 1, -3: 3}
    assert [c.kind for c in rep.clusters][:2] == ["unstable", "neutral"]
    d = rep.to_dict()
    import json
    assert json.loads(json.dumps(d))["counts"] == rep.counts
    assert len(d["eigenvalues"]) == 8 and len(d["shares"][0]) == 3
    assert rep.block_shares("neutral")["b"] == pytest.approx(2.0)


def test_eigen_report_other_block_and_bad_blocks():
    A = np.diag([-1.0, -2.0, -3.0])
    rep = st.eigen_report(A, {"first": [0]})
    assert rep.block_names == ("first", "other")
    with pytest.raises(ValueError, match="overlaps"):
        st.eigen_report(A, {"u": [0, 1], "w": [1]})
    with pytest.raises(ValueError, match="must be square"):
        st.eigen_report(np.zeros((2, 3)))


def test_arnoldi_agrees_with_dense():
    rng = np.random.default_rng(2)
    n = 150
    D = sps.diags(-np.linspace(0.1, 30.0, n))
    A = (D + sps.random(n, n, density=0.02, random_state=3) * 0.05).tocsc()
    dense = st.eigen_report(A.toarray())
    for op in (A, sps.linalg.aslinearoperator(A)):
        arn = st.eigen_report(op, k=6, which="LR")
        assert arn.method == "arnoldi" and not arn.complete
        np.testing.assert_allclose(arn.eigenvalues, dense.eigenvalues[:6], atol=1e-9)
    # Matrix-free through CasADi forward mode on F(x) = A x.
    x = ca.SX.sym("x", n)
    F = ca.Function("lin", [x], [ca.mtimes(ca.DM(A), x)])
    arn = st.eigen_report(st.jvp(F, rng.standard_normal(n)), k=4)
    np.testing.assert_allclose(arn.eigenvalues, dense.eigenvalues[:4], atol=1e-9)
    assert st.lyapunov_verdict(arn).verdict == "stable"
    mag = st.eigen_report(A, k=3, which="LM")
    assert st.lyapunov_verdict(mag).verdict == "inconclusive"



# ---------------------------------------------------------------- shared helpers

def test_classify_eigenvalues_flows_and_maps():
    vals = [-1.0, -1e-10, 0.0, 1e-10, 2.0 + 1j, complex("nan")]
    assert st.classify_eigenvalues(vals, tol=1e-9) == (
        "stable", "neutral", "neutral", "neutral", "unstable", "neutral")
    assert st.classify_eigenvalues(vals[:5]) == (
        "stable", "stable", "neutral", "unstable", "unstable")
    mu = [0.3, -0.999, 1.0, np.exp(0.5j), -1.0 - 1e-12, 1.2j]
    assert st.classify_eigenvalues(mu, discrete=True) == (
        "stable", "stable", "neutral", "neutral", "unstable", "unstable")
    assert st.classify_eigenvalues(mu, tol=1e-3, discrete=True)[1] == "neutral"
    assert st.classify_eigenvalues([]) == ()
    with pytest.raises(ValueError, match="tol must be >= 0"):
        st.classify_eigenvalues([1.0], tol=-1.0)
    # eigen_report classifies with it, clusters included.
    rep = st.eigen_report(np.diag([0.5, 0.0, -2.0]), tol=1e-9)
    assert rep.kinds == st.classify_eigenvalues(rep.eigenvalues, 1e-9)
    assert [c.kind for c in rep.clusters] == list(rep.kinds)


def test_eigenvector_shares_blocks_other_coordinates():
    rng = np.random.default_rng(11)
    V = rng.standard_normal((7, 3)) + 1j * rng.standard_normal((7, 3))
    blocks = {"a": slice(0, 3), "b": np.array([3, 5]), "c": np.r_[[False] * 6, True]}
    shares, names = st.eigenvector_shares(V, blocks)
    assert names == ("a", "b", "c", "other") and shares.shape == (3, 4)
    p = np.abs(V) ** 2
    manual = np.column_stack([p[:3].sum(0), p[[3, 5]].sum(0), p[6], p[4]])
    np.testing.assert_allclose(shares, manual / manual.sum(1, keepdims=True), rtol=1e-14)
    one, _ = st.eigenvector_shares(V[:, 1], blocks)  # a single vector
    np.testing.assert_array_equal(one.shape, (4,))
    np.testing.assert_allclose(one, shares[1], rtol=1e-14)
    per, cnames = st.eigenvector_shares(V, "coordinates")
    assert cnames == tuple(str(i) for i in range(7))
    np.testing.assert_allclose(per, (p / p.sum(0)).T, rtol=1e-14)
    zero, _ = st.eigenvector_shares(np.zeros(3), {"x": [0]}, floor=1e-300)
    assert np.all(zero == 0)
    with pytest.raises(ValueError, match="overlaps"):
        st.eigenvector_shares(V, {"a": [0, 1], "b": [1]})
    with pytest.raises(ValueError, match="'coordinates'"):
        st.eigenvector_shares(V, "rows")
    # eigen_report's shares are these shares of its unit eigenvectors.
    A = _similar_blocks(rng, [np.diag([-1.0, -2.0]), np.diag([-3.0, 0.5, 0.1])])
    rep = st.eigen_report(A, {"x": slice(0, 2)})
    vals, vecs = np.linalg.eig(A)
    for lam, row in zip(rep.eigenvalues, rep.shares):
        j = int(np.argmin(np.abs(vals - lam)))
        own, _ = st.eigenvector_shares(vecs[:, j], {"x": slice(0, 2)})
        np.testing.assert_allclose(row, own, atol=1e-12)


def test_arnoldi_seeded_runs_repeat_to_the_last_digit():
    n = 120
    rng = np.random.default_rng(12)
    A = sps.diags(-np.linspace(0.1, 20.0, n)) + sps.random(n, n, density=0.05,
                                                          random_state=4) * 0.1
    x = ca.SX.sym("x", n)
    F = ca.Function("lin", [x], [ca.mtimes(ca.DM(A.toarray()), x)])
    exact = np.linalg.eigvals(A.toarray())
    for op in (A.tocsc(), st.jvp(F, rng.standard_normal(n))):
        one, two = st.arnoldi(op, 4, "LR"), st.arnoldi(op, 4, "LR")
        assert one.converged and one.seed == 0 and one.n_converged == 4
        np.testing.assert_array_equal(one.values, two.values)
        np.testing.assert_array_equal(one.vectors, two.vectors)
        np.testing.assert_array_equal(one.residuals, two.residuals)
        assert one.products == two.products >= 4
        for z in one.values:
            assert np.min(np.abs(exact - z)) < 1e-10
        assert one.residuals.max() < 1e-10 and one.max_relative_residual < 1e-9
        # A true residual, from the operator itself.
        v = one.vectors[:, 0]
        assert one.residuals[0] == pytest.approx(
            np.linalg.norm(A @ v - one.values[0] * v) / np.linalg.norm(v), abs=1e-13)
    other = st.arnoldi(A, 4, "LR", seed=1)
    np.testing.assert_allclose(np.sort_complex(other.values), np.sort_complex(one.values),
                               atol=1e-9)
    v0 = np.random.default_rng(0).standard_normal(n)
    given = st.arnoldi(A, 4, "LR", v0=v0, seed=99)  # v0 wins over seed
    np.testing.assert_array_equal(given.values, st.arnoldi(A, 4, "LR").values)
    assert given.seed is None
    d = given.to_dict()
    import json
    assert json.loads(json.dumps(d))["converged"] is True and len(d["residuals"]) == 4
    with pytest.raises(ValueError, match="k must be an integer"):
        st.arnoldi(A, n - 1)
    with pytest.raises(ValueError, match="v0 must be"):
        st.arnoldi(A, 2, v0=np.ones(3))


def test_arnoldi_no_convergence_is_reported_not_raised():
    # Three isolated eigenvalues on the right, the fourth inside a cluster of 200: with
    # three restarts ARPACK gets the isolated three only.
    A = np.diag(np.r_[np.linspace(-2.0, -1.0, 200), [3.0, 2.9, 2.85]])
    res = st.arnoldi(A, 4, "LR", ncv=9, maxiter=3)
    assert not res.converged and res.n_converged == 3 and "No convergence" in res.message
    np.testing.assert_allclose(np.sort(res.values.real), [2.85, 2.9, 3.0], atol=1e-10)
    assert res.residuals.shape == (3,) and res.residuals.max() < 1e-8
    assert res.to_dict()["converged"] is False
    again = st.arnoldi(A, 4, "LR", ncv=9, maxiter=3)
    np.testing.assert_array_equal(res.values, again.values)
    none = st.arnoldi(np.random.default_rng(7).standard_normal((300, 300)), 6, ncv=14,
                      maxiter=1)
    assert not none.converged and none.n_converged == 0 and none.residuals.size == 0
    assert none.max_relative_residual is None
    # eigen_report: the converged values, flagged; a converged unstable value still
    # proves instability, an all-stable partial spectrum decides nothing.
    rep = st.eigen_report(A, k=4, which="LR", ncv=9, maxiter=3)
    assert rep.arnoldi is not None and not rep.arnoldi.converged
    assert rep.eigenvalues.size == 3 and not rep.complete
    assert st.lyapunov_verdict(rep).verdict == "unstable"
    rep = st.eigen_report(-A - 4.0, k=4, which="LR", ncv=9, maxiter=3)
    v = st.lyapunov_verdict(rep)
    assert v.verdict == "inconclusive" and "did not converge" in v.reason
    assert rep.to_dict()["arnoldi"]["n_converged"] == rep.eigenvalues.size
    assert st.eigen_report(A).arnoldi is None  # dense: no Arnoldi run

def test_lyapunov_verdicts():
    blocks = {"p": [0], "w": [1, 2]}
    assert st.lyapunov_verdict(st.eigen_report(np.diag([-1.0, -2, -3]), blocks)).verdict \
        == "stable"
    v = st.lyapunov_verdict(st.eigen_report(np.diag([-1.0, 1e-3, -3]), blocks))
    assert v.verdict == "unstable" and v.n_unstable == 1
    v = st.lyapunov_verdict(st.eigen_report(np.diag([-1.0, 0.0, 0.0]), blocks))
    assert v.verdict == "inconclusive" and v.n_neutral == 2
    assert "w 2" in v.reason and v.neutral_blocks == {"p": 0.0, "w": 2.0}
    assert v.to_dict()["verdict"] == "inconclusive"


@pytest.mark.slow
def test_quadratic_lyapunov_certificate_and_rejection():
    rng = np.random.default_rng(4)
    M = rng.standard_normal((8, 8))
    A = M - (np.linalg.eigvals(M).real.max() + 0.5) * np.eye(8)
    cert = st.quadratic_lyapunov(A)
    assert cert.valid and cert.min_eig_P > 0 and cert.max_eig_dV < 0
    assert cert.residual < 1e-10
    np.testing.assert_allclose(A.T @ cert.P + cert.P @ A, -np.eye(8), atol=1e-9)
    Q = np.diag(np.arange(1.0, 9.0))
    assert st.quadratic_lyapunov(A, Q).valid
    with pytest.raises(ValueError, match="not Hurwitz"):
        st.quadratic_lyapunov(A + 10 * np.eye(8))
    with pytest.raises(ValueError, match="not Hurwitz"):
        st.quadratic_lyapunov(np.array([[0.0, 1.0], [-1.0, 0.0]]))


# ---------------------------------------------------------------- Floquet

def _rotating_linear(Bs):
    """x' = A(t) x, A(t) = Omega + R(t) B R(t)^T per 2x2 block: monodromy e^{2 pi B}."""
    t, x = ca.SX.sym("t"), ca.SX.sym("x", 2 * len(Bs))
    R = ca.vertcat(ca.horzcat(ca.cos(t), -ca.sin(t)), ca.horzcat(ca.sin(t), ca.cos(t)))
    Om = ca.DM([[0, -1], [1, 0]])
    parts = [ca.mtimes(Om + ca.mtimes([R, ca.DM(B), R.T]), x[2 * i:2 * i + 2])
             for i, B in enumerate(Bs)]
    return ca.Function("rot", [t, x], [ca.vertcat(*parts)])


def test_floquet_linear_periodic_system_known_monodromy():
    B = np.array([[-0.1, 0.5], [0.0, -0.3]])
    flow = st.period_flow(_rotating_linear([B]), 2 * np.pi, substeps=400,
                          time_dependent=True)
    rep = st.floquet_multipliers(flow, [0.0, 0.0], [], period=2 * np.pi)
    assert rep.trivial is None and rep.method == "dense"
    np.testing.assert_allclose(rep.multipliers, np.exp(2 * np.pi * np.array([-0.1, -0.3])),
                               rtol=1e-7)
    np.testing.assert_allclose(rep.exponents.real, [-0.1, -0.3], atol=1e-8)
    # Finite-difference monodromy (the shared checker's differences) agrees.
    fd = _fd_jacobian(flow, [np.zeros((2, 1)), np.zeros((0, 1))], 0, 0, 1e-5)
    np.testing.assert_allclose(st.jacobian(flow, [0.0, 0.0], []), fd, rtol=1e-6, atol=1e-9)


def test_floquet_arnoldi_vs_dense_vs_exact():
    rng = np.random.default_rng(5)
    Bs = [np.array([[a, rng.uniform(-1, 1)], [0.0, a - 0.05]])
          for a in -np.linspace(0.02, 0.6, 10)]
    flow = st.period_flow(_rotating_linear(Bs), 2 * np.pi, substeps=300,
                          time_dependent=True)
    exact = np.sort(np.exp(2 * np.pi * np.concatenate([np.diag(B) for B in Bs])))[::-1]
    x0 = np.zeros(20)
    dense = st.floquet_multipliers(flow, x0, [])
    arn = st.floquet_multipliers(flow, x0, [], k=4)
    assert dense.method == "dense" and arn.method == "arnoldi"
    np.testing.assert_allclose(np.abs(dense.multipliers), exact, rtol=1e-6)
    np.testing.assert_allclose(arn.multipliers.real, exact[:4], rtol=1e-6)
    np.testing.assert_allclose(arn.multipliers.imag, 0, atol=1e-8)
    assert dense.arnoldi is None and arn.arnoldi.converged and arn.arnoldi.seed == 0
    assert arn.arnoldi.max_relative_residual < 1e-8
    assert arn.to_dict()["arnoldi"]["converged"] is True
    np.testing.assert_array_equal(st.floquet_multipliers(flow, x0, [], k=4).multipliers,
                                  arn.multipliers)


def test_floquet_hopf_limit_cycle():
    z = ca.SX.sym("z", 2)
    r2 = z[0] ** 2 + z[1] ** 2
    F = ca.Function("hopf", [z], [ca.vertcat(z[0] - z[1] - z[0] * r2,
                                             z[0] + z[1] - z[1] * r2)])
    flow = st.period_flow(F, 2 * np.pi, substeps=400)
    rep = st.floquet_multipliers(flow, [1.0, 0.0], [], autonomous=True, period=2 * np.pi)
    assert rep.closure < 1e-8
    assert rep.trivial_error < 1e-8
    mu = rep.nontrivial
    assert mu.size == 1
    assert mu[0].real == pytest.approx(np.exp(-4 * np.pi), rel=1e-5)
    fd = _fd_jacobian(flow, [np.array([[1.0], [0.0]]), np.zeros((0, 1))], 0, 0, 1e-6)
    fd_mu = np.sort(np.abs(np.linalg.eigvals(fd)))
    assert fd_mu[1] == pytest.approx(1.0, abs=1e-7)
    assert fd_mu[0] == pytest.approx(np.exp(-4 * np.pi), abs=1e-8)
    assert rep.to_dict()["trivial"] == rep.trivial


# ---------------------------------------------------------------- the arm

def _fd_arm_A(q, dq, q_eq, b_c, h=1e-6):
    """Independent route: central differences of the numeric Arm.accel (no AD)."""
    arm, field = Arm(), np.array([[0.0, -b_c], [b_c, 0.0]])   # (6.1)/(7.8), by hand

    def f(s):
        force = field @ (arm.jacobian(s[:2]) @ s[2:])
        return np.r_[s[2:], arm.accel(s[:2], s[2:], q_eq, force)]

    s0 = np.r_[q, dq]
    return np.column_stack([(f(s0 + h * e) - f(s0 - h * e)) / (2 * h) for e in np.eye(4)])


@pytest.mark.parametrize("b_c,velocity", [(0.0, None), (40.0, None), (-40.0, None),
                                          (40.0, (0.8, -1.1))])
def test_arm_linearisation_matches_finite_differences(b_c, velocity):
    q = np.array([0.4, 1.7])
    sys = al.arm_linearisation(None, q, {"b_c": b_c}, velocity)
    dq = np.zeros(2) if velocity is None else np.array(velocity)
    arm = Arm()
    force = np.array([[0.0, -b_c], [b_c, 0.0]]) @ (arm.jacobian(q) @ dq)
    # recover q_eq from zero acceleration: K (q_eq - q) = B dq + C dq - J^T F
    K, Bm = np.array(ArmParams().K), np.array(ArmParams().B)
    q_eq = q + np.linalg.solve(K, Bm @ dq + arm.coriolis(q, dq) @ dq - arm.jacobian(q).T @ force)
    np.testing.assert_allclose(arm.accel(q, dq, q_eq, force), 0, atol=1e-10)
    fd = _fd_arm_A(q, dq, q_eq, b_c)
    np.testing.assert_allclose(sys.A, fd, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.sort_complex(sys.poles()),
                               np.sort_complex(np.linalg.eigvals(fd)), rtol=1e-6)
    assert sys.ninputs == 2 and sys.noutputs == 2 and sys.nstates == 4
    np.testing.assert_allclose(sys.C[:, :2], arm.jacobian(q), rtol=1e-12)


def test_arm_poles_over_workspace_stable_and_damped():
    w = al.arm_poles_over_workspace(n=2, field={"b_c": 40.0})
    assert w.poles.shape == (4, 4) and w.positions.shape == (4, 2)
    assert (w.poles.real < 0).all()
    assert ((w.zeta > 0) & (w.zeta <= 1 + 1e-12)).all() and (w.wn > 0).all()
    assert len(w.to_dict()["poles"]) == 4


def test_critical_curl_gain_at_rest_none_in_motion_finite():
    rest = al.critical_curl_gain(limit=300.0, n_scan=30)
    assert rest.positive is None and rest.negative is None
    moving = al.critical_curl_gain(speed=1.0, limit=300.0, n_scan=30, directions=4,
                                   tol=1e-2)
    for g in (moving.positive, moving.negative):
        assert g is not None and 0 < g < 300
    q = Arm().ik([0.0, 0.35])
    J = Arm().jacobian(q)
    worst = max(np.linalg.eigvals(al.arm_linearisation(None, q, {"b_c": moving.positive},
                                                       np.linalg.solve(J, v)).A).real.max()
                for v in np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], float))
    assert worst >= 0
    with pytest.raises(ValueError, match="speed must be >= 0"):
        al.critical_curl_gain(speed=-1.0)


def test_feedback_error_step_limit_brackets_the_unit_circle():
    from symmotor import Arm
    from symmotor.analysis.armlinear import feedback_error_step_limit
    q = Arm().ik([0.0, 0.35])
    free = feedback_error_step_limit(4.2, posture_q=q, field={"b_c": 0.0}, probes=())
    curl = feedback_error_step_limit(4.2, posture_q=q, field={"b_c": 40.0}, probes=())
    assert 0 < curl.alpha_limit < free.alpha_limit < 1
    lo = feedback_error_step_limit(4.2, posture_q=q, probes=(0.9 * free.alpha_limit,
                                                            1.1 * free.alpha_limit))
    rho = list(lo.spectral_radius.values())
    assert rho[0] < 1 < rho[1]
    # doubling ||g||^2 halves the step-size limit (the loop depends on alpha ||g||^2)
    double = feedback_error_step_limit(8.4, posture_q=q, probes=())
    assert double.alpha_limit == pytest.approx(free.alpha_limit / 2, rel=1e-9)
