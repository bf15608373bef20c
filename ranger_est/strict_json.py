"""Strict JSON text: every JSON document the package prints (``--json``) or writes as a file.

JSON (RFC 8259) has no NaN or infinity. Python's :mod:`json` writes them as the bare tokens
``NaN``/``Infinity``, which ``jq``, browsers and most parsers reject; here a non-finite number is
``null`` ("not available": a fall that did not happen, a spectrum with no peak). numpy scalars and
arrays become Python numbers and lists, tuples lists, mapping keys strings; anything else that
:mod:`json` cannot encode is an error (``allow_nan=False`` as the last guard: no path can emit a
``NaN`` token). A leaf module: it imports nothing of the package.
"""

from __future__ import annotations

import json
import math
from typing import Any


def jsonable(value: Any) -> Any:
    """``value`` with numpy values as Python ones, tuples as lists, keys as strings and every
    non-finite float as None (recursively through dicts, lists and tuples)."""
    if hasattr(value, "tolist") and not isinstance(value, str | bytes):
        value = value.tolist()  # numpy scalar or array
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value


def dumps(obj: Any, *, indent: int | None = 2, sort_keys: bool = False, ensure_ascii: bool = True) -> str:
    """Strict JSON text of ``obj`` (:func:`jsonable`; no trailing newline)."""
    return json.dumps(jsonable(obj), indent=indent, sort_keys=sort_keys, ensure_ascii=ensure_ascii,
                      allow_nan=False)


def _reject_constant(token: str):
    raise ValueError(f"{token} is not JSON (RFC 8259 has no NaN or infinity)")


def loads(text: str | bytes) -> Any:
    """Parse strict JSON: unlike :func:`json.loads`, ``NaN``, ``Infinity`` and ``-Infinity``
    tokens are an error (``ValueError``)."""
    return json.loads(text, parse_constant=_reject_constant)
