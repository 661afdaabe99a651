"""lark's analysis of the grammar (its LALR tables and terminals), kept between runs.

Building the parser from ``kh.lark`` takes ~60 ms, a tenth of a small world's whole compile and
most of a ``khc lint`` of a short file. lark can serialise what it built to plain data
(``memo_serialize``, what its standalone generator writes out) and rebuild a parser from it
in ~15 ms. That data is kept as JSON in the user cache folder (``$XDG_CACHE_HOME/khc/grammar``
or ``~/.cache/khc/grammar``), named by a hash of the grammar text, the parser options, lark's
version and :data:`FORMAT`, so an edited grammar or another lark never reads a stale file.
Never pickle: the file is data, and a damaged or foreign one is rebuilt and written again.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import lark
from lark import Lark
from lark.grammar import Rule
from lark.lexer import TerminalDef

from khc.errors import InputError
from khc.fsutil import atomic_write_text, user_cache_dir

#: Bump when the encoding below changes.
FORMAT = 1
# JSON has string keys and no tuples; lark's data has both. They are written as tagged objects.
_ITEMS, _TUPLE = "\u0000items", "\u0000tuple"


def cache_folder() -> Path:
    return user_cache_dir() / "grammar"


def cache_path(grammar: str, options: dict) -> Path:
    h = hashlib.sha256()
    h.update(f"khc-grammar/{FORMAT}/lark-{lark.__version__}\n".encode())
    h.update(json.dumps(options, sort_keys=True).encode())
    h.update(grammar.encode("utf-8"))
    return cache_folder() / f"{h.hexdigest()[:24]}.json"


def parser(grammar: str, **options) -> Lark:
    """``Lark(grammar, **options)``, from the cached analysis when there is one."""
    path = cache_path(grammar, options)
    cached = _read(path)
    if cached is not None:
        return cached
    built = Lark(grammar, **options)
    try:
        data, memo = built.memo_serialize([TerminalDef, Rule])
        text = json.dumps(_encode({"data": data, "memo": memo}), separators=(",", ":"))
    except (AttributeError, TypeError):
        return built                # a lark that serialises otherwise: no cache, as before
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
    except (OSError, InputError):
        return built                # a read-only cache only costs the build, every run
    return built


def _read(path: Path) -> Lark | None:
    """The parser a cache file holds; ``None`` when there is none (the first run with this
    grammar) or it cannot be used (unreadable, damaged, foreign)."""
    try:
        raw = path.read_bytes()
    except OSError:
        return None
    try:
        d = _decode(json.loads(raw.decode("utf-8")))
        return Lark._load_from_dict(d["data"], d["memo"])
    except (ValueError, KeyError, IndexError, TypeError, AttributeError, AssertionError):
        return None                 # (lark checks what it loads with asserts)


def _encode(x):
    if isinstance(x, dict):
        if all(isinstance(k, str) for k in x):
            return {k: _encode(v) for k, v in x.items()}
        return {_ITEMS: [[_encode(k), _encode(v)] for k, v in x.items()]}
    if isinstance(x, tuple):
        return {_TUPLE: [_encode(v) for v in x]}
    if isinstance(x, list):
        return [_encode(v) for v in x]
    if x is None or isinstance(x, (str, int, float, bool)):
        return x
    raise TypeError(f"lark's grammar data holds a {type(x).__name__}, which is not JSON")


def _decode(x):
    if isinstance(x, dict):
        if _ITEMS in x:
            return {_decode(k): _decode(v) for k, v in x[_ITEMS]}
        if _TUPLE in x:
            return tuple(_decode(v) for v in x[_TUPLE])
        return {k: _decode(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_decode(v) for v in x]
    return x

