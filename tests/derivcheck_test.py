"""The derivative checker itself: it passes on a correct function and catches a wrong one."""
import casadi as ca
import numpy as np
import pytest

from tests.derivcheck import check_derivatives


def test_passes_on_smooth_function():
    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2)
    f = ca.Function("f", [x, y], [ca.sin(x) * ca.sum1(y), ca.vertcat(x[0] * y[1], ca.exp(y[0]))])
    check_derivatives(f, [np.array([0.1, -0.4, 1.0]), np.array([0.3, 2.0])])


def test_catches_a_wrong_derivative():
    # stop_diff hides half of d(z*z)/dz from AD: finite differences must disagree.
    z = ca.MX.sym("z", 2)
    broken = ca.Function("broken", [z], [z * ca.stop_diff(z, 1)])
    with pytest.raises(AssertionError):
        check_derivatives(broken, [np.array([1.5, -0.7])])
