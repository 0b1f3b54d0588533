"""The test suite, a package: test modules import their helpers as ``tests.NAME``
(``tests.derivcheck``, ``tests.fault_points``, ``tests.reference_controllers``,
``tests.sweep_sections``) and share the fixtures of ``tests/conftest.py``."""
