"""Post-grounding pass, derived hierarchy: where rules derive the hierarchy's pairs, the
pairs the grounder found form the same balanced tree :func:`hierarchy.check_tree` asks of
explicit pairs (docs/language.md).

Reads: ``kb``, ``diagram``. Writes: ``parent`` (when the KB's hierarchy has none); diagnostics.
"""

from __future__ import annotations

from khc.check.context import Grounded
from khc.check.passes.hierarchy import check_tree


def derived_hierarchy(g: Grounded) -> None:
    """Check the hierarchy pairs the rules derived and keep their parent map.

    Example: ``is_in(C, S1) :- cell(C).`` under ``hierarchy robot_loc by is_in;`` gives
    ``g.parent == {"C1": "S1", ...}`` once grounded.
    """
    h = g.kb.hierarchy
    if h is None or h.parent is not None:
        return
    concrete = g.kb.sorts[g.kb.variables[h.variable].sort].values or ()
    facts = [((c, p), h.span) for c, p in g.diagram.hierarchy or ()]
    parent, diags, _ = check_tree(h.variable, h.relation, concrete,
                                  {a: h.span for a in h.abstract}, facts, {}, h.span)
    g.parent = parent
    g.diags.extend(diags)
