"""Pass 8, unused: warnings for what is declared and never used, and an error for a root
file that declares nothing.

Reads: ``relations``, ``hierarchy``, ``sort_decl``, ``defined``, ``derived``, ``used``,
``param_spans``, ``used_params``. Writes: diagnostics.
"""

from __future__ import annotations

from khc import diagnostics as D
from khc.check.context import Context


def unused(ctx: Context) -> None:
    """Warn about every relation, sort, defined fluent, param and let nothing reads.

    Example: ``relation wall(cell);`` that no rule, pair or entry names gives KH701
    ("relation 'wall' is never used").
    """
    hier_rel = ctx.hierarchy.relation.text if ctx.hierarchy else None
    for name, decl in ctx.relations.items():
        if name not in ctx.used and name != hier_rel:
            ctx.err(D.UNUSED_RELATION, f"relation '{name}' is never used", decl.name.span)
    for name, decl in ctx.sort_decl.items():
        if name not in ctx.used:
            ctx.err(D.UNUSED_SORT, f"sort '{name}' is never used", decl.name.span)
    for name, decl in ctx.defined.items():
        if name not in ctx.derived:
            ctx.err(D.UNDEFINED_DEFINED_FLUENT, f"no rule defines '{name}'; it is always "
                    "false", decl.name.span)
        elif name not in ctx.used:
            ctx.err(D.UNUSED_DEFINED_FLUENT, f"defined fluent '{name}' is never read",
                    decl.name.span)
    for key, span in ctx.param_spans.items():
        if key not in ctx.used_params:
            ctx.err(D.UNUSED_PARAMETER, f"'{key[1]}' is never used", span)
    if not ctx.root.statements:
        ctx.err(D.EMPTY_FILE, "this file declares nothing", ctx.root.span)
