"""Output files that appear whole or not at all, and never replace a file without ``force``."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from ..errors import OutputExistsError


def check_output(path: str | os.PathLike, force: bool) -> Path:
    """Refuse an existing ``path`` unless ``force``; returns it as a :class:`~pathlib.Path`."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"output {path} is a directory")
    if path.exists() and not force:
        raise OutputExistsError(f"output {path} already exists")
    return path


@contextmanager
def atomic_output(path: str | os.PathLike, *, force: bool, text: bool = False) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success fsync it and rename it onto ``path``.

    If the body raises (or the process dies), ``path`` is untouched and the temporary file is
    removed (a killed process can leave only a hidden ``.NAME.*.part`` file, never a half
    ``path``). Missing parent directories are created.

    Parameters
    ----------
    path : path-like
        Final output path.
    force : bool
        Allow replacing an existing file.
    text : bool
        Open in text mode (UTF-8, ``newline=""`` for CSV) instead of binary.
    """
    path = check_output(path, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        with os.fdopen(fd, "w" if text else "wb", **({"encoding": "utf-8", "newline": ""} if text else {})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        check_output(path, force)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
