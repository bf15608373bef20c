"""The calibration file: a strict-JSON record of a :class:`~ranger_est.fusion.calibration_record.
Calibration` and the log it came from (format in ``docs/datasets.md``).

::

    {"format": "ranger_est.calibration", "version": 1,
     "source": {"log": "walk.mcap", "sha256": "<64 hex digits>"},
     "hardware": "ranger-2008", "release_tick": 2000,
     "parameters": {"gyro_offset_outer_rad_s": {"value": 0.0497, "sigma": 0.0009,
                                                "unit": "rad/s", "method": "...", "reason": null},
                    ...every name of PARAMETERS...}}

Written atomically (:func:`~ranger_est.datasets.atomic.atomic_output`); read back with every
field checked (:func:`read_calibration`): a bad file is one :class:`CalibrationFileError` line
naming the file and the field.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

from .. import strict_json
from ..fusion.base import EstimatorContext
from ..fusion.calibration_record import PARAMETERS, CalibratedValue, Calibration
from ..sensors.profiles import PROFILES
from .atomic import atomic_output

FORMAT = "ranger_est.calibration"
VERSION = 1
#: Versions this reader accepts.
READABLE_VERSIONS = (1,)
#: Largest calibration file read, bytes (a real one is about 4 kB).
MAX_BYTES = 1 << 20


class CalibrationFileError(ValueError):
    """A calibration file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class CalibrationFile:
    """A calibration read from (or for) a file.

    Attributes
    ----------
    calibration : Calibration
    source_log : str
        File name of the log it was estimated from.
    source_sha256 : str
        That log's SHA-256, hex.
    path : str or None
        Where it was read from.
    sha256 : str or None
        The calibration file's own SHA-256, hex (recorded by the commands that use it).
    """

    calibration: Calibration
    source_log: str
    source_sha256: str
    path: str | None = None
    sha256: str | None = None

    def provenance(self) -> dict:
        """What a command's JSON records of the calibration it used."""
        return {"file": self.path, "sha256": self.sha256, "source_log": self.source_log,
                "source_sha256": self.source_sha256}


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes, hex (read in 1 MB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def calibration_document(cal: CalibrationFile) -> dict:
    """The JSON document of a calibration file (module docstring)."""
    c = cal.calibration
    parameters = {}
    for name, (unit, _) in PARAMETERS.items():
        v = c.values[name]
        parameters[name] = {"value": v.value, "sigma": v.sigma, "unit": unit, "method": v.method,
                            "reason": v.reason}
    return {"format": FORMAT, "version": VERSION,
            "source": {"log": cal.source_log, "sha256": cal.source_sha256},
            "hardware": c.hardware, "release_tick": c.release_tick, "parameters": parameters}


def write_calibration(path: str | os.PathLike, cal: CalibrationFile, *, force: bool = False) -> None:
    """Write ``cal`` to ``path`` atomically; an existing file needs ``force``."""
    text = strict_json.dumps(calibration_document(cal)) + "\n"
    with atomic_output(path, force=force, text=True) as f:
        f.write(text)


def _fail(path, field: str, problem: str):
    raise CalibrationFileError(f"{path}: {field}: {problem}")


def _get(path, obj: dict, key: str, where: str, kinds: tuple, *, nullable: bool = False):
    field = f"{where}.{key}" if where else key
    if key not in obj:
        _fail(path, field, "missing")
    value = obj[key]
    if value is None and nullable:
        return None
    if isinstance(value, bool) or not isinstance(value, kinds):
        names = " or ".join(k.__name__ for k in kinds) + (" or null" if nullable else "")
        _fail(path, field, f"must be {names}, got {type(value).__name__} {value!r}")
    return value


def _parameter(path, entry, name: str) -> CalibratedValue:
    where = f"parameters.{name}"
    if not isinstance(entry, dict):
        _fail(path, where, f"must be an object, got {type(entry).__name__}")
    value = _get(path, entry, "value", where, (int, float), nullable=True)
    sigma = _get(path, entry, "sigma", where, (int, float), nullable=True)
    unit = _get(path, entry, "unit", where, (str,))
    method = _get(path, entry, "method", where, (str,))
    reason = _get(path, entry, "reason", where, (str,), nullable=True)
    if unit != PARAMETERS[name][0]:
        _fail(path, f"{where}.unit", f"must be {PARAMETERS[name][0]!r}, got {unit!r}")
    if (value is None) != (sigma is None):
        _fail(path, where, "value and sigma must both be numbers or both null")
    if value is None:
        if not reason:
            _fail(path, f"{where}.reason", "a parameter not identified needs a reason")
        return CalibratedValue.not_identified(method, reason)
    if not math.isfinite(value):
        _fail(path, f"{where}.value", f"must be finite, got {value!r}")
    if not (math.isfinite(sigma) and sigma >= 0.0):
        _fail(path, f"{where}.sigma", f"must be finite and >= 0, got {sigma!r}")
    return CalibratedValue(float(value), float(sigma), method)


def read_calibration(path: str | os.PathLike) -> CalibrationFile:
    """Read and check a calibration file (:class:`CalibrationFileError` on anything wrong)."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_BYTES:
            _fail(p, "file", f"{size} bytes, more than a calibration file's {MAX_BYTES}")
        data = p.read_bytes()
    except OSError as exc:
        raise CalibrationFileError(f"{p}: cannot read: {exc.strerror or exc}") from None
    try:
        doc = strict_json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise CalibrationFileError(f"{p}: not strict JSON: {exc}") from None
    if not isinstance(doc, dict):
        _fail(p, "document", f"must be a JSON object, got {type(doc).__name__}")
    if _get(p, doc, "format", "", (str,)) != FORMAT:
        _fail(p, "format", f"must be {FORMAT!r}, got {doc['format']!r}")
    version = _get(p, doc, "version", "", (int,))
    if version not in READABLE_VERSIONS:
        _fail(p, "version", f"{version} is not a known version (this reader: "
                            f"{', '.join(map(str, READABLE_VERSIONS))})")
    source = _get(p, doc, "source", "", (dict,))
    log = _get(p, source, "log", "source", (str,))
    sha = _get(p, source, "sha256", "source", (str,))
    if len(sha) != 64 or any(c not in "0123456789abcdef" for c in sha):
        _fail(p, "source.sha256", f"must be 64 lower-case hex digits, got {sha!r}")
    hardware = _get(p, doc, "hardware", "", (str,))
    if hardware not in PROFILES:
        _fail(p, "hardware", f"unknown profile {hardware!r}; known: {', '.join(PROFILES)}")
    release = _get(p, doc, "release_tick", "", (int,), nullable=True)
    if release is not None and release < 0:
        _fail(p, "release_tick", f"must be >= 0, got {release}")
    parameters = _get(p, doc, "parameters", "", (dict,))
    unknown = sorted(set(parameters) - set(PARAMETERS))
    if unknown:
        _fail(p, f"parameters.{unknown[0]}", f"unknown parameter; known: {', '.join(PARAMETERS)}")
    values = {}
    for name in PARAMETERS:
        if name not in parameters:
            _fail(p, f"parameters.{name}", "missing")
        values[name] = _parameter(p, parameters[name], name)
    return CalibrationFile(Calibration(values, hardware, release), log, sha, str(p), file_sha256(p))


def calibrated_context(context: EstimatorContext, cal: CalibrationFile | None) -> EstimatorContext:
    """``context`` with the calibration of ``cal`` (unchanged for None); a calibration made on
    another hardware profile than the log's is refused (:class:`CalibrationFileError`)."""
    if cal is None:
        return context
    if cal.calibration.hardware != context.hardware:
        raise CalibrationFileError(f"{cal.path}: hardware: the calibration is for {cal.calibration.hardware!r} "
                                   f"but the log is {context.hardware!r}")
    return replace(context, calibration=cal.calibration)
