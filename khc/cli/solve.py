"""``khc solve MODEL``: solve a Cassandra ``.pomdp`` model and save the alpha-vector policy
(``-o FILE.policy``: APPL's XML; any other name: khc's ``.npz``)."""

from __future__ import annotations

import json
import sys


def register(subparsers) -> None:
    from khc.solvers import DEFAULT, REGISTRY

    p = subparsers.add_parser("solve", help="solve a .pomdp model and write its policy",
                              description="Solve a Cassandra .pomdp model. Prints one line per "
                              "improvement of the bounds, then a summary.")
    p.add_argument("model", help="the .pomdp file")
    p.add_argument("--solver", default=DEFAULT, choices=list(REGISTRY),
                   help=f"backend (default {DEFAULT})")
    p.add_argument("--time-limit", type=float, default=10.0, metavar="S",
                   help="wall-clock budget in seconds (default 10)")
    p.add_argument("--precision", type=float, default=1e-3, metavar="P",
                   help="target gap at the start belief / Bellman precision (default 1e-3)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--belief-points", type=int, default=None, metavar="N",
                   help="belief-set size for pbvi/perseus (default: the solver's)")
    p.add_argument("--max-iterations", type=int, default=None, metavar="N",
                   help="stop after N iterations (trials, stages or expansions)")
    p.add_argument("--horizon", type=int, default=None, metavar="H",
                   help="plan for H steps (needed for discount-1 models; pbvi, qmdp, fib)")
    p.add_argument("--format", choices=("text", "json"), default="text")
    p.add_argument("-o", "--output", metavar="POLICY",
                   help="write the policy here: APPL's policy XML for a name ending in "
                   ".policy (pomdpsim/pomdpeval read it), khc's exact .npz otherwise")
    p.set_defaults(run=run)


def run(args) -> int:
    from khc.cli._model import read_model
    from khc.solvers import solve
    from khc.solvers.result import Settings

    settings = Settings(time_limit=args.time_limit, precision=args.precision,
                        belief_points=args.belief_points, max_iterations=args.max_iterations,
                        seed=args.seed, horizon=args.horizon)
    if args.output:  # fail before a long solve, not after it
        import os
        from khc.errors import UsageError
        parent = os.path.dirname(os.path.abspath(args.output))
        if not os.path.isdir(parent):
            raise UsageError(f"cannot write policy {args.output!r}: no directory {parent!r}")
    model = read_model(args.model)
    text = args.format == "text"
    live = _live_table() if text and sys.stdout.isatty() else None
    if text and live is None:
        print(f"{'time':>8} {'lower':>12} {'upper':>12} {'gap':>10} {'#alpha':>7} {'#beliefs':>8}")

    def progress(rec) -> None:
        if not text:
            return
        row = (f"{rec.time_s:8.2f}", f"{rec.lower:12.6g}", _fmt(rec.upper, 12),
               _fmt(rec.gap, 10), f"{rec.alphas:7d}", f"{rec.beliefs:8d}")
        if live is not None:
            live.add(row)
        else:
            print(" ".join(row), flush=True)

    try:
        result = solve(model, args.solver, settings, progress)
    finally:
        if live is not None:
            live.stop()
    if args.output:
        result.policy.save(args.output)
    summary = result.summary()
    if args.output:
        summary["policy"] = args.output
    if text:
        bound = "lower" if result.lower_is_bound else "value"
        print(f"{result.solver}: {result.status} after {result.time_s:.2f} s, "
              f"{result.iterations} iterations; {bound} {result.lower:.6g}, "
              f"upper {_fmt(result.upper, 0).strip()}, {len(result.policy)} alpha vectors"
              + (f"; policy written to {args.output}" if args.output else ""))
    else:
        print(json.dumps(summary, sort_keys=True))
    return 0


def _fmt(x, width: int) -> str:
    return f"{'-':>{width}}" if x is None else f"{x:{width}.6g}"


class _RichTable:
    """A live table of progress rows (only when rich is installed and stdout is a terminal)."""

    def __init__(self, rich_live, table_cls) -> None:
        self._table_cls = table_cls
        self.rows: list[tuple[str, ...]] = []
        self.live = rich_live.Live(self._render(), refresh_per_second=8)
        self.live.start()

    def _render(self):
        t = self._table_cls("time", "lower", "upper", "gap", "#alpha", "#beliefs")
        for r in self.rows[-15:]:
            t.add_row(*(c.strip() for c in r))
        return t

    def add(self, row) -> None:
        self.rows.append(row)
        self.live.update(self._render())

    def stop(self) -> None:
        self.live.stop()


def _live_table():
    try:
        import rich.live
        from rich.table import Table
    except ImportError:
        return None
    return _RichTable(rich.live, Table)
