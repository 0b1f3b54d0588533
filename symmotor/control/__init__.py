"""The multi-module controller (chapter 5): gating strategies, the 5 ms step, the coupled
continuous system (chapter 8), protocols, training and validation, adaptation paradigms.

The names here are those an experiment calls; the helpers stay in their modules
(:mod:`symmotor.control.gating`, :mod:`symmotor.control.paradigms`, ...). Importing the
package registers the strategies of :mod:`symmotor.control.gating_variants` and
:mod:`symmotor.control.contextual`.
"""
from symmotor.control import contextual, gating_variants  # noqa: F401  (register strategies)
from symmotor.control.controller import Controller, ControllerParams, Module
from symmotor.control.coupled import StateLayout, coupled_function
from symmotor.control.gating import (DEFAULT_STRATEGY, STRATEGIES, Bayes, Consolidating, Cued,
                                     Fixed, GatingParams, Pooled, Softmax, Strategy,
                                     get_strategy, register_strategy)
from symmotor.control.paradigms import (CRITERIA, PARADIGM_SIZES, ParadigmSizes,
                                        adaptation_protocol, channel_phase, evaluate,
                                        evoked_protocols, exposure_protocol,
                                        interference_protocol, paradigm_plant,
                                        recovery_protocol, run_protocol, with_trials)
from symmotor.control.protocol import Block, Protocol
from symmotor.control.state import ControllerState
from symmotor.control.toy import two_context_toy
from symmotor.control.training import train, validate

__all__ = ["GatingParams", "Strategy", "Softmax", "Fixed", "Bayes", "Consolidating", "Pooled",
           "Cued", "DEFAULT_STRATEGY", "STRATEGIES", "register_strategy", "get_strategy",
           "ControllerState", "Controller", "ControllerParams", "Module", "StateLayout",
           "coupled_function", "Block", "Protocol", "train", "validate", "paradigm_plant",
           "with_trials", "channel_phase", "run_protocol", "ParadigmSizes", "PARADIGM_SIZES",
           "adaptation_protocol", "exposure_protocol", "interference_protocol",
           "recovery_protocol", "evoked_protocols", "CRITERIA", "evaluate",
           "two_context_toy"]
