"""Writing a file so that a crash leaves the old one or the new one, never half of one."""

from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
from pathlib import Path

# mkstemp makes its file 0600; an output keeps the mode of the file it replaces, or gets what the
# process's umask gives a new file (read once here, before any thread could race os.umask)
_UMASK = os.umask(0)
os.umask(_UMASK)


def is_disk_full(exc: BaseException) -> bool:
    """The disk (or the user's quota) has no room: the fault is the disk's, not the writer's."""
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


def nearest_existing(path: str | os.PathLike) -> Path:
    """``path`` itself if it exists, else its nearest existing parent: where making it would start."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def output_file_refusal(path: str | os.PathLike | None, option: str) -> str | None:
    """Why an output file (a tool's ``--json``, ``--out``) cannot be written, found before any work is
    spent on what goes in it; None when it can (or no path is given)."""
    if path is None:
        return None
    p = Path(path)
    if p.is_dir():
        return f"{option} {path} is a folder; name a file"
    parent = nearest_existing(p.parent)
    if not parent.is_dir():
        return f"{option} {path}: {parent} is a file, not a folder"
    if not os.access(parent, os.W_OK):
        return f"{option} {path}: {parent} cannot be written"
    return None


def folder_holding(path: str | os.PathLike, folders) -> Path | None:
    """The first of ``folders`` that is ``path`` or lies above it (paths resolved), None if none does: an
    output written into an input bundle would change that bundle."""
    p = Path(path).resolve()
    for folder in folders:
        f = Path(folder).resolve()
        if p == f or f in p.parents:
            return Path(folder)
    return None


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Temp file beside the target, fsync, rename over it; the temp file is removed on failure.

    A folder that does not exist yet is created, parents too: every caller writes an output path a user named.
    """
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode = stat.S_IMODE(dest.stat().st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~_UMASK
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, dest)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: str | os.PathLike, obj: object) -> None:
    write_bytes_atomic(path, (json.dumps(obj, indent=1) + "\n").encode("utf-8"))
