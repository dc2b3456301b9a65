"""Result files written so that a reader never sees half of one, and a link is never followed.

:func:`atomic_write_bytes` writes a fresh temporary file (created with O_EXCL, so nothing already
there is reused) in the target's own folder, fsyncs it and renames it onto the target with
``os.replace``: a reader sees the old file or the new one, and a symbolic link at the target is
replaced by the file, never written through.  :func:`safe_open_for_write` is for files streamed
over time (logs): it refuses to open a symbolic link (O_NOFOLLOW).
"""
from __future__ import annotations

import fnmatch
import json
import os
import secrets
import stat
from pathlib import Path
from typing import IO, Any, Iterable

from .errors import UserError

FILE_MODE = 0o666          # before the umask, as open() would
#: largest JSON record pygrind reads (summary.json, sweep.json, state.json, crosscheck.json, ...)
MAX_JSON_BYTES = 64 << 20
#: the temporary files of atomic_write_bytes (left only by a process killed in the middle)
ATOMIC_PARTS = ".*.part"
#: largest run.lock read: a lock is one line of JSON
MAX_LOCK_BYTES = 4096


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


# ---------------------------------------------------------------------------- reading
def regular_file(path: str | Path, what: str = "file", limit: int | None = None,
                 error: type[UserError] = UserError) -> Path:
    """path if it names a regular file (a link to one is followed) of at most limit bytes;
    otherwise error naming what and path: missing, a folder, a FIFO or device (which would block
    or never end), or too large.  For readers that open the path themselves (HDF5, CSV)."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise error(f"{what} {p} does not exist") from None
    except OSError as e:
        raise error(f"{what} {p} cannot be read ({e.strerror})") from None
    _check_stat(p, st, what, limit, error)
    return p


def _check_stat(p: Path, st: os.stat_result, what: str, limit: int | None, error: type[UserError]) -> None:
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{what} {p} is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what} {p} is not a regular file (a FIFO, socket or device); give a file")
    if limit is not None and st.st_size > limit:
        raise error(f"{what} {p} is {st.st_size / 1e6:.3g} MB, larger than the {limit / 1e6:.3g} MB "
                    f"such a file can be")


def read_regular(path: str | Path, what: str = "file", limit: int = MAX_JSON_BYTES,
                 error: type[UserError] = UserError) -> bytes:
    """The bytes of a regular file of at most limit bytes, opened without blocking (O_NONBLOCK: a
    FIFO never stalls the open) and checked on the open descriptor; error naming what and path
    otherwise (:func:`regular_file`)."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise error(f"{what} {p} does not exist") from None
    except IsADirectoryError:
        raise error(f"{what} {p} is a folder, not a file") from None
    except OSError as e:
        raise error(f"{what} {p} cannot be opened ({e.strerror})") from None
    try:
        _check_stat(p, os.fstat(fd), what, limit, error)
        chunks, left = [], limit + 1
        while left > 0:
            b = os.read(fd, min(left, 1 << 20))
            if not b:
                break
            chunks.append(b)
            left -= len(b)
        data = b"".join(chunks)
    finally:
        os.close(fd)
    if len(data) > limit:
        raise error(f"{what} {p} is larger than {limit / 1e6:.3g} MB")
    return data


def read_text(path: str | Path, what: str = "file", limit: int = MAX_JSON_BYTES,
              error: type[UserError] = UserError) -> str:
    """read_regular decoded as UTF-8; error naming the file if it is not UTF-8 text."""
    data = read_regular(path, what, limit, error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(f"{what} {path} is not UTF-8 text (byte {e.start})") from None


def parse_json(text: str, where: str, error: type[UserError] = UserError) -> Any:
    """json.loads of text (NaN and Infinity read as Python's, as pygrind writes them for a value it
    could not compute); error naming where if it is not JSON or nested too deeply to parse."""
    try:
        return json.loads(text)
    except RecursionError:
        raise error(f"{where}: JSON nested too deeply") from None
    except ValueError as e:
        raise error(f"{where}: not valid JSON ({str(e)[:80]})") from None


def read_json(path: str | Path, what: str = "file", limit: int = MAX_JSON_BYTES,
              error: type[UserError] = UserError) -> Any:
    """The JSON value of a regular UTF-8 file of at most limit bytes (:func:`read_text`,
    :func:`parse_json`)."""
    return parse_json(read_text(path, what, limit, error), f"{what} {path}", error)


def read_json_object(path: str | Path, what: str = "file", limit: int = MAX_JSON_BYTES,
                     error: type[UserError] = UserError) -> dict:
    """read_json of a file that must hold a JSON object; error naming the file otherwise."""
    d = read_json(path, what, limit, error)
    if not isinstance(d, dict):
        raise error(f"{what} {path}: not a JSON object")
    return d


# ---------------------------------------------------------------------------- output folders
def _matches(name: str, own: Iterable[str]) -> bool:
    return any(fnmatch.fnmatchcase(name, pat) for pat in own)


def output_folder_path(path: str | Path, what: str = "--out", kind: str = "pygrind writes only into real folders") -> Path:
    """path as an output folder's Path; UserError if it is empty, a symbolic link (never followed)
    or a file. `kind` ends the link message (what is written only into real folders)."""
    if str(path) == "":
        raise UserError(f"{what} is empty; give a folder")
    p = Path(path)
    if p.is_symlink():
        raise UserError(f"{what} {p} is a symbolic link; {kind} (remove the link or give the folder it points to)")
    if p.exists() and not p.is_dir():
        raise UserError(f"{what} {p} is a file, not a folder")
    return p


def claim_output_dir(path: str | Path, own: Iterable[str], what: str = "--out", create: bool = True) -> Path:
    """path made ready as an output folder that holds only files of the names or patterns `own`
    (the caller's outputs, which it replaces by name): created if missing (with create); UserError if path is
    empty, a symbolic link (never followed), a file, or a folder holding anything else (foreign
    files, or another kind of pygrind output: nothing is replaced that this output did not
    write).  Returns path."""
    p = output_folder_path(path, what)
    if p.is_dir():
        own = tuple(own)
        foreign = sorted(e for e in os.listdir(p) if not _matches(e, own) or (p / e).is_symlink()
                         and not (p / e).is_file())
        if foreign:
            raise UserError(f"{what} {p} holds files this command did not write ({', '.join(foreign[:4])}"
                            f"{', ...' if len(foreign) > 4 else ''}); choose another folder or move them away")
    if create:
        p.mkdir(parents=True, exist_ok=True)
    return p
