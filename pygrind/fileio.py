"""Result files written so that a reader never sees half of one, and a link is never followed.

:func:`atomic_write_bytes` writes a fresh temporary file (created with O_EXCL, so nothing already
there is reused) in the target's own folder, fsyncs it and renames it onto the target with
``os.replace``: a reader sees the old file or the new one, and a symbolic link at the target is
replaced by the file, never written through.  :func:`safe_open_for_write` is for files streamed
over time (logs): it refuses to open a symbolic link (O_NOFOLLOW).
"""
from __future__ import annotations

import json
import os
import secrets
from pathlib import Path
from typing import IO, Any

FILE_MODE = 0o666          # before the umask, as open() would


def atomic_write_bytes(path: str | Path, data: bytes, mode: int = FILE_MODE) -> Path:
    """Replace path by a file holding data, atomically (module docstring); returns path."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.part")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), mode)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | Path, text: str, mode: int = FILE_MODE) -> Path:
    """atomic_write_bytes of text encoded as UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"), mode)


def atomic_write_json(path: str | Path, obj: Any, indent: int | None = 2, default=None) -> Path:
    """atomic_write_text of json.dumps(obj, indent=indent, default=default)."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, default=default))


def safe_open_for_write(path: str | Path, text: bool = True, append: bool = False) -> IO:
    """Open path for streaming writes (truncating unless append); OSError (ELOOP) if path is a
    symbolic link, so a planted link cannot redirect the output."""
    flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC) | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(path, flags, FILE_MODE)
    return os.fdopen(fd, ("a" if append else "w") + ("" if text else "b"))


def _fsync_dir(folder: Path) -> None:
    """Make the rename durable (best effort: some file systems refuse fsync on a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
