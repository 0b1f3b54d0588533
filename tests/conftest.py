"""Fixtures shared by the test modules.

``quick_models`` / ``quick_ik``
    The quick kinematic nets of the controller (:func:`symmotor.recipes.controller_ik`
    with ``quick=True``, seed 0), trained once per session into a temporary folder.
``pair``
    A fresh :func:`symmotor.recipes.random_pair`: two modules of 64-node nets with
    weights seeded by 0 (forward ``0.05 N(0, 1)``, inverse ``0.01 N(0, 1)``), lambda =
    (0.5, 0.5), sigma^2 = (0.3, 0.72), soft-max gating. Test modules that need other
    numbers call :func:`~symmotor.recipes.random_pair` or
    :func:`~symmotor.recipes.random_modules` with them.
"""
import pytest

from symmotor.recipes import controller_ik, random_pair


@pytest.fixture(scope="session")
def quick_models(tmp_path_factory):
    """The folder of the session's quick kinematic nets (``controller/`` inside, trained
    on first use by :func:`quick_ik`)."""
    return tmp_path_factory.mktemp("quick-models")


@pytest.fixture(scope="session")
def quick_ik(quick_models):
    """The quick inverse kinematic net psi_k, trained once per session. Shared: use it in
    controllers, do not train it."""
    return controller_ik(quick_models, quick=True)


@pytest.fixture
def pair():
    """A new seeded two-module controller (:func:`symmotor.recipes.random_pair`)."""
    return random_pair()
