"""symmotor: symbolic dynamics and stability analysis of a multi-context motor controller.

The arm, networks, gating and learning rules of the thesis "A Biologically Motivated
Paradigm for Heuristic Motor Control in Multiple Contexts", written once in CasADi; the
same expressions are integrated, differentiated and analysed.

The layers, each importing only the ones before it:

``symmotor.model``
    the plant: arm parameters and dynamics, force fields, reaches, integrators;
``symmotor.networks``
    Gaussian RBF networks, the kinematic and dynamic models;
``symmotor.control``
    gating strategies, the controller, its named state, protocols, training;
``symmotor.analysis``
    equilibria, spectra, Lyapunov certificates, cycle maps, continuation;
``symmotor.recipes``
    the thesis's set-ups as functions;
``symmotor.reproduce``
    the ``symmotor reproduce`` sections and report (nothing above imports it).

The names most experiments need are exported here; see "Your own experiment" in the
README for a whole run.
"""
from symmotor.analysis.restspectrum import AtRestAnalysis, at_rest_spectrum
from symmotor.analysis.continuation import (continue_equilibria, continue_fixed_points,
                                            continue_special_point)
from symmotor.analysis.cyclemap import CycleMap, cycle_spectrum
from symmotor.analysis.lambdamap import lambda_fixed_point
from symmotor.analysis.reach import ReachMonitor, reach_stability
from symmotor.analysis.stability import eigen_report, find_equilibrium, jacobian
from symmotor.control.controller import Controller, ControllerParams, Module
from symmotor.control.gating import (DEFAULT_STRATEGY, STRATEGIES, Bayes, Consolidating,
                                     Cued, Fixed, GatingParams, Pooled, Softmax, Strategy,
                                     get_strategy, register_strategy)
from symmotor.control.protocol import Block, Protocol
from symmotor.control.state import ControllerState
from symmotor.control.training import train, validate
from symmotor.model.arm import Arm
from symmotor.model.fields import NO_FIELD, Field, channel_field, curl_field, viscous_field
from symmotor.model.params import ArmParams, MoveParams, TargetParams
from symmotor.model.plant import Plant
from symmotor.model.simulate import openloop_reaches, rms_error
from symmotor.networks.rbf import Grid, RBFNet
from symmotor.recipes import (ALPHA, controller_ik, empty_module, sizes, task_controller,
                              thesis_task, tune_step_sizes)

__all__ = ["AtRestAnalysis", "at_rest_spectrum", "continue_equilibria",
           "continue_fixed_points", "continue_special_point", "CycleMap", "cycle_spectrum",
           "lambda_fixed_point", "ReachMonitor", "reach_stability", "eigen_report",
           "find_equilibrium", "jacobian",
           "Controller", "ControllerParams", "Module", "DEFAULT_STRATEGY", "STRATEGIES",
           "Bayes", "Consolidating", "Cued", "Fixed", "GatingParams", "Pooled", "Softmax",
           "Strategy", "get_strategy", "register_strategy", "Block", "Protocol",
           "ControllerState", "train", "validate", "Arm", "NO_FIELD", "Field",
           "channel_field", "curl_field", "viscous_field", "ArmParams", "MoveParams",
           "TargetParams", "Plant", "openloop_reaches", "rms_error", "Grid", "RBFNet",
           "ALPHA", "controller_ik", "empty_module", "sizes", "task_controller",
           "thesis_task", "tune_step_sizes"]
__version__ = "0.2.0"
