"""Atomic file writes: a temporary file in the target's folder, then ``os.replace``.

A crash or Ctrl-C leaves either no file or the old one, never half of a new one. The temporary
file is named after the target, this host and this process (``.NAME.khc-HOST-PID-XXXX.tmp``);
only a SIGKILL (or a power cut) leaves one behind, and the next write of the same target
removes those whose process, on this host, is gone.
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import tempfile
from pathlib import Path

from khc.errors import InputError


def check_writable(path: str | os.PathLike[str]) -> None:
    """Fail early (before long work) when ``path`` cannot be written."""
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    if not os.path.isdir(folder):
        raise InputError("cannot write: no such folder", path=os.fspath(path))
    if not os.access(folder, os.W_OK):
        raise InputError("cannot write: the folder is not writable", path=os.fspath(path))


def _temp_prefix(target: str) -> str:
    """The start of the temporary files' names for ``target`` written from this host (short
    enough to leave room under NAME_MAX)."""
    host = re.sub(r"[^A-Za-z0-9_.]", "_", socket.gethostname())[:64] or "host"
    name = os.path.basename(target)[:120]
    return f".{name}.khc-{host}-"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:          # someone else's process, alive
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike[str]) -> list[str]:
    """Remove the temporary files that writes of ``path`` from this host left when their
    process was killed (the process is gone); returns their names. Files of live processes,
    other hosts and other targets are left alone."""
    target = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(target))
    prefix = _temp_prefix(target)
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        if not (name.startswith(prefix) and name.endswith(".tmp")):
            continue
        pid = name[len(prefix):].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(os.path.join(folder, name))
                removed.append(name)
    return removed


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically; :class:`InputError` (exit 2) when it cannot."""
    target = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(target))
    prefix = _temp_prefix(target)
    remove_stale_temporaries(target)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{prefix}{os.getpid()}-", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror or exc}", path=target) from exc
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file private (0600); give it the permissions a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(f"cannot write: {exc.strerror or exc}", path=target) from exc
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def user_cache_dir() -> Path:
    """khc's folder in the user cache: ``$XDG_CACHE_HOME/khc``, else ``~/.cache/khc``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "khc"
