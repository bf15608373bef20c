"""Named scenarios: deterministic datasets (truth through the sensor suite into raw frames).

``generate(name, seed, seconds)`` returns a :class:`~ranger_est.datasets.dataset.Dataset`; the
same name, seed and duration give the same bytes. Each scenario records its parameters, the
seed and the library version in the dataset's metadata.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .dataset import Dataset


@dataclass(frozen=True)
class Scenario:
    """A registered scenario: its generator ``make(seed, seconds) -> Dataset`` and a summary."""

    name: str
    make: Callable[[int, float], Dataset]
    summary: str


_SCENARIOS: dict[str, Scenario] = {}


def available() -> dict[str, str]:
    """Scenario names and one-line summaries, in registration order."""
    return {name: s.summary for name, s in _SCENARIOS.items()}


def generate(name: str, seed: int, seconds: float) -> Dataset:
    """Generate scenario ``name`` for ``seconds`` of robot time from ``seed``."""
    try:
        scenario = _SCENARIOS[name]
    except KeyError:
        known = ", ".join(_SCENARIOS) or "none"
        raise ValueError(f"unknown scenario {name!r}; registered: {known}") from None
    if not (seconds > 0.0) or seconds == float("inf"):
        raise ValueError(f"seconds must be a positive finite duration, got {seconds!r}")
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return scenario.make(seed, float(seconds))
