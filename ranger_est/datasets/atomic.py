"""Output files that appear whole or not at all, and never replace a file without ``force``.

An output is written to a hidden ``.NAME.XXXXXXXX.part`` beside it and renamed into place on
success. The writer holds an advisory lock (``flock``) on its part file until the rename; a
process that is killed leaves its part file behind, unlocked. The next write to the same name
removes such leftovers: every ``.NAME.XXXXXXXX.part`` that no process holds locked and that
was last modified over a second ago (a writer locks its file right after creating it). Where
``fcntl`` is missing (Windows) leftovers are not cleaned.
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from ..errors import OutputExistsError

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None

#: A part file this much older than its last write, and unlocked, is a dead writer's, s.
STALE_PART_AGE_S = 1.0
_RANDOM = re.compile(r"^[a-z0-9_]{8}$")  # tempfile.mkstemp's random names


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
    ``path``, and the next write to ``path`` removes it: module docs). Missing parent
    directories are created.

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
    remove_stale_parts(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    if fcntl is not None:
        fcntl.flock(fd, fcntl.LOCK_EX)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    renamed = False
    try:
        with os.fdopen(fd, "w" if text else "wb", **({"encoding": "utf-8", "newline": ""} if text else {})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
            if fcntl is not None:  # rename while the lock is held: no cleaner can take the file
                check_output(path, force)
                os.replace(tmp, path)
                renamed = True
        if not renamed:
            check_output(path, force)
            os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def remove_stale_parts(path: str | os.PathLike) -> list[Path]:
    """Remove the part files a killed writer left beside ``path`` (module docs); returns them."""
    path = Path(path)
    if fcntl is None:
        return []
    prefix, removed = f".{path.name}.", []
    try:
        names = os.listdir(path.parent)
    except OSError:
        return []
    for name in names:
        if not (name.startswith(prefix) and name.endswith(".part")):
            continue
        if not _RANDOM.match(name[len(prefix) : -len(".part")]):
            continue  # another output's part file (e.g. NAME.x's)
        part = path.parent / name
        try:
            if time.time() - part.stat().st_mtime < STALE_PART_AGE_S:
                continue
            fd = os.open(part, os.O_RDONLY)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # a live writer holds it
            os.close(fd)
            continue
        try:
            part.unlink()
            removed.append(part)
        except OSError:
            pass
        finally:
            os.close(fd)
    return removed
