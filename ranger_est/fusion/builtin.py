"""Importing this module registers every built-in estimator (one import line per module)."""

from . import oracle  # noqa: F401
