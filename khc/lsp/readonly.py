"""Navigation into an installed stdlib opens read-only copies, never the package's own files.

Where khc is installed from a wheel, the stdlib is package data under site-packages
(``khc/_data/stdlib``). Going to the definition of ``navigation`` or ``is_above`` would open
that file itself, and an edit saved there (one keystroke and ``:w`` is enough) silently changes
the stdlib of every world that environment compiles, until the package is reinstalled. So the
server points every location in an installed stdlib file (definitions, references,
diagnostics) at a copy in the user cache, ``$XDG_CACHE_HOME/khc/stdlib/<hash>/navigation.kh``,
made read-only (mode 0444): Vim, Neovim and Emacs open it read-only and VS Code asks before
overwriting it, and a save forced through changes only the copy. The folder is named by a hash
of the file's bytes, so a copy is never stale (an upgraded khc has other hashes) and a copy
that was changed anyway is replaced before it is shown again. For everything it computes the
server maps a copy back to the installed file (:func:`original_of`): the same text, so the
same offsets, and a copy opened in the editor is linted, indexed and hovered as the module the
worlds import.

Why a copy and not a URI only the server can read (a ``khc-stdlib:`` scheme served by LSP
3.18's ``workspace/textDocumentContent``): editors open ``file:`` locations without help, a
custom scheme needs that newest part of the protocol or an editor-specific extension, which
few clients have (Neovim 0.7, the oldest docs/editors.md sets up, has neither), so
go-to-definition into the stdlib would stop working there.

In a source checkout or an editable install the stdlib is the top-level ``stdlib/`` folder, the
project's own source: locations point at it, editable, as at any other file.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

from khc.fsutil import user_cache_dir
from khc.resources import installed_stdlib_dir

#: the copies' file mode: read-only for everyone
READ_ONLY = 0o444
#: hex digits of the content hash that name a copy's folder
_HASH_CHARS = 16


def copies_dir() -> Path:
    return user_cache_dir() / "stdlib"


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:_HASH_CHARS]


def read_only_copy(original: Path) -> Path | None:
    """The read-only copy that stands for ``original`` (made or repaired now if needed);
    ``None`` where it cannot be written (a read-only home, a full disk): the caller then points
    at the original, as before."""
    try:
        data = original.read_bytes()
        dest = copies_dir() / _digest(data) / original.name
        try:
            if dest.read_bytes() == data and not dest.stat().st_mode & 0o222:
                return dest
        except OSError:
            pass  # not made yet (or unreadable): made below
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{original.name}.")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.chmod(tmp, READ_ONLY)
            os.replace(tmp, dest)  # over a changed copy too: the folder is writable
        except BaseException:
            os.unlink(tmp)
            raise
    except OSError:
        return None
    return dest


def in_installed_stdlib(path: str | os.PathLike[str], stdlib: Path | None = None) -> bool:
    """Whether ``path`` is a module of the installed stdlib (``stdlib``: that folder, found by
    :func:`khc.resources.installed_stdlib_dir` when not given; in a checkout there is none)."""
    stdlib = installed_stdlib_dir() if stdlib is None else stdlib
    if stdlib is None:
        return False
    p = Path(path).resolve()
    return p.parent == stdlib and p.suffix == ".kh"


def copy_for(path: str | os.PathLike[str], stdlib: Path | None = None) -> Path | None:
    """The read-only copy to show for ``path`` when it is a module of the installed stdlib;
    ``None`` for any other file, and where no copy can be written."""
    if not in_installed_stdlib(path, stdlib):
        return None
    return read_only_copy(Path(path).resolve())


def original_of(path: str | os.PathLike[str], stdlib: Path | None = None) -> Path | None:
    """The installed stdlib file that ``path`` is the current read-only copy of; ``None``
    for any other file (a copy of another version of the file is a file of its own)."""
    stdlib = installed_stdlib_dir() if stdlib is None else stdlib
    if stdlib is None:
        return None
    p = Path(path).resolve()
    if p.parent.parent != copies_dir().resolve():
        return None
    original = stdlib / p.name
    try:
        if _digest(original.read_bytes()) != p.parent.name:
            return None
    except OSError:
        return None
    return original
