"""Reading a POMDP file for the solver subcommands (the reader is imported only when needed)."""

from __future__ import annotations

from khc.errors import InputError, UsageError


def read_model(path: str):
    try:
        from khc.pomdp import cassandra
    except ImportError:  # pragma: no cover - only before the reader is merged
        raise UsageError("this khc has no Cassandra .pomdp reader (khc.pomdp.cassandra)") from None
    try:
        return cassandra.read(path)
    except OSError as exc:
        raise InputError(f"cannot read model: {exc.strerror}", path=path) from None
