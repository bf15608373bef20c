"""Robot and sensor parameter overrides of a generated scenario (``dataset generate --set``).

An override is a dotted path into one of three parameter records and a value:

=================== ====================================================== ======================
root                record                                                  example
=================== ====================================================== ======================
``robot``           :class:`~ranger_est.model.parameters.RobotParameters`:  ``robot.m_b=2.6``
                    the simulated robot (its truth)
``nominal_robot``   the robot the log tells estimators they run on          ``nominal_robot.b=0.2``
                    (default: ``robot`` after its overrides)
``sensors``         :class:`~ranger_est.sensors.parameters.                 ``sensors.hardware.
                    SensorSuiteParameters` (``nominal`` constants and       gyro_outer.noise_
                    true ``hardware`` imperfections)                       density_rad_s_rthz=1e-3``
=================== ====================================================== ======================

The rest of each path is the field names of the nested frozen dataclasses, exactly as they are
defined. A value is coerced to its field's type (float, int, bool, str, or a tuple of those);
the records validate it in their ``__post_init__``. Every error is one line naming the path
(unknown field: the fields that exist there).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from ..errors import ParameterError
from ..model.parameters import RobotParameters
from ..sensors.parameters import SensorSuiteParameters

ROOTS = ("robot", "nominal_robot", "sensors")


@dataclass(frozen=True)
class ScenarioParameters:
    """The parameters a scenario generates with.

    Attributes
    ----------
    robot : RobotParameters
        The simulated robot (before any foot mass a scenario adds).
    nominal_robot : RobotParameters
        The robot the log's metadata gives estimators as their model.
    sensors : SensorSuiteParameters
        The sensor suite simulated (its nominal half is what estimators read).
    overrides : dict
        The overrides applied, path -> value as coerced (empty for the defaults); recorded in
        the log's metadata notes.
    """

    robot: RobotParameters = dataclasses.field(default_factory=RobotParameters)
    nominal_robot: RobotParameters = dataclasses.field(default_factory=RobotParameters)
    sensors: SensorSuiteParameters = dataclasses.field(default_factory=SensorSuiteParameters)
    overrides: dict = dataclasses.field(default_factory=dict)


def parse_assignments(texts: Iterable[str]) -> dict[str, str]:
    """``["robot.m_b=2.6", ...]`` -> ``{"robot.m_b": "2.6"}`` (a path given twice is an error)."""
    out: dict[str, str] = {}
    for text in texts:
        path, sep, value = text.partition("=")
        path = path.strip()
        if not sep or not path or not value.strip():
            raise ParameterError(f"--set {text!r}: expected PATH=VALUE, e.g. robot.m_b=2.6")
        if path in out:
            raise ParameterError(f"--set {path} is given twice")
        out[path] = value.strip()
    return out


_EXPECTED = {bool: "true or false", int: "an integer", float: "a number"}


def _coerce(value, current, path: str):
    """``value`` (a string from the command line, or a Python value) as the type of ``current``."""
    if isinstance(value, str) and not isinstance(current, str):
        try:
            value = json.loads(value)
        except json.JSONDecodeError:
            if value.lower() in ("inf", "+inf", "-inf", "nan"):
                value = float(value)
            else:
                raise ParameterError(f"{path}: expected {_EXPECTED.get(type(current), 'a list')}, "
                                     f"got {value!r}") from None
    kind = type(current)
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ParameterError(f"{path}: expected true or false, got {value!r}")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            raise ParameterError(f"{path}: expected an integer, got {value!r}")
        return int(value)
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f"{path}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"{path}: expected a finite number, got {value!r}")
        return value
    if isinstance(current, str):
        if not isinstance(value, str):
            raise ParameterError(f"{path}: expected a string, got {value!r}")
        return value
    if isinstance(current, tuple):
        if not isinstance(value, list | tuple) or (current and len(value) != len(current)):
            raise ParameterError(f"{path}: expected a list of {len(current)} values, got {value!r}")
        return tuple(_coerce(v, c, f"{path}[{i}]") for i, (v, c) in enumerate(zip(value, current, strict=True)))
    raise ParameterError(f"{path}: a {kind.__name__} field cannot be set from the command line")


def _replace_path(record, names: list[str], value, path: str):
    """``record`` with the field at ``names`` set to ``value`` (nested ``dataclasses.replace``)."""
    fields = [f.name for f in dataclasses.fields(record)]
    name = names[0]
    if name not in fields:
        where = path.rsplit(".", len(names))[0]
        raise ParameterError(f"{path}: {where} ({type(record).__name__}) has no field {name!r}; "
                             f"its fields: {', '.join(fields)}")
    current = getattr(record, name)
    if len(names) == 1:
        if dataclasses.is_dataclass(current):
            raise ParameterError(f"{path} is a {type(current).__name__}; set one of its fields "
                                 f"({', '.join(f.name for f in dataclasses.fields(current))})")
        new = _coerce(value, current, path)
    elif dataclasses.is_dataclass(current):
        new = _replace_path(current, names[1:], value, path)
    else:
        raise ParameterError(f"{path}: {name} is a {type(current).__name__}, not a record")
    try:
        return dataclasses.replace(record, **{name: new})
    except ValueError as exc:  # the record's own validation
        raise ParameterError(f"{path}={value}: {exc}") from None


def resolve(overrides: Mapping[str, object] | None = None) -> ScenarioParameters:
    """The scenario parameters with ``overrides`` (path -> value or string) applied.

    ``robot.*`` is applied first; ``nominal_robot`` starts from the result, so that estimators
    are told the simulated robot unless ``nominal_robot.*`` says otherwise.
    """
    overrides = dict(overrides or {})
    records = {"robot": RobotParameters(), "sensors": SensorSuiteParameters()}
    applied: dict[str, object] = {}
    order = sorted(overrides, key=lambda p: ROOTS.index(p.split(".")[0]) if p.split(".")[0] in ROOTS else -1)
    for path in order:
        root, *names = path.split(".")
        if root not in ROOTS:
            raise ParameterError(f"{path}: unknown parameter record {root!r}; use one of {', '.join(ROOTS)}")
        if not names or not all(names):
            raise ParameterError(f"{path}: name a field, e.g. robot.m_b or sensors.nominal.gyro.codes_per_rad_s")
        if root == "nominal_robot" and "nominal_robot" not in records:
            records["nominal_robot"] = records["robot"]
        records[root] = _replace_path(records[root], names, overrides[path], path)
        applied[path] = _value_at(records[root], names)
    nominal = records.get("nominal_robot", records["robot"])
    return ScenarioParameters(records["robot"], nominal, records["sensors"], applied)


def _value_at(record, names: list[str]):
    for name in names:
        record = getattr(record, name)
    return list(record) if isinstance(record, tuple) else record
