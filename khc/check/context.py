"""The checker's shared state: one symbol table that its passes fill in order.

:class:`Context` is a mutable builder, alive only while :func:`khc.check.checker.check_loaded`
runs its passes (the result it becomes, :class:`khc.kb.KB`, is frozen). Each field says which
pass writes it; a pass reads only fields written by the passes before it in
:data:`khc.check.checker.PASSES`, and each pass's docstring lists what it reads and writes.
The methods are the queries and reports more than one pass needs.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

from khc import diagnostics as D
from khc import kb as K
from khc.check.exprs import FUNCTIONS
from khc.check.loader import Loaded
from khc.diagnostics import Diagnostic, Note, Span, did_you_mean
from khc.syntax import ast as A

#: Names a declaration may not take.
RESERVED = frozenset({K.INT_SORT, *FUNCTIONS})


@dataclass(slots=True, eq=False)
class Context:
    """The symbol table of one check, and the diagnostics found so far."""

    loaded: Loaded
    #: every diagnostic so far (the loader's first); every pass appends
    diags: list[Diagnostic]

    # -- declarations --------------------------------------------------------------------
    #: declared name → (kind of declaration, where); the hierarchy's relation too
    names: dict[str, tuple[str, Span]] = field(default_factory=dict)
    sort_decl: dict[str, A.SortDecl] = field(default_factory=dict)
    #: a sort with values → its values in order (an open sort of a module has none)
    sort_values: dict[str, list[str | int]] = field(default_factory=dict)
    sort_values_span: dict[str, Span] = field(default_factory=dict)
    #: a value → the sorts it belongs to, and where it was first listed
    value_sorts: dict[str | int, set[str]] = field(default_factory=lambda: defaultdict(set))
    value_span: dict[str | int, Span] = field(default_factory=dict)
    variables: dict[str, A.VarDecl] = field(default_factory=dict)
    obs: dict[str, A.ObsDecl] = field(default_factory=dict)
    #: action → (its name, the variables it says it modifies)
    actions: dict[str, tuple[A.Name, tuple[A.Name, ...]]] = field(default_factory=dict)
    relations: dict[str, A.RelationDecl] = field(default_factory=dict)
    defined: dict[str, A.DefinedDecl] = field(default_factory=dict)
    abstract: dict[str, Span] = field(default_factory=dict)
    hierarchy: A.HierarchyStmt | None = None

    # -- parameters ----------------------------------------------------------------------
    #: file → its params and lets, evaluated (a name whose definition failed is absent)
    scopes: dict[str, dict[str, float]] = field(default_factory=dict)
    #: (file, name) → where the param or let is defined
    param_spans: dict[tuple[str, str], Span] = field(default_factory=dict)
    #: the params and lets some expression reads (parameters, tables)
    used_params: set[tuple[str, str]] = field(default_factory=set)
    #: (file, name) → the param's or let's own expression in that file
    param_exprs: dict[tuple[str, str], A.Expr] = field(default_factory=dict)
    #: (module, param) → the import argument that sets it, and the importer's path
    set_by_import: dict[tuple[str, str], tuple[A.Assign, str]] = field(default_factory=dict)
    #: (code, span) of what was reported at an import argument: one diagnostic per argument
    #: (parameters, tables), however many of the module's expressions it breaks
    reported_at_import: set[tuple[str, Span]] = field(default_factory=set)

    # -- pairs ---------------------------------------------------------------------------
    #: relation → its explicit tuples with their spans (the hierarchy's relation too)
    facts: dict[str, list[tuple]] = field(default_factory=lambda: defaultdict(list))
    #: values in hierarchy pairs that were rejected (pairs, hierarchy: no "no parent" for them)
    hier_rejected: set[object] = field(default_factory=set)

    # -- rules ---------------------------------------------------------------------------
    #: relations and defined fluents some rule derives
    derived: set[str] = field(default_factory=set)
    statics: list[K.StaticRule] = field(default_factory=list)
    definitions: list[K.DefinedRule] = field(default_factory=list)
    laws: list[K.CausalLaw] = field(default_factory=list)
    executability: list[K.Executability] = field(default_factory=list)
    constraints: list[K.StateConstraint] = field(default_factory=list)

    #: relations, sorts and defined fluents something reads (declarations, rules, tables)
    used: set[str] = field(default_factory=set)

    # -- tables --------------------------------------------------------------------------
    #: table kind → actions with entries written, valid or not (no "no entries" for a typo)
    written: dict[str, set[str]] = field(
        default_factory=lambda: {"transition": set(), "observation": set()})
    transitions: dict[str, list] = field(default_factory=dict)
    observations: dict[str, list] = field(default_factory=dict)

    # -- actions, hierarchy --------------------------------------------------------------
    #: the actions that modify exactly one declared variable (actions)
    resolved_actions: dict[str, K.Action] = field(default_factory=dict)
    #: the hierarchical function, checked (hierarchy)
    resolved_hierarchy: K.Hierarchy | None = None

    @property
    def root(self) -> A.File:
        return self.loaded.files[0]

    @property
    def kind(self) -> str:
        """``world`` or ``module`` (a file without a header is a world)."""
        return self.root.header.kind if self.root.header else "world"

    def err(self, code: str, message: str, span: Span, *, notes: Iterable[Note] = (),
            hint: str | None = None) -> None:
        self.diags.append(Diagnostic.make(code, message, span, notes=tuple(notes), hint=hint))

    def statements(self, kind: type) -> Iterator[tuple[A.File, object]]:
        """Every statement of type ``kind``, with its file: imported files first, so a clash
        between a module and the world that imports it is reported in the world, where the
        second declaration is."""
        for f in reversed(self.loaded.files):
            for s in f.statements:
                if isinstance(s, kind):
                    yield f, s

    def undefined(self, name: A.Name, code: str, what: str, candidates: Iterable[str]) -> None:
        self.err(code, f"{what} '{name.text}' is not declared", name.span,
                 hint=did_you_mean(name.text, candidates))

    def check_value(self, v: str | int, sort: str, span: Span, where: str) -> bool:
        """Whether ``v`` is a value of ``sort``; reports why not (``where`` names the relation
        or position that expects it)."""
        if sort == K.INT_SORT:
            if isinstance(v, int):
                return True
            self.err(D.SORT_MISMATCH, f"'{v}' is not an integer ({where} expects int here)", span)
            return False
        if sort not in self.sort_decl:
            return False  # reported at the declaration
        if isinstance(v, str) and v not in self.value_sorts and v not in self.abstract:
            self.err(D.UNDEFINED_VALUE, f"'{v}' is not a value of any sort", span,
                     hint=did_you_mean(v, self.sort_values.get(sort, ())))
            return False
        if sort not in self.sort_values:
            return True  # an open sort in a module checked on its own
        if sort in self.value_sorts.get(v, ()):
            return True
        self.err(D.SORT_MISMATCH, f"'{v}' is not a {sort} ({where} expects {sort} here)", span,
                 hint=f"'{v}' is a {', '.join(sorted(self.value_sorts[v]))}"
                 if v in self.value_sorts else None)
        return False

    def in_root(self, span: Span) -> Span:
        """``span`` if it is in the root file, else the root's import that brings its file in
        (what the world's author must fix is in the world, not in a library module)."""
        if span.path == self.root.path:
            return span
        importer_of = {}
        for e in self.loaded.edges:
            importer_of.setdefault(e.target, e)
        path, seen = span.path, set()
        while path in importer_of and path not in seen:
            seen.add(path)
            e = importer_of[path]
            if e.importer == self.root.path:
                return e.node.target_span
            path = e.importer
        return self.root.header.span if self.root.header else span


@dataclass(slots=True, eq=False)
class Grounded:
    """What the passes after grounding see (:data:`khc.check.checker.GROUNDED_PASSES`): the
    checked KB, the grounded diagram (:class:`khc.ground.Diagram`), the weighed bottom
    POMDP (:class:`khc.weigh.Bottom`; ``None`` where weighing found errors) and the parsed
    sources; and what they
    write: diagnostics and the hierarchy's parent map."""

    kb: K.KB
    diagram: object
    bottom: object | None
    #: the parsed sources, the world's first (:class:`khc.check.loader.Loaded`), where a
    #: diagnostic may point at the world's own statements
    files: tuple = ()
    diags: list[Diagnostic] = field(default_factory=list)
    #: child value → parent value of the hierarchy: the KB's pairs, or (derived_hierarchy)
    #: those the rules derived; ``None`` without a hierarchy
    parent: dict | None = None
