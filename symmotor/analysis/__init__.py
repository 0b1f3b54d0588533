"""Stability analysis: equilibria, spectra, Lyapunov certificates, cycle maps, the
lambda map, gating regimes, rest-point maps, the learning-loop boundary, continuation and
bifurcations, the stability of a reach, outcomes of two-context runs, the context evidence
of the forward models, the two-state model.

The names imported here are the entry points of the analyses. Result types (e.g.
:class:`~symmotor.analysis.stability.spectrum.EigenReport`), constants and names that
only mean something beside their module (``twostate.fit``, ``retention.trace``,
``simplified.rhs``) are used from their modules: ``from symmotor.analysis import
twostate``.
"""
from symmotor.analysis.stability import (EquilibriumError, arnoldi, classify_eigenvalues,
                                         eigen_report, eigenvector_shares, find_equilibrium,
                                         floquet_multipliers, jacobian, jvp,
                                         lyapunov_verdict, period_flow, quadratic_lyapunov)
from symmotor.analysis.armlinear import (arm_linearisation, arm_poles_over_workspace,
                                         critical_curl_gain, feedback_error_step_limit,
                                         learning_loop_boundary, learning_loop_map,
                                         propose_step_sizes)
from symmotor.analysis.atrest import at_rest_equilibrium, at_rest_problem, continuous_form
from symmotor.analysis.restspectrum import (arm_block_spectrum, at_rest_spectrum,
                                            boundary_layer_spectrum, dense_spectrum,
                                            low_rank_spectrum, neutral_count)
from symmotor.analysis.cyclemap import CycleMap, cycle_spectrum, iterate_cycles, periodic_cycle
from symmotor.analysis.fixedpoint import newton_fixed_point
from symmotor.analysis.lambdamap import (GatingTangent, lambda_cycle_map,
                                         lambda_cycle_multiplier, lambda_fixed_point)
from symmotor.analysis.regimes import GatingCycle, field_ramp, gating_regimes
from symmotor.analysis.restpoint import confirm_hopf, rest_point_map
from symmotor.analysis.continuation import (continue_equilibria, continue_fixed_points,
                                            continue_special_point, numeric_function)
from symmotor.analysis.simplified import (SimplifiedParams, SimplifiedSystem,
                                          equilibrium_responsibility, thesis_eigenvalues)
from symmotor.analysis.diagnostics import forward_jacobian_check
from symmotor.analysis.retention import classify_outcome
from symmotor.analysis.evidence import command_sensitivity, context_evidence
from symmotor.analysis.reach import ReachMonitor, reach_stability

__all__ = [
    # stability
    "jacobian", "jvp", "find_equilibrium", "EquilibriumError", "classify_eigenvalues",
    "eigenvector_shares", "arnoldi", "eigen_report", "lyapunov_verdict",
    "quadratic_lyapunov", "period_flow", "floquet_multipliers",
    # armlinear
    "arm_linearisation", "arm_poles_over_workspace", "critical_curl_gain",
    "feedback_error_step_limit", "propose_step_sizes", "learning_loop_map",
    "learning_loop_boundary",
    # atrest, restspectrum
    "at_rest_spectrum", "continuous_form", "at_rest_problem", "at_rest_equilibrium",
    "neutral_count", "low_rank_spectrum", "dense_spectrum", "boundary_layer_spectrum",
    "arm_block_spectrum",
    # cyclemap, fixedpoint, lambdamap
    "CycleMap", "iterate_cycles", "cycle_spectrum", "periodic_cycle", "newton_fixed_point",
    "lambda_cycle_map", "lambda_fixed_point", "GatingTangent", "lambda_cycle_multiplier",
    # regimes, restpoint
    "GatingCycle", "gating_regimes", "field_ramp", "rest_point_map", "confirm_hopf",
    # continuation
    "continue_equilibria", "continue_fixed_points", "continue_special_point",
    "numeric_function",
    # simplified, diagnostics, retention, reach
    "SimplifiedParams", "SimplifiedSystem", "thesis_eigenvalues",
    "equilibrium_responsibility", "forward_jacobian_check", "classify_outcome",
    "context_evidence", "command_sensitivity",
    "reach_stability", "ReachMonitor",
]
