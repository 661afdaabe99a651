"""``khc lsp``: the language server (pygls), over stdio.

The only module that imports pygls. Diagnostics come from :func:`khc.pipeline.lint_file`, the
checker ``khc lint`` uses (grounding and weighing included for worlds), run on a worker thread:
typing never waits for it, and when several changes arrive while a lint runs only the latest
text is linted next. For a world that goes on to grounding, the checker's diagnostics are
published as soon as the check stage is done and replaced by the full set when grounding and
weighing finish. Positions are converted in :mod:`khc.lsp.positions` only.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from lsprotocol import types as T
from pygls.lsp.server import LanguageServer
from pygls.protocol import LanguageServerProtocol, lsp_method
from pygls.uris import from_fs_path, to_fs_path

from khc import __version__
from khc.check.loader import _display, load, read_source
from khc.diagnostics import CODES, Diagnostic, Severity, Span
from khc.errors import InputError
from khc.lsp import features as F
from khc.lsp.index import Index, index
from khc.lsp.positions import LineIndex
from khc.lsp.readonly import copy_for, original_of
from khc.pipeline import lint_file

log = logging.getLogger("khc.lsp")

_SEVERITY = {Severity.ERROR: T.DiagnosticSeverity.Error,
             Severity.WARNING: T.DiagnosticSeverity.Warning,
             Severity.INFO: T.DiagnosticSeverity.Information}
_UNNECESSARY = frozenset({"KH701", "KH702", "KH703", "KH705", "KH908"})

_SYMBOL_KIND = {
    "module": T.SymbolKind.Module, "world": T.SymbolKind.Module, "sort": T.SymbolKind.Class,
    "value": T.SymbolKind.EnumMember, "abstract value": T.SymbolKind.EnumMember,
    "values": T.SymbolKind.Enum, "state variable": T.SymbolKind.Variable,
    "observation": T.SymbolKind.Field, "action": T.SymbolKind.Method,
    "relation": T.SymbolKind.Interface, "defined fluent": T.SymbolKind.Property,
    "param": T.SymbolKind.Constant, "let": T.SymbolKind.Constant,
    "pairs": T.SymbolKind.Array, "hierarchy": T.SymbolKind.Namespace,
    "table": T.SymbolKind.Object,
}
_COMPLETION_KIND = {
    "sort": T.CompletionItemKind.Class, "value": T.CompletionItemKind.EnumMember,
    "abstract value": T.CompletionItemKind.EnumMember,
    "state variable": T.CompletionItemKind.Variable, "action": T.CompletionItemKind.Method,
    "relation": T.CompletionItemKind.Interface,
    "defined fluent": T.CompletionItemKind.Property, "param": T.CompletionItemKind.Constant,
    "let": T.CompletionItemKind.Constant, "module": T.CompletionItemKind.Module,
    "keyword": T.CompletionItemKind.Keyword, "function": T.CompletionItemKind.Function,
}


# ------------------------------------------------------------------------- paths and positions
def path_key(fs_path: str) -> str:
    """The name khc gives a file in spans (relative to the working directory where it can)."""
    return _display(Path(fs_path).resolve())


def span_uri(span_path: str) -> str:
    """The URI to show for a file khc names ``span_path``: a file of an installed stdlib is
    shown as its read-only copy (:mod:`khc.lsp.readonly`)."""
    copy = copy_for(span_path)
    return from_fs_path(str(copy) if copy is not None else os.path.abspath(span_path))


def fs_path(uri: str) -> str:
    """The file a document stands for: a read-only stdlib copy stands for the installed file
    (same text), so it is linted and indexed as the module the worlds import."""
    path = to_fs_path(uri)
    original = original_of(path) if path else None
    return str(original) if original is not None else path


def lsp_range(lines: LineIndex, span: Span) -> T.Range:
    (l1, c1), (l2, c2) = lines.range(span)
    return T.Range(T.Position(l1, c1), T.Position(l2, c2))


def span_location(texts: dict[str, str], span: Span) -> T.Location:
    return T.Location(span_uri(span.path), lsp_range(_lines_of(texts, span.path), span))


_LINES_CACHE: dict[int, LineIndex] = {}


def _lines_of(texts: dict[str, str], path: str) -> LineIndex:
    text = texts.get(path)
    if text is None:
        try:
            text = read_source(Path(path))
        except InputError:
            text = ""
        texts[path] = text
    key = id(text)
    li = _LINES_CACHE.get(key)
    if li is None or li.text is not text:
        if len(_LINES_CACHE) > 64:
            _LINES_CACHE.clear()
        li = _LINES_CACHE[key] = LineIndex(text)
    return li


def to_lsp_diagnostic(d: Diagnostic, texts: dict[str, str]) -> T.Diagnostic:
    message = d.message + (f"\nhelp: {d.hint}" if d.hint else "")
    related = [T.DiagnosticRelatedInformation(span_location(texts, n.span), n.message)
               for n in d.notes if n.span is not None]
    return T.Diagnostic(
        range=lsp_range(_lines_of(texts, d.span.path), d.span),
        message=message, severity=_SEVERITY[d.severity], code=d.code, source="khc",
        related_information=related or None,
        tags=[T.DiagnosticTag.Unnecessary] if d.code in _UNNECESSARY else None,
        data={"name": CODES[d.code].name, "hint": d.hint})


# --------------------------------------------------------------------------------- the state
@dataclass
class DocState:
    version: int | None = None  # the version the results below are for
    diagnostics: dict[str, list[T.Diagnostic]] = field(default_factory=dict)  # uri → items
    index: Index | None = None
    key: str = ""
    kb: object | None = None
    final: bool = False  # grounding and weighing done (or not needed) for ``version``
    loaded: object | None = None  # the files as last linted, not yet indexed
    parent: dict | None = None  # the grounded hierarchy of ``version`` (child → parent)


class _Superseded(Exception):
    """Raised in the lint thread when a newer text arrived: this one is not worth grounding."""


class KhProtocol(LanguageServerProtocol):
    @lsp_method(T.INITIALIZE)
    def lsp_initialize(self, params: T.InitializeParams):
        # positions are UTF-16 (the LSP default), converted in khc.lsp.positions only
        general = params.capabilities.general
        if general is not None:
            general.position_encodings = None
        result = yield from super().lsp_initialize(params)
        if pushes_only(params.capabilities):
            result.capabilities.diagnostic_provider = None
        return result


def pushes_only(capabilities: T.ClientCapabilities) -> bool:
    """Whether to offer diagnostics by push alone: whenever the client takes pushed ones.

    A client that takes both (VS Code, Neovim 0.12) shows each diagnostic twice when a server
    both pushes and answers pulls: it keeps the two sets apart. Push is the one every client
    has, and the one that lets the checker's diagnostics of a large world arrive before
    grounding is done (a pull is answered once the full set is there). Pull requests are still
    answered (``khc lsp``'s tests and benchmark use them to wait for the latest lint); they
    are only not advertised."""
    text = capabilities.text_document
    return text is not None and text.publish_diagnostics is not None


class KhServer(LanguageServer):
    def __init__(self) -> None:
        super().__init__("khc", __version__, protocol_cls=KhProtocol)
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="khc-lint")
        self.states: dict[str, DocState] = {}
        self.tasks: dict[str, asyncio.Task] = {}
        self.dirty: set[str] = set()
        self._published = asyncio.Event()
        self.last_change: dict[str, float] = {}
        self.lint_seconds: dict[str, float] = {}  # how long each document's last lint took

    # -- linting ------------------------------------------------------------------------------
    def request_lint(self, uri: str) -> None:
        self.dirty.add(uri)
        self.last_change[uri] = asyncio.get_running_loop().time()
        task = self.tasks.get(uri)
        if task is None or task.done():
            self.tasks[uri] = asyncio.ensure_future(self._lint_loop(uri))

    async def wait_linted(self, uri: str) -> None:
        """Until the full diagnostics of the document's current text are published."""
        while True:
            task = self.tasks.get(uri)
            if uri in self.dirty and (task is None or task.done()):
                self.request_lint(uri)
                task = self.tasks[uri]
            state = self.states.get(uri)
            if uri not in self.dirty and state is not None and state.final and \
                    state.version == self._doc_version(uri):
                return
            if task is None or task.done():
                return
            published = asyncio.ensure_future(self._published.wait())
            await asyncio.wait({task, published}, return_when=asyncio.FIRST_COMPLETED)
            published.cancel()
            self._published.clear()

    async def _lint_loop(self, uri: str) -> None:
        loop = asyncio.get_running_loop()
        while uri in self.dirty:
            # a short quiet period first, a twentieth of this file's last lint time (at most
            # 0.1 s): a burst of keystrokes is checked once, a small file at once (a lint a
            # newer text supersedes stops before grounding anyway)
            delay = min(0.1, 0.05 * self.lint_seconds.get(uri, 0.0))
            while (wait := self.last_change.get(uri, 0.0) + delay - loop.time()) > 0:
                await asyncio.sleep(wait)
            self.dirty.discard(uri)
            started = loop.time()
            doc = self.workspace.get_text_document(uri)
            text, version = doc.source, doc.version
            path = fs_path(uri)
            holder: dict = {}

            def early(loaded, checked, version=version, holder=holder):
                # on the worker thread, between checking and grounding
                if uri in self.dirty:
                    raise _Superseded  # a newer text is waiting: do not ground this one
                holder["loaded"], holder["kb"] = loaded, checked.kb
                kb = checked.kb
                grounds = (kb is not None and kb.kind == "world" and kb.variables
                           and kb.actions)
                if grounds:
                    loop.call_soon_threadsafe(self._publish_result, uri, version, loaded.texts,
                                              checked.diagnostics, None, kb)

            def grounded(result, holder=holder):
                holder["parent"] = result.parent

            try:
                diags = await loop.run_in_executor(
                    self.pool, partial(lint_file, path, text=text, on_checked=early,
                                       on_grounded=grounded))
            except _Superseded:
                continue
            except InputError as exc:
                self.window_log_message(T.LogMessageParams(T.MessageType.Warning, str(exc)))
                diags = ()
            except Exception as exc:  # a bug in khc: say so, keep serving
                log.exception("lint failed")
                self.window_log_message(T.LogMessageParams(
                    T.MessageType.Error, f"khc internal error while linting {path}: {exc!r}"))
                diags = ()
            self.lint_seconds[uri] = loop.time() - started
            if uri in self.dirty:
                continue  # a newer text is waiting: this result is stale
            loaded = holder.get("loaded")
            texts = dict(loaded.texts) if loaded is not None else {path_key(path): text}
            self._publish_result(uri, version, texts, diags, None, holder.get("kb"),
                                 final=True)
            state = self.states.get(uri)
            if state is not None and state.version == version:
                state.loaded = loaded  # indexed when navigation first needs it
                state.parent = holder.get("parent")

    def _publish_result(self, uri, version, texts, diags, ix, kb, final: bool = False) -> None:
        doc_version = self._doc_version(uri)
        if doc_version is not None and doc_version != version or \
                (not final and uri in self.dirty):
            return
        root_key = path_key(fs_path(uri))
        texts = dict(texts)
        grouped: dict[str, list[T.Diagnostic]] = {uri: []}
        for d in diags:
            target = uri if d.span.path == root_key else span_uri(d.span.path)
            grouped.setdefault(target, []).append(to_lsp_diagnostic(d, texts))
        state = self.states.setdefault(uri, DocState())
        old = set(state.diagnostics)
        state.diagnostics = grouped
        state.version = version
        state.final = final
        state.key = root_key
        if ix is not None:
            state.index = ix
        if kb is not None or final:
            state.kb = kb
        for target in old | set(grouped):
            self._publish(target)
        self._published.set()

    def _doc_version(self, uri: str) -> int | None:
        doc = self.workspace.text_documents.get(uri)
        return doc.version if doc is not None else None

    def diagnostics_for(self, target: str) -> list[T.Diagnostic]:
        """Every open root's diagnostics in ``target`` (a file's own, and what importers of it
        found there), without duplicates."""
        out, seen = [], set()
        roots = [target] + [u for u in self.states if u != target]
        for root in roots:
            st = self.states.get(root)
            if st is None:
                continue
            for d in st.diagnostics.get(target, ()):
                k = (d.range.start.line, d.range.start.character, d.range.end.line,
                     d.range.end.character, d.code, d.message)
                if k not in seen:
                    seen.add(k)
                    out.append(d)
        return out

    def _publish(self, target: str) -> None:
        items = self.diagnostics_for(target)
        version = self.states[target].version if target in self.states else None
        self.text_document_publish_diagnostics(
            T.PublishDiagnosticsParams(uri=target, diagnostics=items, version=version))

    def close(self, uri: str) -> None:
        self.dirty.discard(uri)
        state = self.states.pop(uri, None)
        if state is not None:
            for target in state.diagnostics:
                self._publish(target)

    # -- lookups ------------------------------------------------------------------------------
    def index_for(self, uri: str) -> tuple[Index | None, str, object | None]:
        state = self.states.get(uri)
        if state is not None and state.loaded is not None:
            state.index, state.loaded = index(state.loaded), None
        if state is not None and state.index is not None:
            return state.index, state.key, state.kb
        path = fs_path(uri)
        key = path_key(path)
        for st in self.states.values():  # a file another open world imports
            if st.loaded is not None and key in st.loaded.texts:
                st.index, st.loaded = index(st.loaded), None
            if st.index is not None and key in st.index.files:
                return st.index, key, st.kb
        doc = self.workspace.text_documents.get(uri)
        try:
            ix = index(load(path, doc.source if doc is not None else None))
        except InputError:
            return None, key, None
        return ix, key, None

    def occurrence_at(self, uri: str, position: T.Position):
        ix, key, kb = self.index_for(uri)
        if ix is None or key not in ix.texts:
            return None, None, key, kb
        offset = _lines_of(ix.texts, key).offset((position.line, position.character))
        return ix, ix.at(key, offset), key, kb


server = KhServer()


@server.feature(T.TEXT_DOCUMENT_DID_OPEN)
def did_open(ls: KhServer, params: T.DidOpenTextDocumentParams) -> None:
    ls.request_lint(params.text_document.uri)


@server.feature(T.TEXT_DOCUMENT_DID_CHANGE)
def did_change(ls: KhServer, params: T.DidChangeTextDocumentParams) -> None:
    ls.request_lint(params.text_document.uri)


@server.feature(T.TEXT_DOCUMENT_DID_SAVE)
def did_save(ls: KhServer, params: T.DidSaveTextDocumentParams) -> None:
    ls.request_lint(params.text_document.uri)


@server.feature(T.TEXT_DOCUMENT_DID_CLOSE)
def did_close(ls: KhServer, params: T.DidCloseTextDocumentParams) -> None:
    ls.close(params.text_document.uri)


@server.feature(T.TEXT_DOCUMENT_DIAGNOSTIC,
                T.DiagnosticOptions(inter_file_dependencies=True, workspace_diagnostics=False,
                                    identifier="khc"))
async def pull_diagnostics(ls: KhServer, params: T.DocumentDiagnosticParams):
    uri = params.text_document.uri
    if uri not in ls.states and uri not in ls.tasks:
        if uri not in ls.workspace.text_documents:
            return T.RelatedFullDocumentDiagnosticReport(items=[])
        ls.request_lint(uri)
    await ls.wait_linted(uri)
    state = ls.states.get(uri)
    related = {u: T.FullDocumentDiagnosticReport(items=ls.diagnostics_for(u))
               for u in (state.diagnostics if state else ()) if u != uri}
    return T.RelatedFullDocumentDiagnosticReport(items=ls.diagnostics_for(uri),
                                                 related_documents=related or None)


@server.feature(T.TEXT_DOCUMENT_DEFINITION)
def definition(ls: KhServer, params: T.DefinitionParams):
    ix, occ, _, _ = ls.occurrence_at(params.text_document.uri, params.position)
    if occ is None:
        return None
    return [span_location(ix.texts, d.span) for d in ix.resolve(occ)] or None


@server.feature(T.TEXT_DOCUMENT_REFERENCES)
def references(ls: KhServer, params: T.ReferenceParams):
    """Uses in the file's own index and in every open world that imports it."""
    uri = params.text_document.uri
    ix, occ, key, _ = ls.occurrence_at(uri, params.position)
    if occ is None:
        return None
    out, seen = [], set()
    others = []
    for u, st in ls.states.items():
        if u != uri and st.loaded is not None and key in st.loaded.texts:
            st.index, st.loaded = index(st.loaded), None
        if u != uri and st.index is not None and st.index is not ix and key in st.index.files:
            others.append(st.index)
    for each in [ix, *others]:
        here = occ if each is ix else each.at(key, occ.span.start)
        if here is None:
            continue
        for o in each.references(each.resolve(here)):
            if not params.context.include_declaration and o.is_decl:
                continue
            k = (o.span.path, o.span.start, o.span.end)
            if k not in seen:
                seen.add(k)
                out.append(span_location(each.texts, o.span))
    return out


@server.feature(T.TEXT_DOCUMENT_HOVER)
def hover(ls: KhServer, params: T.HoverParams):
    ix, occ, key, kb = ls.occurrence_at(params.text_document.uri, params.position)
    if occ is None:
        return None
    # the grounded hierarchy of the world this index is of (rules may derive its pairs)
    parent = next((st.parent for st in ls.states.values() if st.index is ix), None)
    text = F.hover(ix, kb, occ, parent)
    if text is None:
        return None
    return T.Hover(T.MarkupContent(T.MarkupKind.Markdown, text),
                   lsp_range(_lines_of(ix.texts, key), occ.span))


@server.feature(T.TEXT_DOCUMENT_COMPLETION, T.CompletionOptions(trigger_characters=["(", ",", ":", "="]))
def completion(ls: KhServer, params: T.CompletionParams):
    uri = params.text_document.uri
    ix, key, _ = ls.index_for(uri)
    doc = ls.workspace.get_text_document(uri)
    text = doc.source
    offset = LineIndex(text).offset((params.position.line, params.position.character))
    items = F.completions(ix, key, text, offset) if ix is not None else []
    seen, out = set(), []
    for c in items:
        if c.label in seen:
            continue
        seen.add(c.label)
        out.append(T.CompletionItem(label=c.label, kind=_COMPLETION_KIND.get(c.kind),
                                    detail=f"{c.kind} {c.detail}".strip()))
    return T.CompletionList(is_incomplete=False, items=out)


@server.feature(T.TEXT_DOCUMENT_DOCUMENT_SYMBOL)
def document_symbols(ls: KhServer, params: T.DocumentSymbolParams):
    ix, key, _ = ls.index_for(params.text_document.uri)
    if ix is None:
        return []
    lines = _lines_of(ix.texts, key)

    def conv(s: F.Symbol) -> T.DocumentSymbol:
        return T.DocumentSymbol(name=s.name, kind=_SYMBOL_KIND.get(s.kind, T.SymbolKind.Object),
                                range=lsp_range(lines, s.span),
                                selection_range=lsp_range(lines, s.selection),
                                detail=s.detail or None,
                                children=[conv(c) for c in s.children] or None)

    return [conv(s) for s in F.outline(ix, key)]


@server.feature(T.TEXT_DOCUMENT_CODE_ACTION,
                T.CodeActionOptions(code_action_kinds=[T.CodeActionKind.QuickFix]))
def code_actions(ls: KhServer, params: T.CodeActionParams):
    out = []
    for d in params.context.diagnostics:
        if d.source not in (None, "khc"):
            continue
        hint = d.data.get("hint") if isinstance(d.data, dict) else None
        name = F.suggestion(hint) or F.suggestion(d.message)
        if name is None:
            continue
        out.append(T.CodeAction(
            title=f"Replace with '{name}'", kind=T.CodeActionKind.QuickFix, diagnostics=[d],
            is_preferred=True,
            edit=T.WorkspaceEdit(changes={params.text_document.uri: [
                T.TextEdit(range=d.range, new_text=name)]})))
    return out


def main() -> int:
    logging.basicConfig(level=logging.WARNING, format="khc lsp: %(message)s")
    # A lint of a large world allocates ~10^6 objects and frees nearly all of them by reference
    # counting (ASTs, KBs and diagrams hold no cycles), while the server keeps the last lint's
    # around: with the default threshold (700) the cyclic collector runs ~400 times a lint of
    # 10,000 cells and takes ~5 % of it. Every 50,000 allocations is enough for what it finds.
    gc.set_threshold(50_000, 20, 20)
    server.start_io()
    return 0
