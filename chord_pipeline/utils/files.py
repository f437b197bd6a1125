"""Writing files and folders so that readers see either the old version or the complete new one.

- `atomic_file(path)` opens a hidden temporary file beside `path` for writing and renames it over `path` once the
  block completes; `atomic_write_bytes` is the one-call form for content already in memory.
- `staged_folder(destination)` yields a hidden sibling folder to fill and publishes it onto `destination` with
  `publish_folder`, which swaps out an existing folder without ever losing it.

Temporary names start with a dot, so file browsers and globs such as `*.png` skip them, and live in the
destination's own folder, because a rename is only atomic within one file system.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_file", "atomic_write_bytes", "publish_folder", "staged_folder"]


def _hidden_sibling(path: Path, kind: str) -> Path:
    """A fresh hidden name beside `path`: `.<name>.<kind>-<12 hex digits>`."""
    return path.with_name(f".{path.name}.{kind}-{secrets.token_hex(6)}")


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """Opens a file for binary writing that replaces `path` only once the `with` block completes.

    The content goes to a hidden temporary file in the destination's folder; on success it is flushed to disk and
    renamed over `path` with `os.replace`, on any error it is deleted and `path` is left as it was. Missing parent
    folders are created. The file gets the permissions a plain `open` would give it (the umask decides).

    Args:
        path: Destination file.

    Yields:
        The open temporary file (seekable, so `zipfile.ZipFile` can write to it).
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"`path` must be a str or os.PathLike, got {type(path).__name__}.")
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"`path` {str(path)!r} is a directory, expected a file path.")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _hidden_sibling(path, "tmp")
    # `os.open` with mode 0o666 lets the umask decide the final permissions, as a plain `open` would; `mkstemp`
    # would leave the published file readable by its owner only.
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    try:
        with os.fdopen(fd, "wb") as file:
            yield file
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Writes `data` to `path` atomically (see `atomic_file`).

    Args:
        path: Destination file. Missing parent folders are created.
        data: The complete file content.

    Returns:
        The destination as a `Path`.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ValueError(f"`data` must be bytes, got {type(data).__name__}.")
    with atomic_file(path) as file:
        file.write(data)
    return Path(path)


def publish_folder(staging: Path, destination: Path) -> None:
    """Renames the fully written `staging` folder to `destination`, swapping out an existing one.

    An existing `destination` is first renamed aside, and deleted only once `staging` has taken its place; if that
    rename fails, the old folder is moved back. Both folders must be on the same file system (siblings are).

    Args:
        staging: The complete new folder.
        destination: Where it should appear.
    """
    if not destination.exists():
        # On POSIX this fails if someone created a non-empty `destination` meanwhile, rather than merging.
        os.rename(staging, destination)
        return
    backup = _hidden_sibling(destination, "old")
    os.rename(destination, backup)
    try:
        os.rename(staging, destination)
    except BaseException:
        os.rename(backup, destination)
        raise
    shutil.rmtree(backup, ignore_errors=True)


@contextlib.contextmanager
def staged_folder(destination: str | os.PathLike) -> Iterator[Path]:
    """A new, empty hidden folder beside `destination` that replaces it when the `with` block completes.

    Fill the yielded folder inside the block. If the block succeeds, the folder is published onto `destination`
    with `publish_folder` (an existing `destination` is swapped out whole); if it raises, `destination` is left
    untouched. Either way no staging folder is left behind. Missing parent folders are created.

    Args:
        destination: The folder to create or replace. Whether replacing an existing one is acceptable is the
            caller's decision, taken before entering the block.

    Yields:
        The staging folder, `.<name>.partial-<hex>` beside `destination`.
    """
    if not isinstance(destination, (str, os.PathLike)):
        raise ValueError(f"`destination` must be a str or os.PathLike, got {type(destination).__name__}.")
    destination = Path(destination)
    if destination.name in ("", ".", ".."):
        raise ValueError(f"`destination` must name a folder, got {str(destination)!r}.")
    destination.parent.mkdir(parents=True, exist_ok=True)
    staging = _hidden_sibling(destination, "partial")
    staging.mkdir()
    try:
        yield staging
        publish_folder(staging, destination)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
