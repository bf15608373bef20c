"""Flat arrays of the compiled kernels, laid out from field tables (no slot numbered by hand).

A kernel keeps its constants and state in flat float or integer arrays: numba passes them cheaply
and they stay shared with the Python object that owns them. :func:`layout` turns a field table
(name, length, meaning; in order) into a named tuple of offsets, ``SIZE`` being the array's
length. Kernels index with it (``P[PARAMS.DT_S]``); numba folds the global named tuple into
constants, so the access costs what a literal index does. The meanings become the layout's
docstring.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Sequence


def layout(typename: str, table: Sequence[tuple[str, int, str]]):
    """A named tuple ``typename`` of the offsets of ``table``'s fields, plus ``SIZE``.

    Parameters
    ----------
    typename : str
        Name of the layout (and of its named-tuple class).
    table : sequence of (name, length, meaning)
        Fields in array order; ``length`` >= 1 (a block of several slots starts at its offset).
    """
    names = [name for name, _, _ in table]
    if len(set(names)) != len(names) or "SIZE" in names:
        raise ValueError(f"layout {typename}: field names must be unique and not SIZE")
    offsets, at = [], 0
    for name, length, _ in table:
        if not (isinstance(length, int) and length >= 1):
            raise ValueError(f"layout {typename}: field {name} needs a length >= 1, got {length!r}")
        offsets.append(at)
        at += length
    cls = namedtuple(typename, [*names, "SIZE"])
    cls.__doc__ = f"Offsets of the {typename} array ({at} slots):\n\n" + "\n".join(
        f"* ``{name}`` ({length} slot{'s' if length > 1 else ''}): {meaning}"
        for name, length, meaning in table)
    return cls(*offsets, at)
