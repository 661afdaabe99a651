"""``.kh`` → :class:`khc.hierarchy.build.Hierarchy` → ``.hpomdp``: the compile job."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, fields
from pathlib import Path

from khc.diagnostics import Diagnostic
from khc.errors import KhcError, UsageError
from khc.hierarchy.artefact import report_path
from khc.hierarchy.build import Cache, Hierarchy, Options, ProgressFn, SolversFactory, \
    build_hierarchy, default_cache_dir
from khc.hierarchy.options import slip_delay_problem, start_spread_problem
from khc.pipeline import Timings, bottom_pomdp


class CompileError(KhcError):
    """The KB has errors: ``diagnostics`` says which (the CLI prints them and exits 1)."""

    def __init__(self, diagnostics: tuple[Diagnostic, ...]) -> None:
        super().__init__(f"{sum(d.is_error for d in diagnostics)} error(s) in the knowledge base")
        self.diagnostics = diagnostics


@dataclass(frozen=True)
class Compiled:
    hierarchy: Hierarchy
    diagnostics: tuple[Diagnostic, ...]
    timings: Timings
    #: every source file that went into the KB, the world first (for the artefact's hashes)
    sources: tuple[str, ...] = ()


def options_from(**kw) -> Options:
    known = {f.name for f in fields(Options)}
    unknown = sorted(set(kw) - known)
    if unknown:
        raise UsageError(f"unknown compile option {unknown[0]!r}; known: {', '.join(sorted(known))}")
    opts = Options(**kw)
    if opts.simulations < 1 or opts.max_steps < 1:
        raise UsageError("simulations and max_steps must be at least 1")
    if not 0.0 <= opts.discount < 1.0:
        raise UsageError(f"discount {opts.discount} must be in [0, 1) for abstract actions")
    problem = slip_delay_problem(opts.slip_delay) or start_spread_problem(opts.start_spread)
    if problem:
        raise UsageError(problem)
    return opts


def compile_world(path: str | Path, options: Options, *, jobs: int = 1,
                  cache_dir: Path | None | bool = True, progress: ProgressFn | None = None,
                  solvers: SolversFactory | None = None) -> Compiled:
    """Compile the world at ``path``; ``solvers`` says where its abstract actions are solved
    (default: this process and ``jobs - 1`` workers; a Dask cluster:
    :meth:`khc.hierarchy.cluster.Cluster.solvers`)."""
    timings = Timings()
    result = bottom_pomdp(path, timings=timings)
    if result.bottom is None:
        raise CompileError(result.diagnostics)
    kb = result.check.kb
    if kb.hierarchy is None or not result.parent:
        raise UsageError(f"{path}: the world has no hierarchical function; nothing to compile "
                         "(add 'hierarchy VARIABLE by RELATION;' and its pairs)")
    from khc.hierarchy.sst import build_sst

    with timings.stage("sst"):
        sst = build_sst(result.bottom, kb.hierarchy.variable, result.parent)
    folder = default_cache_dir() if cache_dir is True else (cache_dir or None)
    with timings.stage("build"):
        h = build_hierarchy(result.bottom, sst, options, jobs=jobs, cache=Cache(folder),
                            progress=progress, solvers=solvers)
    return Compiled(h, result.diagnostics, timings, kb.sources)


def write_artefact(compiled: Compiled, out: str | Path) -> None:
    from khc.hierarchy import artefact

    t0 = time.perf_counter()
    artefact.write(compiled.hierarchy, out, list(compiled.sources))
    compiled.timings.stages["write"] = time.perf_counter() - t0
    from khc.fsutil import atomic_write_text

    stats = compiled.hierarchy.stats
    atomic_write_text(report_path(out), json.dumps({
        "stages": {k: round(v, 4) for k, v in compiled.timings.stages.items()},
        "solved": stats["solved"], "shared": stats["shared"], "cached": stats["cached"],
        "levels": {str(d): {"abstract_actions": v["abstract_actions"], "solved": v["solved"],
                            "time_s": round(v["time_s"], 4)}
                   for d, v in stats["levels"].items()}}, indent=1) + "\n")


