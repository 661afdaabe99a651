"""Check stage: parsed files → a resolved, typed :class:`khc.kb.KB`, or diagnostics.

The checker is a list of passes (:data:`PASSES`, one module each under
:mod:`khc.check.passes`) over one symbol table, :class:`khc.check.context.Context`. Every pass
runs even after errors (each skips only what an earlier error makes meaningless), so one run
reports as many independent problems as it can. Each pass's docstring says what it reads and
writes.

Passes that need the grounded world (the bottom POMDP) are listed in :data:`GROUNDED_PASSES`;
:func:`khc.pipeline.bottom_pomdp` runs them through :func:`check_grounded` once grounding
found no errors.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from khc import kb as K
from khc.check.context import Context, Grounded
from khc.check.loader import Loaded
from khc.check.passes.actions import actions
from khc.check.passes.cascades import cascades
from khc.check.passes.connectivity import connectivity
from khc.check.passes.declarations import declarations
from khc.check.passes.derived_hierarchy import derived_hierarchy
from khc.check.passes.hierarchy import check_tree, hierarchy
from khc.check.passes.pairs import pairs
from khc.check.passes.parameters import parameters
from khc.check.passes.rules import rules
from khc.check.passes.tables import tables
from khc.check.passes.unused import unused
from khc.diagnostics import Diagnostic
from khc.syntax import ast as A

#: The checker's passes in order; each reads what the ones before it wrote.
PASSES = (
    declarations,  # names, sorts and their values, variables, actions, relations, hierarchy
    parameters,    # params and lets, with the importers' arguments
    pairs,         # the specific knowledge: explicit tuples
    rules,         # rules and laws: resolution, sorts, safety, stratification
    tables,        # transition and observation entries
    actions,       # each action one variable, each variable its actions and observations
    hierarchy,     # the hierarchy's explicit pairs form a balanced tree
    unused,        # warnings for what nothing uses
    cascades,      # last: drop what a syntax error or a lost import may have caused
)

#: Passes over the grounded world, in order (:func:`check_grounded`): a check that needs the
#: ground pairs or the bottom POMDP goes here, one module each under khc/check/passes/.
GROUNDED_PASSES = (
    derived_hierarchy,  # the hierarchy's derived pairs form a balanced tree
    connectivity,       # every state can reach every other (KH804)
)


@dataclass(frozen=True, slots=True)
class CheckResult:
    kb: K.KB | None
    diagnostics: tuple[Diagnostic, ...]

    @property
    def ok(self) -> bool:
        return not any(d.is_error for d in self.diagnostics)


def check_loaded(loaded: Loaded) -> CheckResult:
    """Run :data:`PASSES` over ``loaded``: the KB when no error was found, and every diagnostic
    (the loader's and the parser's included), sorted."""
    ctx = Context(loaded, list(loaded.diagnostics))
    for check in PASSES:
        check(ctx)
    diags = tuple(sorted(set(ctx.diags), key=Diagnostic.sort_key))
    if any(d.is_error for d in diags):
        return CheckResult(None, diags)
    return CheckResult(_kb(ctx), diags)


def check_grounded(kb: K.KB, diagram: object, bottom: object | None,
                   files: tuple[A.File, ...] = ()) -> Grounded:
    """Run :data:`GROUNDED_PASSES` over a grounded world: ``diagram`` is what the grounder
    gave (:class:`khc.ground.Diagram`), ``bottom`` the weighed bottom POMDP or ``None``
    where weighing found errors, ``files`` the parsed sources, the world's first. The result
    carries their diagnostics and the hierarchy's parent map."""
    g = Grounded(kb, diagram, bottom, tuple(files),
                 parent=kb.hierarchy.parent if kb.hierarchy else None)
    for check in GROUNDED_PASSES:
        check(g)
    return g


def _kb(ctx: Context) -> K.KB:
    return K.KB(
        name=ctx.root.header.name.text if ctx.root.header else _stem(ctx.root.path),
        kind=ctx.kind, path=ctx.root.path,
        sorts={n: K.Sort(n, tuple(ctx.sort_values[n]) if n in ctx.sort_values else None,
                         d.name.span) for n, d in ctx.sort_decl.items()},
        variables={n: K.Variable(n, d.sort.text, ctx.obs[n].sort.text if n in ctx.obs
                                 else None, d.name.span) for n, d in ctx.variables.items()},
        actions=ctx.resolved_actions,
        relations={n: K.Relation(n, tuple(s.text for s in d.sorts),
                                 tuple(v for v, _ in ctx.facts.get(n, [])), d.name.span,
                                 n in ctx.derived) for n, d in ctx.relations.items()},
        defined={n: K.DefinedFluent(n, tuple(s.text for s in d.sorts), d.name.span)
                 for n, d in ctx.defined.items()},
        rules=tuple(ctx.statics), definitions=tuple(ctx.definitions), laws=tuple(ctx.laws),
        executability=tuple(ctx.executability), constraints=tuple(ctx.constraints),
        transitions={a: tuple(e) for a, e in ctx.transitions.items()},
        observations={a: tuple(e) for a, e in ctx.observations.items()},
        hierarchy=ctx.resolved_hierarchy,
        renormalize=frozenset(s.what for _, s in ctx.statements(A.Renormalize)),
        sources=tuple(f.path for f in ctx.loaded.files),
    )


def _stem(path: str) -> str:
    return Path(path).stem


__all__ = ["GROUNDED_PASSES", "PASSES", "CheckResult", "check_grounded", "check_loaded",
           "check_tree"]
