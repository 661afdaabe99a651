"""What every fuzz target shares: the property each front end must keep, the seed corpora, and
the atheris driver.

The property (issue 20): a mutated or random input ends in diagnostics whose spans lie inside
the text, in a clean result, or in a one-line refusal (a :class:`khc.errors.KhcError`) — never
in any other exception, and never in more than :data:`MAX_SECONDS` for an input of up to
:data:`MAX_BYTES`. The ``one_*`` functions below check it for one input and raise
:class:`PropertyFailed` (or let the stray exception through) otherwise; the atheris targets in
this folder and the deterministic slice in ``tests/test_fuzz.py`` call the same functions, so a
crash found by either is checked the same way.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from khc.errors import KhcError

ROOT = Path(__file__).resolve().parent.parent
#: inputs longer than this are cut (the guarantee is for inputs up to 64 KiB)
MAX_BYTES = 64 * 1024
#: an input that takes longer than this is a failure of the fuzz run (not of unit tests: the
#: machine is shared and timings are noisy there, so tests/ never asserts wall time)
MAX_SECONDS = 2.0


class PropertyFailed(AssertionError):
    """The front end broke the property: a span outside its text, a non-one-line refusal, or an
    input that took longer than :data:`MAX_SECONDS`."""


# ------------------------------------------------------------------------------ seed corpora
def kh_seeds() -> list[Path]:
    """Every ``.kh`` under examples/, tests/kb/, tests/data/ and stdlib/."""
    out: list[Path] = []
    for folder in ("examples", "tests/kb", "tests/data", "stdlib"):
        out.extend(sorted((ROOT / folder).rglob("*.kh")))
    return out


def pomdp_seeds() -> list[Path]:
    """Cassandra files: tests/data/pomdp{,_bad}/ and ../shared/benchmarks/pomdp/ when present
    (files over :data:`MAX_BYTES` are left out: the property is for inputs up to that size)."""
    folders = [ROOT / "tests/data/pomdp", ROOT / "tests/data/pomdp_bad",
               ROOT / "tests/data/fuzz/pomdp", ROOT.parent / "shared/benchmarks/pomdp",
               Path("/work/shared/benchmarks/pomdp")]
    out: list[Path] = []
    for folder in folders:
        if folder.is_dir():
            out.extend(p for p in sorted(folder.iterdir())
                       if p.is_file() and p.suffix.lower() == ".pomdp"
                       and p.stat().st_size <= MAX_BYTES)
    return out


def hpomdp_seeds() -> list[Path]:
    return sorted((ROOT / "tests/data/artefact").glob("*.hpomdp"))


# ---------------------------------------------------------------------------- the properties
def _one_line(exc: KhcError) -> None:
    text = str(exc)
    if not text.strip() or "\n" in text.strip():
        raise PropertyFailed(f"a refusal that is not one line: {text!r}")


def _check_spans(diags, texts: dict[str, str]) -> None:
    for d in diags:
        spans = [d.span] + [n.span for n in d.notes if n.span is not None]
        for s in spans:
            text = texts.get(s.path)
            if text is None:
                if os.path.isfile(s.path):
                    continue  # a file the check read from disk (an import), not the input
                raise PropertyFailed(f"{d.code} points into {s.path!r}, a file it did not read")
            n_lines = text.count("\n") + 1
            if not (0 <= s.start <= s.end <= len(text) + 1):
                raise PropertyFailed(f"{d.code} span offsets {s.start}..{s.end} outside a text "
                                     f"of {len(text)} characters")
            if not (1 <= s.line <= s.end_line <= n_lines + 1 and s.column >= 1):
                raise PropertyFailed(f"{d.code} span {s.line}:{s.column}-{s.end_line}:"
                                     f"{s.end_column} outside a text of {n_lines} lines")


class _Timer:
    """The 2 s bound on one input, in CPU time of this process: a shared machine's load
    stretches wall time (an input of 0.22 s idle took 2.07 s wall with six processes on two
    cores, and stopped a fuzz run); a hang, which uses no CPU, is libFuzzer's ``-timeout``."""

    def __init__(self, what: str, size: int) -> None:
        self.what, self.size = what, size

    def __enter__(self):
        self.t0 = time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        took = time.process_time() - self.t0
        if exc[0] is None and took > MAX_SECONDS and os.environ.get("KHC_FUZZ_NO_TIMER") != "1":
            raise PropertyFailed(f"{self.what}: {took:.2f} s of CPU for an input of {self.size} "
                                 "bytes")


_WORK = Path(tempfile.mkdtemp(prefix="khc-fuzz-"))  # where inputs are written to be read
atexit.register(shutil.rmtree, _WORK, True)


def one_kh(text: str, *, ground: bool = True) -> tuple:
    """Lint ``text`` as a world file beside nothing (imports resolve to the stdlib): through
    parsing and checking, and for a world that checks clean lowering, grounding and weighing
    (``ground``). Returns the diagnostics."""
    from khc.check.checker import check_loaded
    from khc.check.loader import load
    from khc.pipeline import bottom_pomdp

    text = text[:MAX_BYTES]
    path = str(_WORK / "fuzz.kh")
    with _Timer("kh", len(text.encode("utf-8", "surrogatepass"))):
        try:
            loaded = load(path, text)
            checked = check_loaded(loaded)
            diags = checked.diagnostics
            kb = checked.kb
            if ground and kb is not None and kb.kind == "world" and kb.variables and kb.actions:
                diags = bottom_pomdp(path, text=text, checked=checked, loaded=loaded).diagnostics
        except KhcError as exc:
            _one_line(exc)
            return ()
    _check_spans(diags, loaded.texts)
    return diags


def one_pomdp(data: bytes) -> object | None:
    """Read ``data`` as a Cassandra ``.pomdp`` file (from disk, as ``khc`` reads one)."""
    from khc.pomdp import cassandra

    data = data[:MAX_BYTES]
    path = _WORK / "fuzz.pomdp"
    path.write_bytes(data)
    with _Timer("pomdp", len(data)):
        try:
            model = cassandra.read(path)
        except KhcError as exc:
            _one_line(exc)
            return None
        problems = model.validate()
    if problems:
        raise PropertyFailed(f"the reader accepted a model that does not validate: "
                             f"{problems[0].message}")
    return model


def reseal(data: bytes) -> bytes:
    """``data`` with its whole-file digest recomputed, when it still ends with the seal's
    marker: a mutation then reaches the zip structure and the members, which the digest alone
    would refuse first (that check is covered by the plain mutations)."""
    from khc.hierarchy import artefact

    size = artefact._SEAL_SIZE
    if len(data) < size + 22 or data[-size:-64] != artefact.SEAL:
        return data
    import hashlib

    head = data[:-64]
    return head + hashlib.sha256(data[:-size]).hexdigest().encode()


def one_hpomdp(data: bytes) -> object | None:
    """Open ``data`` as a ``.hpomdp`` artefact and load everything in it (every abstract
    action's policy and local POMDP included)."""
    from khc.hierarchy.load import load

    data = data[:MAX_BYTES]
    path = _WORK / "fuzz.hpomdp"
    path.write_bytes(data)
    with _Timer("hpomdp", len(data)):
        try:
            h = load(path)
            for a in h.actions:
                del a
        except KhcError as exc:
            _one_line(exc)
            return None
    return h


# ------------------------------------------------------------------------------ the driver
def atheris_or_exit():
    """``atheris``, or exit 0 with a one-line reason when it is not installed."""
    try:
        import atheris
    except ImportError:
        print("skipped: atheris is not installed (pip install 'khc[fuzz]')")
        raise SystemExit(0) from None
    return atheris


def corpus_dir(name: str, seeds: list[bytes]) -> str:
    """A fresh folder holding ``seeds`` (libFuzzer also writes what it finds there)."""
    folder = Path(tempfile.mkdtemp(prefix=f"khc-fuzz-{name}-"))
    for i, s in enumerate(seeds):
        (folder / f"seed{i:04d}").write_bytes(s[:MAX_BYTES])
    return str(folder)


def main(name: str, test_one, seeds: list[bytes]) -> None:
    """Run ``test_one(bytes)`` under atheris with libFuzzer's arguments from the command line;
    a corpus folder seeded with ``seeds`` is added unless one is given."""
    atheris = atheris_or_exit()
    args = list(sys.argv)
    folders = [a for a in args[1:] if not a.startswith("-")]
    if not folders:
        args.append(corpus_dir(name, seeds))
    for folder in map(Path, folders):  # an empty corpus folder given is seeded first
        if folder.is_dir() and not any(folder.iterdir()):
            for i, s in enumerate(seeds):
                (folder / f"seed{i:04d}").write_bytes(s[:MAX_BYTES])
    if not any(a.startswith("-max_len=") for a in args):
        args.append(f"-max_len={MAX_BYTES}")
    if not any(a.startswith("-timeout=") for a in args):
        args.append("-timeout=10")  # a hang is caught by libFuzzer; slow inputs by _Timer
    if not any(a.startswith("-rss_limit_mb=") for a in args):
        args.append("-rss_limit_mb=4096")
    atheris.Setup(args, test_one)
    atheris.Fuzz()


# ------------------------------------------------------------------------ the language server
#: what an LSP session can ask at a position
ASKS = ("hover", "completion", "definition", "references", "symbols", "pull")


def lsp_session(ops: list[tuple]) -> list:
    """Drive a fresh in-process :class:`khc.lsp.server.KhServer` through ``ops`` and check what
    it published. An op is one of

    - ``("open", doc, text)``: open document ``doc`` (0..2) with ``text`` (or replace it);
    - ``("edit", doc, a, b, text)``: replace characters ``a..b`` (offsets, clamped to the text;
      sent as an LSP range) with ``text``;
    - ``("close", doc)``; ``("wait", doc)``: until its diagnostics are published;
    - ``("ask", doc, kind, line, character)``: one of :data:`ASKS` at that position (which may
      lie outside the text, as a client's stale position can).

    Fails on an exception out of a handler, on an internal error the lint thread logged, and on
    a published diagnostic whose range is not inside its document. Returns what was published.
    """
    import asyncio

    return asyncio.run(_lsp_session(ops))


async def _lsp_session(ops: list[tuple]) -> list:
    from lsprotocol import types as T
    from pygls.uris import from_fs_path

    from khc.lsp import server as S
    from khc.lsp.positions import LineIndex

    from pygls.workspace import Workspace

    ls = S.KhServer()
    ls.protocol._workspace = Workspace(from_fs_path(str(_WORK)))  # what initialize sets up
    published: list = []
    logs: list = []
    ls.text_document_publish_diagnostics = published.append
    ls.window_log_message = logs.append
    uris = [from_fs_path(str(_WORK / f"doc{i}.kh")) for i in range(3)]
    versions = [0, 0, 0]
    try:
        for op in ops:
            uri = uris[op[1] % 3]
            i = op[1] % 3
            doc = ls.workspace.text_documents.get(uri)
            if op[0] == "open":
                versions[i] += 1
                ls.workspace.put_text_document(T.TextDocumentItem(
                    uri=uri, language_id="kh", version=versions[i], text=op[2][:MAX_BYTES]))
                ls.request_lint(uri)
            elif op[0] == "edit" and doc is not None:
                text = doc.source
                a, b = sorted((min(max(op[2], 0), len(text)), min(max(op[3], 0), len(text))))
                li = LineIndex(text)
                rng = T.Range(T.Position(*li.offset_position(a)), T.Position(*li.offset_position(b)))
                versions[i] += 1
                ls.workspace.update_text_document(
                    T.VersionedTextDocumentIdentifier(uri=uri, version=versions[i]),
                    T.TextDocumentContentChangePartial(range=rng, text=op[4]))
                ls.request_lint(uri)
            elif op[0] == "close" and doc is not None:
                ls.workspace.remove_text_document(uri)
                ls.close(uri)
            elif op[0] == "wait" and doc is not None:
                await ls.wait_linted(uri)
            elif op[0] == "ask" and doc is not None:
                await _ask(S, T, ls, uri, op[2], T.Position(max(op[3], 0), max(op[4], 0)))
        for uri in uris:
            if uri in ls.workspace.text_documents:
                await ls.wait_linted(uri)
        for task in list(ls.tasks.values()):  # closed documents' lints still running
            await task
    finally:
        ls.pool.shutdown(wait=True)
    for m in logs:
        if m.type == T.MessageType.Error:
            raise PropertyFailed(f"the server logged an error: {m.message}")
    for p in published:
        doc = ls.workspace.text_documents.get(p.uri)
        if doc is None or p.version != doc.version:
            continue  # a closed document, or an earlier version's result
        lines = doc.source.split("\n")
        for d in p.diagnostics:
            for pos in (d.range.start, d.range.end):
                if not (pos.line < len(lines) and
                        pos.character <= len(lines[pos.line].encode("utf-16-le")) // 2):
                    raise PropertyFailed(f"{d.code} published at {pos.line}:{pos.character}, "
                                         f"outside its document ({len(lines)} lines)")
    return published


async def _ask(S, T, ls, uri: str, kind: str, pos) -> None:
    doc = T.TextDocumentIdentifier(uri=uri)
    if kind == "hover":
        S.hover(ls, T.HoverParams(text_document=doc, position=pos))
    elif kind == "completion":
        S.completion(ls, T.CompletionParams(text_document=doc, position=pos))
    elif kind == "definition":
        S.definition(ls, T.DefinitionParams(text_document=doc, position=pos))
    elif kind == "references":
        S.references(ls, T.ReferenceParams(text_document=doc, position=pos,
                                            context=T.ReferenceContext(include_declaration=True)))
    elif kind == "symbols":
        S.document_symbols(ls, T.DocumentSymbolParams(text_document=doc))
    elif kind == "pull":
        report = await S.pull_diagnostics(ls, T.DocumentDiagnosticParams(text_document=doc))
        for d in report.items:
            S.code_actions(ls, T.CodeActionParams(
                text_document=doc, range=d.range,
                context=T.CodeActionContext(diagnostics=[d])))


def lsp_ops_from_bytes(data: bytes, seeds: list[str]) -> list[tuple]:
    """Decode a fuzzer's bytes into :func:`lsp_session` ops (a few bytes per op; inserted text
    is taken from the bytes too, so edits can add any characters)."""
    ops: list[tuple] = []
    k = 0

    def take(n: int) -> int:
        nonlocal k
        v = int.from_bytes(data[k:k + n].ljust(n, b"\0"), "little")
        k += n
        return v

    while k < len(data) and len(ops) < 40:
        kind = take(1) % 8
        doc = take(1) % 3
        if kind == 0 or not ops:
            ops.append(("open", doc, seeds[take(2) % len(seeds)]))
        elif kind in (1, 2, 3):
            a, b, n = take(2), take(2), take(1) % 24
            piece = data[k:k + n].decode("utf-8", "replace")
            k += n
            ops.append(("edit", doc, a * 4, a * 4 + b % 64, piece))
        elif kind == 4:
            ops.append(("wait", doc))
        elif kind == 5:
            ops.append(("close", doc))
        else:
            ops.append(("ask", doc, ASKS[take(1) % len(ASKS)], take(1), take(1)))
    return ops


def kh_seed_texts() -> list[str]:
    return [p.read_text("utf-8", "replace") for p in kh_seeds()]
