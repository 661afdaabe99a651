"""Read a root ``.kh`` file and everything it imports (stdlib modules by name, others by path).

Files come back in breadth-first order from the root, so every importer precedes what it
imports: the checker evaluates an importer's parameters before the arguments it passes on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from khc import diagnostics as D
from khc.diagnostics import Diagnostic, Span, did_you_mean
from khc.errors import InputError
from khc.resources import stdlib_dir
from khc.syntax import ast as A
from khc.syntax import parse_text


@dataclass(frozen=True, slots=True)
class ImportEdge:
    importer: str
    node: A.Import
    target: str


@dataclass(frozen=True, slots=True)
class Loaded:
    files: tuple[A.File, ...]
    edges: tuple[ImportEdge, ...]
    texts: dict[str, str]
    diagnostics: tuple[Diagnostic, ...]


def stdlib_modules() -> list[str]:
    return sorted(p.stem for p in stdlib_dir().glob("*.kh"))


def _display(path: Path) -> str:
    """Paths as the user sees them: relative to the working directory where possible."""
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def read_source(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=str(path)) from exc
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", path=str(path)) from exc


def load(root: str | Path, text: str | None = None) -> Loaded:
    """Load ``root`` (whose text may be given, e.g. an editor's unsaved buffer) and its imports.

    Raises :class:`InputError` only when the root itself cannot be read; problems with imports
    are diagnostics at the import statement.
    """
    root_path = Path(root).resolve()
    root_name = _display(Path(root)) if not Path(root).is_absolute() else _display(root_path)
    if text is None:
        try:
            root_text = read_source(root_path)
        except InputError as exc:
            raise InputError(exc.message, path=str(root)) from exc
    else:
        root_text = text
    files: list[A.File] = []
    edges: list[ImportEdge] = []
    texts: dict[str, str] = {}
    diags: list[Diagnostic] = []
    by_real: dict[Path, str] = {root_path: root_name}
    queue: list[tuple[Path, str, str]] = [(root_path, root_name, root_text)]
    ancestors: dict[str, tuple[str, ...]] = {root_name: ()}
    while queue:
        real, name, source = queue.pop(0)
        result = parse_text(source, name)
        files.append(result.file)
        texts[name] = source
        diags.extend(result.diagnostics)
        seen_here: dict[str, A.Import] = {}
        for stmt in result.file.statements:
            if not isinstance(stmt, A.Import):
                continue
            target = _resolve(stmt, real)
            if target is None:
                modules = stdlib_modules()
                hint = did_you_mean(stmt.target, modules) if not stmt.is_path else None
                diags.append(Diagnostic.make(
                    D.UNKNOWN_IMPORT, f"no module '{stmt.target}'"
                    + ("" if stmt.is_path else " in the standard library"), stmt.target_span,
                    hint=hint or ("the standard library has: " + ", ".join(modules)
                                  if not stmt.is_path else "paths are relative to this file")))
                continue
            if target in by_real and by_real[target] in ancestors[name] + (name,):
                diags.append(Diagnostic.make(
                    D.IMPORT_CYCLE, f"importing '{stmt.target}' here makes an import cycle",
                    stmt.target_span))
                continue
            key = str(target)
            if key in seen_here:
                diags.append(Diagnostic.make(
                    D.DUPLICATE_IMPORT, f"'{stmt.target}' is already imported",
                    stmt.target_span, notes=(D.Note("first imported here",
                                                    seen_here[key].target_span),)))
                continue
            seen_here[key] = stmt
            if target in by_real:  # imported by another file already: one copy, one scope
                edges.append(ImportEdge(name, stmt, by_real[target]))
                continue
            target_name = _display(target)
            try:
                target_text = read_source(target)
            except InputError as exc:
                diags.append(Diagnostic.make(D.UNREADABLE, exc.message, stmt.target_span))
                continue
            by_real[target] = target_name
            ancestors[target_name] = ancestors[name] + (name,)
            edges.append(ImportEdge(name, stmt, target_name))
            queue.append((target, target_name, target_text))
    return Loaded(tuple(files), tuple(edges), texts, tuple(diags))


def _resolve(stmt: A.Import, importer: Path) -> Path | None:
    """The file an import names, or ``None`` when there is none: a path no file system can
    hold (a NUL byte, a name too long) is no file either, and gets the same KH120."""
    try:
        if stmt.is_path:
            candidate = (importer.parent / stmt.target).resolve()
            return candidate if candidate.is_file() else None
        for folder in (importer.parent, stdlib_dir()):
            candidate = (folder / f"{stmt.target}.kh").resolve()
            if candidate.is_file() and candidate != importer:
                return candidate
    except (OSError, ValueError):
        return None
    return None


def file_span(path: str) -> Span:
    return Span(path, 1, 1, 1, 2, 0, 1)
