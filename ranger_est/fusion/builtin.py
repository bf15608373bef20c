"""Importing this module registers every built-in estimator (one import line per module)."""

from . import complementary  # noqa: F401, I001
from . import ekf  # noqa: F401, I001
from . import legacy  # noqa: F401, I001
from . import oracle  # noqa: F401
