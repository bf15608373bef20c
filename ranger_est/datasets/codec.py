"""Flat JSON encoding of record arrays, one message per record (rules in :mod:`.schema`).

NaN floats are omitted, infinite floats are omitted and named in the ``nonfinite`` string, and
every other value is written in its shortest round-trip decimal form (``orjson``, whose float
printing and parsing are several times faster than the standard library's, which matters at
tens of thousands of messages per second), so decoding gives back the same bits. Decoding works
on a block of messages at once (one parse per block) and fills the columns of a structured
array.
"""

from __future__ import annotations

import json
import math

import numpy as np
import orjson

from ..errors import LogError
from .schema import FIELD_ALIASES, FIELD_TABLES, NONFINITE_KEY, OPTIONAL_DEFAULTS

_dumps = orjson.dumps


def _not_json(token: str):
    raise ValueError(f"{token} is not JSON")

# Python types of the decoded JSON values a number or integer field accepts (not bool, which
# Python counts as an int: JSON Schema does not).
_NUMERIC_TYPES = frozenset({int, float})

#: Largest |t_ms|: its log time, t_ms in ns, must fit MCAP's uint64 (about 584 years).
MAX_T_MS = (2**64 - 1) // 1_000_000


def integer_range(dtype: str, name: str) -> tuple[int, int]:
    """Values an integer field may take: +-:data:`MAX_T_MS` for ``t_ms``, else its dtype's range
    (``u1``: 0..255, as the schema files say)."""
    if name == "t_ms":
        return -MAX_T_MS, MAX_T_MS
    info = np.iinfo(np.dtype(dtype))
    return int(info.min), int(info.max)


class RecordCodec:
    """Encoder/decoder of one message kind (``frame``, ``truth``, ``estimate``, ``error``, ``extra``).

    Parameters
    ----------
    kind : str
        A key of :data:`ranger_est.datasets.schema.FIELD_TABLES`.
    """

    def __init__(self, kind: str) -> None:
        fields, time_field = FIELD_TABLES[kind]
        self.kind = kind
        self.time_field = time_field
        self.names = tuple(f.name for f in fields)
        self.dtype = np.dtype([(f.name, f.dtype) for f in fields])
        self.float_names = tuple(f.name for f in fields if f.dtype.startswith("f"))
        self.defaults = dict(OPTIONAL_DEFAULTS.get(kind, {}))
        self.aliases = dict(FIELD_ALIASES.get(kind, {}))
        self._by_alias = {old: new for new, old in self.aliases.items()}
        self.required = tuple(
            f.name for f in fields
            if (f.name == time_field or not f.dtype.startswith("f")) and f.name not in self.defaults
        )
        self._int_range = {
            f.name: integer_range(f.dtype, f.name) for f in fields if not f.dtype.startswith("f")
        }

    # ----------------------------------------------------------------------------- encoding
    def encode_values(self, values: tuple) -> bytes:
        """One message from the values of one record, in field order (``record.item()``)."""
        text = _dumps({n: v for n, v in zip(self.names, values, strict=True) if v == v})
        if b":null" in text:  # orjson writes infinities as null; NaN was already left out
            text = self._encode_with_infinities(values)
        return text

    def encode_rows(self, rows: list[tuple]) -> list[bytes]:
        """Messages of many records given as value tuples in field order."""
        encode = self.encode_values
        return [encode(r) for r in rows]

    def _encode_with_infinities(self, values: tuple) -> bytes:
        doc = {n: v for n, v in zip(self.names, values, strict=True) if v == v}
        bad = [(n, v) for n, v in doc.items() if isinstance(v, float) and math.isinf(v)]
        for name, _ in bad:
            if name in self.required:
                raise ValueError(f"{self.kind} field {name} is infinite; it must be finite")
            del doc[name]
        doc[NONFINITE_KEY] = ";".join(f"{n}={'+' if v > 0 else '-'}inf" for n, v in bad)
        return _dumps(doc)

    def encode(self, records: np.ndarray) -> list[bytes]:
        """One message per record of a structured array with (at least) this kind's fields."""
        if self.time_field in self.float_names:
            t = records[self.time_field]
            if not np.all(np.isfinite(t)):
                bad = int(np.flatnonzero(~np.isfinite(t))[0])
                raise ValueError(f"{self.kind} record {bad}: {self.time_field} is not finite")
        if records.dtype.names != self.names:
            records = records[list(self.names)]
        return self.encode_rows(records.tolist())

    # ----------------------------------------------------------------------------- decoding
    def decode(self, payloads: list[bytes], where: str) -> np.ndarray:
        """Decode a block of messages into a structured array of :attr:`dtype`.

        Parameters
        ----------
        payloads : list of bytes
            The messages' JSON texts.
        where : str
            Where the block comes from (topic and byte offset), used in error messages.

        Raises
        ------
        LogError
            A message is not JSON, lacks a required field or holds a non-number.
        """
        try:
            docs = orjson.loads(b"[" + b",".join(payloads) + b"]")
        except orjson.JSONDecodeError:
            docs = [self._loads_one(p, i, where) for i, p in enumerate(payloads)]
        return self.from_docs(docs, where)

    def _loads_one(self, payload: bytes, index: int, where: str) -> dict:
        try:
            return orjson.loads(payload)
        except orjson.JSONDecodeError as exc:
            error = exc
        try:  # valid JSON orjson cannot hold (an integer beyond 64 bits): the field check names it
            return json.loads(payload, parse_constant=_not_json)
        except (ValueError, RecursionError):
            raise LogError(f"{where}: message {index} of the block is not valid JSON ({error})") from None

    def from_docs(self, docs: list, where: str) -> np.ndarray:
        """Fill a structured array from decoded JSON objects (absent float fields become NaN).

        Values are checked against the message schema (:func:`.schema.message_schema`): a
        ``number`` field takes an integer or a float, an ``integer`` field an integer (or a
        float with no fraction, as JSON Schema allows) within its dtype's range; a boolean, a
        string or anything else is an error naming the field and the message's index in the
        block.
        """
        out = np.empty(len(docs), dtype=self.dtype)
        if not all(isinstance(d, dict) for d in docs):
            raise LogError(f"{where}: a {self.kind} message is not a JSON object")
        for name in self.names:
            if name in self.required:
                try:
                    column = [d[name] for d in docs]
                except KeyError:
                    raise LogError(self._missing(docs, where)) from None
            elif name in self.defaults:
                default = self.defaults[name]
                column = [d.get(name, default) for d in docs]
            elif name in self.aliases:  # a version-1 message names the field without its unit
                old = self.aliases[name]
                column = [d[name] if name in d else d.get(old) for d in docs]
            else:
                column = [d.get(name) for d in docs]
            self._check_types(name, column, docs, where)
            try:
                out[name] = np.array(column, dtype=float if name in self.float_names else None)
            except (TypeError, ValueError, OverflowError):
                optional = name not in self.required
                bad = next(
                    (v for v in column if not (isinstance(v, int | float) or (optional and v is None))),
                    column[0],
                )
                raise LogError(f"{where}: {self.kind} field {name} holds {bad!r}, not a number") from None
        for i, d in enumerate(docs):
            marks = d.get(NONFINITE_KEY)
            if marks:
                self._apply_nonfinite(out, i, marks, where)
        return out

    def _check_types(self, name: str, column: list, docs: list, where: str) -> None:
        """Raise naming the first value of a column that its schema type does not allow."""
        is_float = name in self.float_names
        optional_float = is_float and name not in self.required
        allowed = _NUMERIC_TYPES | {type(None)} if optional_float else _NUMERIC_TYPES
        if not set(map(type, column)) <= allowed:
            i = next(i for i, v in enumerate(column) if type(v) not in allowed)
            self._bad_value(name, i, column[i], docs, where, "a number" if is_float else "an integer")
        if is_float:
            return
        lo, hi = self._int_range[name]
        values = np.asarray(column, dtype=np.float64)
        ok = np.isfinite(values) & (values == np.floor(values)) & (values >= lo) & (values < hi + 1.0)
        if not ok.all():
            i = int(np.argmin(ok))
            self._bad_value(name, i, column[i], docs, where, f"an integer in [{lo}, {hi}]")

    def _bad_value(self, name: str, i: int, value, docs: list, where: str, want: str) -> None:
        t = docs[i].get(self.time_field)
        at = f" ({self.time_field} {t!r})" if name != self.time_field and isinstance(t, int | float) else ""
        raise LogError(f"{where}: {self.kind} message {i} of the block{at}: field {name} holds {value!r} "
                       f"({type(value).__name__}); the schema wants {want}")

    def _missing(self, docs: list, where: str) -> str:
        missing = sorted({n for d in docs for n in self.required if n not in d})
        return f"{where}: {self.kind} message(s) lack the required field(s) {', '.join(missing)}"

    def _apply_nonfinite(self, out: np.ndarray, i: int, marks, where: str) -> None:
        if type(marks) is not str:
            raise LogError(f"{where}: {NONFINITE_KEY} of a {self.kind} message holds {marks!r:.40}, not a string")
        for mark in marks.split(";"):
            name, _, value = mark.partition("=")
            name = self._by_alias.get(name, name)
            if name not in self.float_names or value not in ("+inf", "-inf"):
                raise LogError(f"{where}: bad {NONFINITE_KEY} entry {mark!r} in a {self.kind} message")
            out[name][i] = np.inf if value == "+inf" else -np.inf


_CODECS: dict[str, RecordCodec] = {}


def codec(kind: str) -> RecordCodec:
    """The shared codec of ``kind``."""
    if kind not in _CODECS:
        _CODECS[kind] = RecordCodec(kind)
    return _CODECS[kind]
