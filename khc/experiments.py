"""The paper's experiments (section 7, table ``tab:exp-config``): HP against FP and TLP on
generated worlds, as ``khc bench`` runs them (docs/experiments.md).

A *configuration* is one row of the table: sizes, sigma, the initial belief and the planners its
set runs (set 2 has no TLP, which needs the initial building; set 3 no FP). Configurations that
share a world (sizes and sigma) share its compile and its start/goal pairs. The unit of work is
one (world, planner): it generates and compiles the world, initialises the planner, and runs its
configurations; each gives one result row (:data:`COLUMNS`).

Everything random is seeded from ``seed`` and the row's own key, never from a shared stream, so a
row's results do not depend on which other rows ran before it in the same process: that is what
lets ``--resume`` skip the rows already written and still give the rows an uninterrupted run
gives (timings aside, and so long as no solve stops on its time limit).
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from khc.errors import UsageError
from khc.hierarchy.options import Options
from khc.run import ABSTRACT_ARRIVAL, CONFIDENCE

SETS = (1, 2, 3)
SIGMAS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
SIZES = ((2, 2, 2), (3, 2, 2), (3, 3, 2), (3, 3, 3))  # (section, room, building)
PLANNER_ORDER = ("hp", "tlp", "fp")

#: the columns of results.csv, in order (results.json holds the same rows, plus the failures)
COLUMNS = ("set", "sigma", "section", "room", "building", "cells", "belief", "planner", "runs",
           "success_ratio", "expected_success_mean", "expected_success_std",
           "path_relative_cost_mean", "path_relative_cost_std", "relative_error_mean",
           "relative_error_std", "init_time_s", "planning_time_s_mean", "planning_time_s_std",
           "planning_time_s_median", "steps_mean", "wall_s", "khc_version", "seed", "options")
#: the columns that are measured times (they differ between any two runs)
TIME_COLUMNS = ("init_time_s", "planning_time_s_mean", "planning_time_s_std",
                "planning_time_s_median", "wall_s")


@dataclass(frozen=True, slots=True)
class Config:
    set: int
    section: int
    room: int
    building: int
    sigma: float
    belief: str          # "known" or "uniform"
    planners: tuple[str, ...]

    @property
    def world(self) -> tuple[int, int, int, float]:
        return (self.section, self.room, self.building, self.sigma)

    def key(self, planner: str) -> tuple:
        return (self.set, self.sigma, self.section, self.room, self.building, self.belief,
                planner)

    @property
    def cells(self) -> int:
        side = self.section * self.room * self.building
        return 2 * side * side


def configurations(sets=SETS, sigmas=None, sizes=None) -> list[Config]:
    """The table's rows for ``sets`` (22 for all three), optionally only some sigmas (sets 1
    and 2) or sizes (set 3)."""
    out: list[Config] = []
    for s in sets:
        if s in (1, 2):
            for sigma in SIGMAS:
                if sigmas is None or any(abs(sigma - x) < 1e-9 for x in sigmas):
                    out.append(Config(s, 2, 2, 2, sigma, "known" if s == 1 else "uniform",
                                      ("hp", "tlp", "fp") if s == 1 else ("hp", "fp")))
        elif s == 3:
            for size in SIZES:
                if sizes is None or size in sizes:
                    out.append(Config(3, *size, 0.2, "known", ("hp", "tlp")))
        else:
            raise UsageError(f"there is no experiment set {s}; the sets are 1, 2 and 3")
    return out


def row_key(row: dict) -> tuple:
    return (int(row["set"]), float(row["sigma"]), int(row["section"]), int(row["room"]),
            int(row["building"]), row["belief"], row["planner"])


def order_key(row: dict) -> tuple:
    """The rows' order in the outputs: the table's order, then HP, TLP, FP."""
    k = row_key(row)
    return k[:6] + (PLANNER_ORDER.index(k[6]),)


@dataclass(frozen=True, slots=True)
class Unit:
    """One world and one planner, with the configurations of that world it runs."""

    world: tuple[int, int, int, float]
    planner: str
    configs: tuple[Config, ...]

    @property
    def cost(self) -> float:
        """A rough relative cost, to hand the largest units out first."""
        section, room, building, sigma = self.world
        cells = 2 * (section * room * building) ** 2
        per = {"hp": 1.0, "tlp": 4.0, "fp": 12.0}[self.planner]
        return per * cells * (1.0 + 2.0 * sigma) * len(self.configs)


def units(configs: list[Config], done: set[tuple] = frozenset()) -> list[Unit]:
    """Group the (configuration, planner) rows not in ``done`` by world and planner."""
    groups: dict[tuple, list[Config]] = {}
    for c in configs:
        for p in c.planners:
            if c.key(p) not in done:
                groups.setdefault((c.world, p), []).append(c)
    out = [Unit(w, p, tuple(cs)) for (w, p), cs in groups.items()]
    return sorted(out, key=lambda u: -u.cost)


#: the compile's default slip delay (``Options.slip_delay``), which the bench's worlds use
SLIP_DELAY = Options().slip_delay


@dataclass(frozen=True, slots=True)
class BenchOptions:
    runs: int = 233
    seed: int = 0
    solver: str = "dense"
    time_limit: float = 2.0
    precision: float = 5.0
    #: how runs end (:class:`khc.run.policy.RunLimits`): the arrival confidence of every
    #: planner, and how HP's abstract actions end
    confidence: float = CONFIDENCE
    interrupt: bool = False
    abstract_arrival: float | None = ABSTRACT_ARRIVAL
    #: HP's request policies pass control down on the belief (:class:`khc.run.policy.
    #: RunLimits`)
    request_arrival: bool = True
    #: the compile's slip delay (:attr:`khc.hierarchy.options.Options.slip_delay`; ``None``:
    #: the paper's eq:aa-t-6)
    slip_delay: float | None = SLIP_DELAY
    #: the compile's :attr:`khc.hierarchy.options.Options.nonexec_wait`
    nonexec_wait: bool = Options().nonexec_wait
    #: the compile's :attr:`khc.hierarchy.options.Options.start_spread`
    start_spread: float = Options().start_spread
    #: the compile's :attr:`khc.hierarchy.options.Options.simulations` (M, simulations per
    #: abstract action)
    simulations: int = Options().simulations

    def compile_options(self) -> dict:
        out = {"solver": self.solver, "time_limit": self.time_limit,
               "precision": self.precision, "seed": self.seed, "slip_delay": self.slip_delay,
               "nonexec_wait": self.nonexec_wait}
        if self.start_spread:
            # only where it is set: benches made before it existed resume as they were
            out["start_spread"] = self.start_spread
        if self.simulations != Options().simulations:
            out["simulations"] = self.simulations
        return out

    def run_options(self) -> dict:
        return {"confidence": self.confidence, "interrupt": self.interrupt,
                "abstract_arrival": self.abstract_arrival,
                "request_arrival": self.request_arrival}

    def limits(self):
        from khc.run.policy import RunLimits

        return RunLimits(confidence=self.confidence, interrupt=self.interrupt,
                         abstract_arrival=self.abstract_arrival,
                         request_arrival=self.request_arrival)


def seed_of(*parts) -> list[int]:
    """An integer seed sequence from a row's key (sigma as hundredths, names as code points)."""
    out: list[int] = []
    for p in parts:
        if isinstance(p, str):
            out.extend(ord(ch) for ch in p)
        elif isinstance(p, float):
            out.append(int(round(p * 100)))
        else:
            out.append(int(p))
    return out


def draw_pairs(h, runs: int, seed: int, world: tuple) -> list[tuple[int, int]]:
    """(start, goal) per run as the paper draws them: one cell in each of the two end buildings
    (top-level nodes), which of them is the start chosen at random."""
    node = h.sst.ancestor_map(1)
    first, last = np.flatnonzero(node == node.min()), np.flatnonzero(node == node.max())
    if node.min() == node.max():
        raise UsageError("the world has a single top-level node; the experiments need two")
    rng = np.random.default_rng(seed_of(seed, *world, "pairs"))
    pairs = []
    for _ in range(runs):
        a, b = int(rng.choice(first)), int(rng.choice(last))
        pairs.append((a, b) if rng.random() < 0.5 else (b, a))
    return pairs


def world_file(world: tuple, seed: int, folder: Path) -> Path:
    """Generate the world (``khc gen``) as a .kh file in ``folder``."""
    from khc.gen import WorldSpec, generate, render

    section, room, building, sigma = world
    spec = WorldSpec(building=building, room=room, section=section, buildings=2, sigma=sigma,
                     seed=seed)
    path = folder / f"w{section}x{room}x{building}-s{sigma:g}.kh"
    path.write_text(render(generate(spec)), encoding="utf-8")
    return path


#: called after every run with the number of runs just done (1)
Tick = Callable[[int], None]


def run_unit(unit: Unit, opts: BenchOptions, tick: Tick | None = None) -> list[dict]:
    """Generate, compile, initialise and run one unit; its result rows."""
    from khc import __version__
    from khc.hierarchy.compile import compile_world, options_from
    from khc.run.episodes import ShortestPaths, outcome_record, summarise
    from khc.run.planners import planner as make_planner
    from khc.run.runner import run_episode

    with tempfile.TemporaryDirectory(prefix="khc-bench-") as tmp:
        path = world_file(unit.world, opts.seed, Path(tmp))
        t0 = time.perf_counter()
        h = compile_world(path, options_from(**opts.compile_options()), cache_dir=False
                          ).hierarchy
        compile_s = time.perf_counter() - t0
    cache: dict = {}
    planner = make_planner(unit.planner, h, cache)
    # HP's initialisation is the compile and its request skeletons; TLP's, its legs and the
    # skeletons of its final policies (both in planner.init_time_s)
    init = compile_s + planner.init_time_s if unit.planner == "hp" else planner.init_time_s
    paths = ShortestPaths(h.bottom.model)
    pairs = draw_pairs(h, opts.runs, opts.seed, unit.world)
    rows = []
    limits = opts.limits()
    for c in unit.configs:
        rng = np.random.default_rng(seed_of(opts.seed, *c.key(unit.planner)))
        episodes, traces = [], []
        t0 = time.perf_counter()
        for start, goal in pairs:
            lines: list[dict] = []
            ep, _ = run_episode(h, goal, start, belief=c.belief, rng=rng, paths=paths,
                                cache=cache, planner=planner, limits=limits,
                                on_step=_recorder(lines))
            lines.append(outcome_record(0, ep, h.bottom.model))
            episodes.append(ep)
            traces.append(lines)
            if tick:
                tick(1)
        s = summarise(episodes)
        row = {"set": c.set, "sigma": c.sigma, "section": c.section, "room": c.room,
               "building": c.building, "cells": h.bottom.model.n_states, "belief": c.belief,
               "planner": unit.planner, "runs": len(episodes),
               "success_ratio": s["success_ratio"],
               "expected_success_mean": s["expected_success_mean"],
               "expected_success_std": s["expected_success_std"],
               "path_relative_cost_mean": s["path_relative_cost_mean"],
               "path_relative_cost_std": s["path_relative_cost_std"],
               "relative_error_mean": s["relative_error_mean"],
               "relative_error_std": s["relative_error_std"],
               "init_time_s": init if unit.planner != "fp" else None,
               "planning_time_s_mean": s["planning_time_s_mean"],
               "planning_time_s_std": s["planning_time_s_std"],
               "planning_time_s_median": s["planning_time_s_median"],
               "steps_mean": s["steps_mean"], "wall_s": time.perf_counter() - t0,
               "khc_version": __version__, "seed": opts.seed,
               "options": json.dumps({**opts.compile_options(), **opts.run_options()},
                                     sort_keys=True),
               "failures": s["failures"],
               # not a column: khc bench writes it to runs/ and draws it (docs/show.md)
               TYPICAL_RUN: traces[typical(episodes)]}
        rows.append(row)
    return rows


#: the key of a row's typical run (its trace lines) until ``khc bench`` writes it to runs/
TYPICAL_RUN = "typical_run"


def _recorder(lines: list[dict]):
    """An ``on_step`` that keeps each step's trace line (:func:`khc.run.episodes.step_record`:
    a few names per step, whatever the world's size)."""
    from khc.run.episodes import step_record

    def on_step(policy, stack, action, obs, state) -> None:
        lines.append(step_record(0, policy, stack, action, obs, state))

    return on_step


def typical(episodes) -> int:
    """The index of a configuration's typical run: among its successful runs (all of them
    when none succeeded), the one whose number of steps is the median's (the first such)."""
    pool = [i for i, e in enumerate(episodes) if e.success] or list(range(len(episodes)))
    steps = sorted(episodes[i].steps for i in pool)
    median = steps[(len(steps) - 1) // 2]
    return next(i for i in pool if episodes[i].steps == median)


def run_name(row: dict) -> str:
    """The file name (no suffix) of a row's typical run in the bench's runs/ folder."""
    return (f"set{row['set']}-{row['section']}x{row['room']}x{row['building']}-"
            f"s{float(row['sigma']):g}-{row['belief']}-{row['planner']}")


# ----------------------------------------------------------------------------------- outputs
def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(round(v, 6))
    return str(v)


def to_csv(rows: list[dict]) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in sorted(rows, key=order_key):
        w.writerow([_cell(r.get(c)) for c in COLUMNS])
    return buf.getvalue()


def to_json(rows: list[dict], meta: dict) -> str:
    return json.dumps({"meta": meta, "rows": sorted(rows, key=order_key)}, indent=1,
                      sort_keys=True) + "\n"


def read_rows(folder: Path) -> tuple[list[dict], dict]:
    """The rows and metadata of an earlier bench in ``folder`` (results.json)."""
    path = folder / "results.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        rows, meta = data["rows"], data["meta"]
        for r in rows:
            row_key(r)
    except FileNotFoundError:
        return [], {}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{path}: not the results of a khc bench ({exc}); remove it or use "
                         "another -o") from exc
    return rows, meta


def table(rows: list[dict]) -> str:
    """The rows as a Markdown table."""

    def f(v, fmt):
        return "–" if v is None else format(v, fmt)

    out = ["| set | section, room, building (cells) | σ | belief | planner | success | "
           "expected success | path rel. cost | rel. error | init (s) | "
           "planning per request (s) | steps |",
           "|---|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in sorted(rows, key=order_key):
        prc = "–" if r["path_relative_cost_mean"] is None else \
            f"{r['path_relative_cost_mean']:.2f} ± {r['path_relative_cost_std']:.2f}"
        rel = "–" if r["relative_error_mean"] is None else \
            f"{r['relative_error_mean']:.3f} ± {r['relative_error_std']:.3f}"
        plan = f"{r['planning_time_s_mean']:.4f} ± {r['planning_time_s_std']:.4f}"
        out.append(f"| {r['set']} | {r['section']},{r['room']},{r['building']} ({r['cells']}) | "
                   f"{r['sigma']:g} | {r['belief']} | {r['planner'].upper()} | "
                   f"{r['success_ratio']:.3f} | {f(r.get('expected_success_mean'), '.3f')} | "
                   f"{prc} | {rel} | {f(r['init_time_s'], '.2f')} | "
                   f"{plan} | {r['steps_mean']:.1f} |")
    return "\n".join(out) + "\n"


def summary(rows: list[dict]) -> dict:
    """The issue's targets, computed: HP's lowest success, and per configuration the ratio of
    FP's and TLP's per-request planning time to HP's."""
    by: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        by.setdefault(row_key(r)[:6], {})[r["planner"]] = r
    hp = [r for r in rows if r["planner"] == "hp"]
    ratios = {}
    for k, d in by.items():
        if "hp" in d:
            for p in ("fp", "tlp"):
                if p in d and d["hp"]["planning_time_s_mean"]:
                    ratios[(k, p)] = d[p]["planning_time_s_mean"] / d["hp"]["planning_time_s_mean"]
    return {"hp_min_success": min((r["success_ratio"] for r in hp), default=None),
            "min_speedup_fp": min((v for (k, p), v in ratios.items() if p == "fp"),
                                  default=None),
            "min_speedup_tlp": min((v for (k, p), v in ratios.items() if p == "tlp"),
                                   default=None),
            "ratios": ratios}
