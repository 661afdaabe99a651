"""The stages in order: parse → check → lower → ground → weigh (→ build, DESIGN.md).

Each stage is a plain function from one IR to the next; this module only chains them and
carries their diagnostics and timings. Heavy stages are imported when reached, so a check that
fails early never pays for clingo or scipy.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from khc.check import CheckResult, check_file
from khc.diagnostics import Diagnostic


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


def bottom_pomdp(path: str | Path, *, text: str | None = None, discount: float = 0.95,
                 timings: Timings | None = None, checked: CheckResult | None = None
                 ) -> BottomResult:
    """``.kh`` file → bottom POMDP: parse, check, lower, ground and weigh.

    ``checked`` is the check stage's result when the caller already has it.
    """
    timings = timings or Timings()
    if checked is None:
        with timings.stage("check"):
            checked = check_file(path, text)
    if checked.kb is None:
        return BottomResult(checked, None, checked.diagnostics, timings)
    from khc.ground import ground
    from khc.lower import lower
    from khc.weigh import weigh

    kb = checked.kb
    with timings.stage("lower"):
        program = lower(kb)
    with timings.stage("ground"):
        sizes = {g.index: (g.local_size(kb), len(g.actions)) for g in program.groups}
        diagram = ground(program, sizes)
    diags = [*checked.diagnostics, *diagram.diagnostics]
    if any(d.is_error for d in diagram.diagnostics):
        return BottomResult(checked, None, tuple(diags), timings)
    with timings.stage("weigh"):
        weighed = weigh(kb, diagram, discount)
    diags.extend(weighed.diagnostics)
    return BottomResult(checked, weighed.bottom, tuple(sorted(set(diags),
                                                              key=Diagnostic.sort_key)), timings)


def lint_file(path: str | Path, *, text: str | None = None, ground: bool = True
              ) -> tuple[Diagnostic, ...]:
    """Every diagnostic for one file: the checker's, and for a world that checks clean, those
    of grounding and weighing too (unless ``ground=False``)."""
    checked = check_file(path, text)
    if not ground or checked.kb is None or checked.kb.kind != "world":
        return checked.diagnostics
    return bottom_pomdp(path, text=text, checked=checked).diagnostics
