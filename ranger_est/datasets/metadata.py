"""The metadata a log carries: how it was made, with which parameters, seed and library version.

It is stored as one MCAP metadata record named ``ranger_est`` written before the first chunk (so
a crash keeps it). MCAP metadata maps strings to strings: each value is the JSON text of one
entry of :func:`ranger_est.datasets.schema.metadata_schema`. Parameter records (frozen
dataclasses such as :class:`ranger_est.model.RobotParameters`) are stored as
``{"__dataclass__": "module.Class", "fields": {...}}`` and rebuilt on reading; tuples, numpy
arrays and non-finite floats are tagged so the round trip is exact.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
from dataclasses import dataclass, field

import numpy as np

from .. import __version__
from ..errors import LogError
from .schema import READABLE_VERSIONS, SCHEMA_VERSION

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


def from_jsonable(value):
    """Inverse of :func:`to_jsonable`; only ``ranger_est`` dataclasses are rebuilt."""
    if isinstance(value, list):
        return [from_jsonable(v) for v in value]
    if not isinstance(value, dict):
        return value
    if "__dataclass__" in value:
        return _build_dataclass(value["__dataclass__"], value.get("fields", {}))
    if "__ndarray__" in value:
        return np.array(from_jsonable(value["__ndarray__"]), dtype=value["dtype"])
    if "__float__" in value:
        return float(value["__float__"])
    if "__tuple__" in value:
        return tuple(from_jsonable(v) for v in value["__tuple__"])
    return {k: from_jsonable(v) for k, v in value.items()}


def _build_dataclass(path: str, fields: dict):
    module_name, _, qualname = path.rpartition(".")
    if not (module_name == "ranger_est" or module_name.startswith("ranger_est.")):
        raise LogError(f"metadata names the class {path!r}, which is not part of ranger_est")
    try:
        obj = importlib.import_module(module_name)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError):
        raise LogError(f"metadata names the class {path!r}, which this library lacks") from None
    if not dataclasses.is_dataclass(obj):
        raise LogError(f"metadata names {path!r}, which is not a parameter record")
    known = {f.name for f in dataclasses.fields(obj)}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise LogError(f"metadata for {path} has unknown field(s) {', '.join(unknown)}")
    try:
        return obj(**{k: from_jsonable(v) for k, v in fields.items()})
    except (TypeError, ValueError) as exc:
        raise LogError(f"metadata for {path} is invalid: {exc}") from None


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
    robot: object | None = None
    sensors: object | None = None
    nominal_robot: object | None = None
    nominal_sensors: object | None = None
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
        return {k: json.dumps(v, sort_keys=True) for k, v in self.to_document(topics).items()}

    @classmethod
    def from_record(cls, record: dict[str, str]) -> tuple[LogMetadata, dict[int, str]]:
        """Parse an MCAP metadata map; returns the metadata and the channel id -> topic map."""
        try:
            doc = {k: json.loads(v) for k, v in record.items()}
        except json.JSONDecodeError as exc:
            raise LogError(f"the {METADATA_NAME} metadata record is not valid JSON ({exc})") from None
        version = doc.get("schema_version")
        if version not in READABLE_VERSIONS:
            raise LogError(
                f"log schema version {version!r} is not readable by ranger_est {__version__} "
                f"(reads {', '.join(map(str, READABLE_VERSIONS))})"
            )
        missing = [k for k in ("source", "library_version") if k not in doc]
        if missing:
            raise LogError(f"the {METADATA_NAME} metadata record lacks {', '.join(missing)}")
        topics = {int(k): v for k, v in doc.pop("topics", {}).items()}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(doc) - known)
        if unknown:
            raise LogError(f"the {METADATA_NAME} metadata record has unknown key(s) {', '.join(unknown)}")
        return cls(**{k: from_jsonable(v) for k, v in doc.items()}), topics
