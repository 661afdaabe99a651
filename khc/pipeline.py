"""The stages in order: parse → check → lower → ground → weigh (→ build, DESIGN.md).

Each stage is a plain function from one IR to the next; this module only chains them and
carries their diagnostics and timings. Heavy stages are imported when reached, so a check that
fails early never pays for clingo or scipy.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from khc import diagnostics as D
from khc.check import CheckResult
from khc.check.checker import check_grounded, check_loaded
from khc.check.loader import Loaded, load
from khc.diagnostics import Diagnostic

#: Warnings about what one world does not use of a module (a relation it gives no pairs, a
#: table entry that weighs nothing there). General knowledge need not be used whole by every
#: world, so these are reported only for the world's own file (docs/semantics.md).
WORLD_USE_WARNINGS = frozenset({D.EMPTY_RELATION, D.UNUSED_ENTRY})


@dataclass
class Timings:
    """Wall-clock seconds per stage, in the order they ran (``--timings``)."""

    stages: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.stages[name] = self.stages.get(name, 0.0) + time.perf_counter() - t0


@dataclass(frozen=True)
class BottomResult:
    """The bottom POMDP (``None`` when any stage found errors) and every diagnostic."""

    check: CheckResult
    bottom: object | None  # khc.weigh.Bottom
    diagnostics: tuple[Diagnostic, ...]
    timings: Timings
    #: child value → parent value of the hierarchy (given as pairs or derived by rules)
    parent: dict | None = None


def bottom_pomdp(path: str | Path, *, text: str | None = None, discount: float = 0.95,
                 timings: Timings | None = None, checked: CheckResult | None = None,
                 loaded: Loaded | None = None) -> BottomResult:
    """``.kh`` file → bottom POMDP: parse, check, lower, ground and weigh; then the passes
    over the weighed model (connectivity).

    ``checked`` is the check stage's result when the caller already has it, ``loaded`` the
    parsed files it came from (the passes point into the world's text with them).
    """
    timings = timings or Timings()
    if checked is None:
        with timings.stage("check"):
            loaded = load(path, text)
            checked = check_loaded(loaded)
    if checked.kb is None:
        return BottomResult(checked, None, checked.diagnostics, timings)
    from khc.ground import ground
    from khc.lower import lower
    from khc.weigh import weigh

    kb = checked.kb
    too_large = state_space_refusal(kb)
    if too_large is not None:
        diags = tuple(sorted({*checked.diagnostics, too_large}, key=Diagnostic.sort_key))
        return BottomResult(checked, None, diags, timings)
    with timings.stage("lower"):
        program = lower(kb)
    with timings.stage("ground"):
        sizes = {g.index: (g.local_size(kb), len(g.actions)) for g in program.groups}
        diagram = ground(program, sizes)
    root = kb.path
    diags = [*checked.diagnostics, *_own(diagram.diagnostics, root)]
    if any(d.is_error for d in diagram.diagnostics):
        return BottomResult(checked, None, tuple(diags), timings)
    with timings.stage("weigh"):
        weighed = weigh(kb, diagram, discount)
    diags.extend(_own(weighed.diagnostics, root))
    weighed_ok = not any(d.is_error for d in weighed.diagnostics)
    with timings.stage("grounded checks"):
        grounded = check_grounded(kb, diagram, weighed.bottom if weighed_ok else None,
                                  loaded.files if loaded is not None else ())
    diags.extend(grounded.diags)
    parent = grounded.parent
    diags = sorted(set(diags), key=Diagnostic.sort_key)
    bottom = None if any(d.is_error for d in diags) else weighed.bottom
    return BottomResult(checked, bottom, tuple(diags), timings, parent)


def state_space_refusal(kb) -> Diagnostic | None:
    """KH909 when the product of the world's variables' value counts exceeds
    :data:`khc.weigh.MAX_PRODUCT`: computed from the sorts (exact integers), before lowering and
    grounding would spend minutes and memory on a world that cannot be enumerated."""
    from khc.weigh import MAX_PRODUCT

    counts = {v: len(kb.sorts[var.sort].values or ()) for v, var in kb.variables.items()
              if var.sort in kb.sorts}
    product = math.prod(counts.values())
    if not counts or product <= MAX_PRODUCT:
        return None
    first = next(iter(kb.variables.values()))
    each = " x ".join(f"{n:,} ({v})" for v, n in counts.items())
    return Diagnostic.make(D.STATE_SPACE_TOO_LARGE, f"the state space has {product:,} states "
                           f"({each}), more than khc enumerates ({MAX_PRODUCT:,})", first.span,
                           hint="fewer values, or fewer variables")


def _own(diags, root: str) -> list[Diagnostic]:
    return [d for d in diags if d.code not in WORLD_USE_WARNINGS or d.span.path == root]


def lint_file(path: str | Path, *, text: str | None = None, ground: bool = True,
              on_checked: Callable[[Loaded, CheckResult], None] | None = None,
              on_grounded: Callable[[BottomResult], None] | None = None
              ) -> tuple[Diagnostic, ...]:
    """Every diagnostic for one file: the checker's, and for a world that checks clean, those
    of grounding and weighing too (unless ``ground=False``).

    ``on_checked(loaded, checked)`` is called once the check stage is done, before grounding
    (the language server publishes the checker's diagnostics early and indexes the files);
    ``on_grounded(result)`` with the grounding's result where there was one (the server keeps
    its hierarchy, which rules may have derived, for hovers)."""
    loaded = load(path, text)
    checked = check_loaded(loaded)
    if on_checked is not None:
        on_checked(loaded, checked)
    kb = checked.kb
    if not ground or kb is None or kb.kind != "world" or not kb.variables or not kb.actions:
        return checked.diagnostics
    result = bottom_pomdp(path, text=text, checked=checked, loaded=loaded)
    if on_grounded is not None:
        on_grounded(result)
    return result.diagnostics
