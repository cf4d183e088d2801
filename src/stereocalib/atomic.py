"""Atomic file writes: write to a temporary file in the same folder, then rename over the target.

A killed process therefore never leaves a half-written file, and an existing file is replaced only by a
complete new one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from stereocalib.errors import StereocalibError

_UMASK = os.umask(0)
os.umask(_UMASK)


def check_writable(path: Path) -> None:
    """Raise a one-line StereocalibError when ``path`` cannot be a file: it is a folder, or a parent is a file."""
    if path.is_dir():
        raise StereocalibError(f"{path}: is a folder; give a file name")
    if path.exists() and not path.is_file():
        raise StereocalibError(
            f"{path}: exists and is not a regular file (a device, a socket, ...); choose another path"
        )
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise StereocalibError(
                    f"{parent}: is a file, not a folder, so {path} cannot be written; choose another path"
                )
            break


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open a temporary sibling of ``path`` for writing; on success rename it to ``path``."""
    path = Path(path)
    check_writable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:  # report the file the user named, not our temporary sibling
        raise OSError(e.errno, e.strerror, str(path)) from None
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the permissions open() would
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_open(path, "wb") as fh:
        fh.write(data)
