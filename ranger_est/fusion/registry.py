"""Estimators registered by name, for ``replay``, ``balance`` and ``bench``."""

from __future__ import annotations

from collections.abc import Callable

from .base import Estimator, EstimatorContext

_FACTORIES: dict[str, tuple[Callable[[EstimatorContext], Estimator], str]] = {}


def register(name: str, factory: Callable[[EstimatorContext], Estimator], summary: str) -> None:
    """Register ``factory(context) -> Estimator`` under ``name`` with a one-line summary."""
    if name in _FACTORIES:
        raise ValueError(f"an estimator named {name!r} is already registered")
    _FACTORIES[name] = (factory, summary)


def available() -> dict[str, str]:
    """Registered estimator names and their summaries, sorted by name."""
    _load_builtin()
    return {name: summary for name, (_, summary) in sorted(_FACTORIES.items())}


def create(name: str, context: EstimatorContext) -> Estimator:
    """Build the estimator registered as ``name``; unknown names list the known ones."""
    _load_builtin()
    try:
        factory, _ = _FACTORIES[name]
    except KeyError:
        known = ", ".join(sorted(_FACTORIES)) or "none"
        raise ValueError(f"unknown estimator {name!r}; registered: {known}") from None
    return factory(context)


def parse_names(text: str) -> list[str]:
    """Split a comma-separated list of estimator names and check each is registered."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError("no estimator named; give a comma-separated list such as legacy,ekf")
    known = available()
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown estimator(s) {', '.join(unknown)}; registered: {', '.join(known)}")
    return names


def _load_builtin() -> None:
    """Import the modules that register the built-in estimators (each registers on import)."""
    from . import builtin  # noqa: F401
