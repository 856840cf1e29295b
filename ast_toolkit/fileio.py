"""Files written once, one way: atomic writes (a temporary file beside the target, fsync, rename) and
the one numpy-to-JSON codec.

Files are created with mode 0o666 less the process's umask, as ``open()`` creates them (so run
files and traces get the same permissions, 0o644 under the usual umask 022).
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np


def _create_temp(path: Path) -> tuple[int, Path]:
    """A new temporary file ``.NAME.XXXXXXXX.tmp`` beside ``path``: (descriptor, its path)."""
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue


def _discard(tmp: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)


def _sync_dir(folder: Path) -> None:
    """fsync a folder (a rename's durability); not every file system allows it."""
    with contextlib.suppress(OSError):
        dir_fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


@contextlib.contextmanager
def atomic_file(path: str | Path, sync_dir: bool = False) -> Iterator[BinaryIO]:
    """A binary file to write; on a clean exit it is fsynced and renamed onto ``path`` (on an error,
    deleted). ``sync_dir`` also fsyncs the folder after the rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _create_temp(path)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        _discard(tmp)
        raise
    if sync_dir:
        _sync_dir(path.parent)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` for a writer that opens the file by name itself; on a clean
    exit the file is fsynced and renamed onto ``path`` (on an error, deleted)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _create_temp(path)
    os.close(fd)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        _discard(tmp)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, fsync, rename)."""
    with atomic_file(path) as f:
        f.write(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


# -- JSON ---------------------------------------------------------------------------------------


def to_json(value: Any) -> Any:
    """Numpy arrays and scalars inside ``value`` (dicts, lists, tuples) as JSON lists and numbers, losslessly."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    return value


def json_default(value: Any) -> Any:
    """``json.dumps`` hook (``default=``): :func:`to_json` of a numpy array or scalar."""
    if isinstance(value, (np.ndarray, np.generic)):
        return to_json(value)
    raise TypeError(f"not JSON data: {value!r} ({type(value).__name__})")
