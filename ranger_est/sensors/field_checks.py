"""Range checks of the sensor parameter records' fields: a value outside its range is a
:class:`~ranger_est.errors.ParameterError` naming the record, the field, the range and the value."""

from __future__ import annotations

import math

from ..errors import ParameterError


def check(record: object, name: str, ok: bool, expected: str) -> None:
    if not ok:
        value = getattr(record, name)
        raise ParameterError(f"{type(record).__name__}.{name} must be {expected}, got {value!r}")


def finite(value: float) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)


def check_non_negative(record: object, *names: str) -> None:
    for name in names:
        value = getattr(record, name)
        check(record, name, finite(value) and value >= 0.0, "a finite number >= 0")


def check_positive(record: object, *names: str) -> None:
    for name in names:
        value = getattr(record, name)
        check(record, name, finite(value) and value > 0.0, "a finite number > 0")


def check_sign(record: object, *names: str) -> None:
    for name in names:
        check(record, name, getattr(record, name) in (-1, 1), "+1 or -1")
