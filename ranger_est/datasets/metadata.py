"""The metadata a log carries: how it was made, with which parameters, seed and library version.

It is stored as one MCAP metadata record named ``ranger_est`` written before the first chunk (so
a crash keeps it). MCAP metadata maps strings to strings: each value is the JSON text of one
entry of :func:`ranger_est.datasets.schema.metadata_schema`. Parameter records (frozen
dataclasses such as :class:`ranger_est.model.RobotParameters`) are stored as
``{"__dataclass__": "module.Class", "fields": {...}}`` and rebuilt on reading; tuples, numpy
arrays and non-finite floats are tagged so the round trip is exact.

Every value is strict JSON (RFC 8259, which has no NaN or infinity; ``jq`` and most parsers reject
Python's bare ``NaN``/``Infinity`` tokens): a non-finite float is the tagged object
``{"__float__": "nan"}`` (``"inf"``, ``"-inf"``), read back as the same float, and the writer
refuses a bare token (:func:`record_text`). Logs written with such tokens (a value that bypassed
the tags) still read: the reader takes ``NaN``, ``Infinity`` and ``-Infinity`` as those floats.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
from dataclasses import dataclass, field
from functools import cache
from typing import TYPE_CHECKING

import numpy as np

from .. import __version__
from ..errors import LogError
from .schema import READABLE_VERSIONS, SCHEMA_VERSION

if TYPE_CHECKING:  # annotations only: importing the sensor package loads numba
    from ..model.parameters import RobotParameters
    from ..sensors.parameters import SensorSuiteParameters

#: Name of the MCAP metadata record.
METADATA_NAME = "ranger_est"


def to_jsonable(value):
    """Turn parameter records and their values into JSON-compatible data (see module docs)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        cls = type(value)
        return {
            "__dataclass__": f"{cls.__module__}.{cls.__qualname__}",
            "fields": {
                f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)
            },
        }
    if isinstance(value, np.ndarray):
        return {"__ndarray__": to_jsonable(value.tolist()), "dtype": value.dtype.str}
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return {"__float__": repr(value)}
    if isinstance(value, tuple):
        return {"__tuple__": [to_jsonable(v) for v in value]}
    if isinstance(value, list):
        return [to_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise TypeError(f"cannot store a {type(value).__name__} in log metadata: {value!r}")


#: Tags of encoded values (see :func:`to_jsonable`) and the keys each tagged object has.
_TAGS = {
    "__dataclass__": {"__dataclass__", "fields"},
    "__ndarray__": {"__ndarray__", "dtype"},
    "__float__": {"__float__"},
    "__tuple__": {"__tuple__"},
}
_FLOAT_TEXTS = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def record_text(value) -> str:
    """The strict JSON text of one metadata entry (:func:`to_jsonable`, sorted keys); a non-finite
    float that escaped the ``__float__`` tag is an error, never a ``NaN`` token."""
    return json.dumps(to_jsonable(value), sort_keys=True, allow_nan=False)


@cache
def field_classes() -> dict[str, tuple[type, ...]]:
    """The parameter-record classes each metadata field may hold.

    ``robot`` / ``nominal_robot`` hold a :class:`~ranger_est.model.RobotParameters`,
    ``sensors`` / ``nominal_sensors`` a :class:`~ranger_est.sensors.SensorSuiteParameters`,
    ``scenario_parameters`` (and the values of its dict) the generators' own records; ``notes``
    none. Inside a record, a field holds a record of its default's class only. Nothing else is
    ever built from a log.
    """
    from ..control.lqr import BalanceDesign
    from ..loop.config import ClosedLoopConfig
    from ..model.parameters import RobotParameters
    from ..sensors.parameters import SensorSuiteParameters
    from ..sim.balance_truth import BalanceDisturbance
    from ..sim.encoder_calibration import EncoderCalibrationParameters
    from ..sim.gait import GaitParameters

    scenario = (BalanceDesign, BalanceDisturbance, ClosedLoopConfig, EncoderCalibrationParameters,
                GaitParameters, RobotParameters, SensorSuiteParameters)
    return {
        "robot": (RobotParameters,),
        "nominal_robot": (RobotParameters,),
        "sensors": (SensorSuiteParameters,),
        "nominal_sensors": (SensorSuiteParameters,),
        "scenario_parameters": scenario,
    }


def from_jsonable(value, allowed: tuple[type, ...] = (), where: str = "metadata"):
    """Inverse of :func:`to_jsonable`, checking every tag.

    Parameters
    ----------
    value
        JSON-decoded data.
    allowed : tuple of classes
        Parameter-record classes that may be built here (:func:`field_classes`); any other
        ``__dataclass__`` is an error.
    where : str
        What ``value`` is, named in error messages (``metadata field robot.m_b``).

    Raises
    ------
    LogError
        A malformed tag (``{"__tuple__": 5}``, an unknown or non-numeric ``__ndarray__`` dtype,
        a ``__float__`` other than inf, -inf, nan), a record of a class the field does not take,
        or a record whose fields do not fit its class.
    """
    if isinstance(value, list):
        return [from_jsonable(v, allowed, f"{where}[{i}]") for i, v in enumerate(value)]
    if not isinstance(value, dict):
        return value
    tag = next((t for t in _TAGS if t in value), None)
    if tag is None:
        return {k: from_jsonable(v, allowed, f"{where}.{k}") for k, v in value.items()}
    extra = sorted(set(value) - _TAGS[tag])
    if extra:
        raise LogError(f"{where}: a {tag} value has the unknown key(s) {', '.join(extra)}")
    body = value[tag]
    if tag == "__dataclass__":
        return _build_record(body, value.get("fields", {}), allowed, where)
    if tag == "__ndarray__":
        return _build_array(body, value.get("dtype"), where)
    if tag == "__float__":
        if body not in _FLOAT_TEXTS:
            raise LogError(f"{where}: __float__ holds {body!r}; it takes 'inf', '-inf' or 'nan'")
        return _FLOAT_TEXTS[body]
    if not isinstance(body, list):
        raise LogError(f"{where}: __tuple__ holds a {_json_type(body)}, not a list")
    return tuple(from_jsonable(v, allowed, f"{where}[{i}]") for i, v in enumerate(body))


def _json_type(value) -> str:
    names = {dict: "object", list: "list", str: "string", bool: "boolean", type(None): "null"}
    return names.get(type(value), "number")


def _build_array(data, dtype_text, where: str) -> np.ndarray:
    try:
        dtype = np.dtype(dtype_text) if isinstance(dtype_text, str) else None
    except (TypeError, ValueError):
        dtype = None
    if dtype is None or dtype.kind not in "biuf" or dtype.shape or dtype.itemsize > 16:
        raise LogError(f"{where}: __ndarray__ dtype {dtype_text!r} is not a numeric scalar type")
    try:
        return np.array(from_jsonable(data, (), where), dtype=dtype)
    except (TypeError, ValueError, OverflowError) as exc:
        raise LogError(f"{where}: __ndarray__ data do not fit dtype {dtype_text} ({exc})") from None


#: Parameter records that moved since logs first named them: old path -> current path (logs
#: written before a move still read; new logs name the current path).
MOVED_CLASSES = {
    "ranger_est.sim.closed_loop.ClosedLoopConfig": "ranger_est.loop.ClosedLoopConfig",
    "ranger_est.sim.closed_loop.HandlingProcedure": "ranger_est.loop.HandlingProcedure",
    "ranger_est.sim.closed_loop.ModelError": "ranger_est.loop.ModelError",
    "ranger_est.sim.actuator.ActuatorParameters": "ranger_est.loop.ActuatorParameters",
}


def _resolve(path, where: str) -> type:
    if not isinstance(path, str):
        raise LogError(f"{where}: __dataclass__ holds a {_json_type(path)}, not a class name")
    path = MOVED_CLASSES.get(path, path)
    module_name, _, qualname = path.rpartition(".")
    if not (module_name == "ranger_est" or module_name.startswith("ranger_est.")):
        raise LogError(f"{where}: names the class {path!r}, which is not part of ranger_est")
    try:
        obj = importlib.import_module(module_name)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError, ValueError):
        raise LogError(f"{where}: names the class {path!r}, which this library lacks") from None
    return obj


def _build_record(path, fields, allowed: tuple[type, ...], where: str):
    cls = _resolve(path, where)
    if cls not in allowed:
        takes = " or ".join(c.__name__ for c in allowed) if allowed else "no parameter record"
        raise LogError(f"{where}: holds a {path}; this field takes {takes}")
    if not isinstance(fields, dict):
        raise LogError(f"{where}: the fields of {cls.__name__} are a {_json_type(fields)}, not an object")
    init = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(fields) - set(init))
    if unknown:
        raise LogError(f"{where}: {cls.__name__} has no field(s) {', '.join(unknown)}")
    kwargs = {}
    for name, value in fields.items():
        default = _default(init[name])
        inner = (type(default),) if dataclasses.is_dataclass(default) else ()
        kwargs[name] = _like(from_jsonable(value, inner, f"{where}.{name}"), default, f"{where}.{name}")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise LogError(f"{where}: invalid {cls.__name__} ({exc})") from None


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _like(value, default, where: str):
    """``value`` checked against the type of the field's default (a float field takes an int)."""
    if default is None or dataclasses.is_dataclass(default):
        return value
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif isinstance(default, tuple):
        ok = isinstance(value, tuple)
        kinds = {type(d) for d in default}
        if ok and len(kinds) == 1 and default and not dataclasses.is_dataclass(default[0]):
            value = tuple(_like(v, default[0], f"{where}[{i}]") for i, v in enumerate(value))
    else:
        ok = isinstance(value, type(default))
    if not ok:
        expected = type(default).__name__
        raise LogError(f"{where}: holds {_describe(value)}; the field takes a {expected}")
    return value


def _describe(value) -> str:
    text = repr(value)
    return f"the {type(value).__name__} {text[:60]}{'...' if len(text) > 60 else ''}"


@dataclass(frozen=True)
class LogMetadata:
    """How a log was made (the ``ranger_est`` metadata record, schema ``metadata.v1``).

    Attributes
    ----------
    source : str
        ``"scenario"``, ``"csv"``, ``"ranger-daq"``, ``"replay"`` or ``"salvage"``.
    scenario, seed, seconds : str, int, float or None
        Scenario name, generator seed and requested duration (s), when generated.
    mode : str
        ``"balance"`` or ``"walking"``: the mapping an estimator should use.
    tick_period_ms : float or None
        Nominal tick period, ms.
    robot, sensors : parameter records or None
        The true robot and sensor-suite parameters the frames were generated with.
    nominal_robot, nominal_sensors : parameter records or None
        What an estimator should believe (``replay`` passes them in the ``EstimatorContext``).
    scenario_parameters : parameter record, dict or None
        The scenario generator's own parameters.
    notes : dict
        Free-form facts (import mapping, replay policy counts, salvage report, ...).
    library_version, schema_version : str, int
        The writer's ``ranger_est`` version and log-schema version.
    """

    source: str
    scenario: str | None = None
    seed: int | None = None
    seconds: float | None = None
    mode: str = "balance"
    tick_period_ms: float | None = None
    robot: RobotParameters | None = None
    sensors: SensorSuiteParameters | None = None
    nominal_robot: RobotParameters | None = None
    nominal_sensors: SensorSuiteParameters | None = None
    scenario_parameters: object | None = None
    notes: dict = field(default_factory=dict)
    library_version: str = __version__
    schema_version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        if self.mode not in ("balance", "walking"):
            raise ValueError(f"LogMetadata.mode must be 'balance' or 'walking', got {self.mode!r}")

    def to_document(self, topics: dict[int, str]) -> dict:
        """The JSON-decoded metadata document (what ``metadata.v1.json`` validates)."""
        doc = {f.name: to_jsonable(getattr(self, f.name)) for f in dataclasses.fields(self)}
        doc["topics"] = {str(k): v for k, v in sorted(topics.items())}
        return doc

    def to_record(self, topics: dict[int, str]) -> dict[str, str]:
        """The MCAP metadata map: each value the JSON text of one document entry."""
        return {k: json.dumps(v, sort_keys=True, allow_nan=False) for k, v in self.to_document(topics).items()}

    @classmethod
    def from_record(cls, record: dict[str, str]) -> tuple[LogMetadata, dict[int, str]]:
        """Parse an MCAP metadata map; returns the metadata and the channel id -> topic map (older
        logs' bare ``NaN``/``Infinity`` tokens read as those floats: module docstring)."""
        doc = {}
        for key, text in record.items():
            try:
                doc[key] = json.loads(text)
            except (json.JSONDecodeError, RecursionError) as exc:
                detail = exc if isinstance(exc, json.JSONDecodeError) else "nested too deeply"
                raise LogError(f"the {METADATA_NAME} metadata field {key} is not valid JSON ({detail})") from None
        return cls.from_document(doc)

    @classmethod
    def from_document(cls, doc) -> tuple[LogMetadata, dict[int, str]]:
        """Check and build a JSON-decoded metadata document (what :meth:`to_document` gives).

        Every entry is type-checked against ``metadata.v1.json`` and the parameter records
        against :func:`field_classes`; a problem is a one-line :class:`LogError` naming the field.
        """
        if not isinstance(doc, dict):
            raise LogError(f"the {METADATA_NAME} metadata is a JSON {_json_type(doc)}, not an object")
        version = doc.get("schema_version")
        if isinstance(version, bool) or version not in READABLE_VERSIONS:
            raise LogError(
                f"log schema version {version!r} is not readable by ranger_est {__version__} "
                f"(reads {', '.join(map(str, READABLE_VERSIONS))})"
            )
        missing = [k for k in ("source", "library_version") if k not in doc]
        if missing:
            raise LogError(f"the {METADATA_NAME} metadata record lacks {', '.join(missing)}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(doc) - known - {"topics"})
        if unknown:
            raise LogError(f"the {METADATA_NAME} metadata record has unknown key(s) {', '.join(unknown)}")
        classes = field_classes()
        values = {}
        try:
            for name, value in doc.items():
                if name == "topics":
                    continue
                where = f"metadata field {name}"
                values[name] = _checked_field(name, from_jsonable(value, classes.get(name, ()), where),
                                              classes.get(name, ()), where)
        except RecursionError:
            raise LogError(f"the {METADATA_NAME} metadata is nested too deeply") from None
        try:
            meta = cls(**values)
        except ValueError as exc:
            raise LogError(f"the {METADATA_NAME} metadata is invalid ({exc})") from None
        return meta, _topics(doc.get("topics", {}))


#: JSON types of the metadata's plain fields (``metadata.v1.json``); None means null allowed.
_FIELD_TYPES: dict[str, tuple] = {
    "source": (str,),
    "library_version": (str,),
    "schema_version": (int,),
    "scenario": (str, None),
    "seed": (int, None),
    "seconds": (int, float, None),
    "mode": (str,),
    "tick_period_ms": (int, float, None),
    "notes": (dict,),
}


#: Numeric fields that must be positive (a duration, a tick period) or, for the seed, not negative.
_POSITIVE = {"seconds", "tick_period_ms", "seed"}


def _checked_field(name: str, value, classes: tuple[type, ...], where: str):
    if name in _FIELD_TYPES:
        types = _FIELD_TYPES[name]
        ok = (value is None and None in types) or (
            not isinstance(value, bool) and isinstance(value, tuple(t for t in types if t is not None))
        )
        if ok and value is not None and name in _POSITIVE:
            ok = math.isfinite(value) and value > 0 if float in types else value >= 0
        if not ok:
            raise LogError(f"{where}: holds {_describe(value)}; see metadata.v1.json")
        return float(value) if isinstance(value, int) and float in types else value
    if name == "scenario_parameters" and isinstance(value, dict):
        return value
    if value is not None and not isinstance(value, classes):
        takes = " or ".join(c.__name__ for c in classes)
        raise LogError(f"{where}: holds {_describe(value)}; the field takes a {takes} or null")
    return value


def _topics(topics) -> dict[int, str]:
    """The channel map ``{"1": "/ranger/frames", ...}`` with its ids as ints (MCAP: uint16)."""
    if not isinstance(topics, dict):
        raise LogError(f"metadata field topics: holds a JSON {_json_type(topics)}; it maps channel ids to topics")
    out = {}
    for key, topic in topics.items():
        if not (key.isdigit() and 0 < int(key) < 1 << 16) or not isinstance(topic, str):
            raise LogError(
                f"metadata field topics: {key!r}: {topic!r} is not a channel id (1-65535) and a topic"
            )
        out[int(key)] = topic
    return out
