"""The one derivative checker every test uses (in the spirit of CasADi's own tests).

:func:`check_derivatives` compares, for every input/output pair of a ``casadi.Function``,
the AD Jacobian, a forward-mode directional derivative and a reverse-mode adjoint against
central finite differences at a given point.
"""
import casadi as ca
import numpy as np


def _fd_jacobian(f, args, i, j, h):
    x0 = np.asarray(args[i], float).ravel(order="F")
    cols = []
    for k in range(x0.size):
        outs = []
        for s in (+1, -1):
            xa = x0.copy()
            xa[k] += s * h
            a = list(args)
            a[i] = xa.reshape(f.size_in(i), order="F")
            outs.append(np.asarray(f.call(a)[j], float).ravel(order="F"))
        cols.append((outs[0] - outs[1]) / (2 * h))
    return np.column_stack(cols) if cols else np.zeros((f.numel_out(j), 0))


def check_derivatives(f, args, rtol=1e-6, atol=1e-8, h=1e-6, seed=0):
    """Assert that AD derivatives of ``f`` at ``args`` match central finite differences.

    Checks, for each input ``i`` and output ``j``: the Jacobian block, a forward-mode
    product ``J v`` and a reverse-mode product ``w^T J`` for random ``v`` and ``w``.
    """
    rng = np.random.default_rng(seed)
    args = [np.asarray(a, float).reshape(f.size_in(i), order="F") for i, a in enumerate(args)]
    fwd, rev = f.forward(1), f.reverse(1)
    nominal = f.call(args)
    sym = f.mx_in()
    outs = f.call(sym)
    for i in range(f.n_in()):
        for j in range(f.n_out()):
            fd = _fd_jacobian(f, args, i, j, h)
            jac = np.asarray(ca.Function("ad_jacobian", sym, [ca.jacobian(outs[j], sym[i])])
                             .call(args)[0], float)
            np.testing.assert_allclose(jac, fd, rtol=rtol, atol=atol,
                                       err_msg=f"{f.name()}: Jacobian d out{j} / d in{i}")
            v = [np.zeros(f.size_in(k)) for k in range(f.n_in())]
            v[i] = rng.standard_normal(f.size_in(i))
            out_f = fwd.call(args + nominal + v)[j]
            np.testing.assert_allclose(np.asarray(out_f, float).ravel(order="F"),
                                       fd @ v[i].ravel(order="F"), rtol=rtol, atol=atol,
                                       err_msg=f"{f.name()}: forward mode, in{i} out{j}")
            w = [np.zeros(f.size_out(k)) for k in range(f.n_out())]
            w[j] = rng.standard_normal(f.size_out(j))
            out_r = rev.call(args + nominal + w)[i]
            np.testing.assert_allclose(np.asarray(out_r, float).ravel(order="F"),
                                       fd.T @ w[j].ravel(order="F"), rtol=rtol, atol=atol,
                                       err_msg=f"{f.name()}: reverse mode, in{i} out{j}")
