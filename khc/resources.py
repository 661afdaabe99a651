"""Locate the data that ships with khc: the lark grammar and the standard library of modules.

In an installed wheel they live in ``khc/_data/`` (see ``pyproject.toml``); in a source checkout
(or an editable install) they are the top-level ``grammar/`` and ``stdlib/`` folders.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def _data_dir(name: str) -> Path:
    installed = _PACKAGE / "_data" / name
    if installed.is_dir():
        return installed
    checkout = _PACKAGE.parent / name
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(f"khc installation is incomplete: no {name}/ folder beside the package")


@cache
def grammar_dir() -> Path:
    return _data_dir("grammar")


@cache
def stdlib_dir() -> Path:
    return _data_dir("stdlib")


@cache
def installed_stdlib_dir() -> Path | None:
    """The stdlib folder when it is an installed wheel's package data (``khc/_data/stdlib``,
    under site-packages: not to be edited); ``None`` in a source checkout, where ``stdlib/``
    is the project's source."""
    d = stdlib_dir()
    return d if d == _PACKAGE / "_data" / "stdlib" else None
