"""``khc inspect world.hpomdp``: what a compiled hierarchy holds."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("inspect", help="summarise a compiled .hpomdp artefact",
                       description="Verify an artefact and print its levels, abstract actions, "
                       "solver statistics and where the compile time went.")
    p.add_argument("file", metavar="FILE", help="the .hpomdp artefact")
    p.add_argument("--format", choices=("text", "json"), default="text")
    p.set_defaults(run=run)


def summary(path: str) -> dict:
    from khc.hierarchy import artefact

    art = artefact.read(path)
    m = art.manifest
    aas = m["abstract_actions"]
    bottom = art.pomdp("bottom.pomdp")
    levels = []
    depth = len(m["levels"]) - 1
    for entry in m["levels"][1:]:
        d = entry["depth"]
        built_here = [a for a in aas if a["level"] == d]
        if d == depth:
            actions, observations = bottom.n_actions, bottom.n_observations
        else:
            actions, observations = len(built_here), entry["states"]
        doc = art.json(f"levels/{d}.json")
        levels.append({"depth": d, "states": entry["states"], "actions": actions,
                       "observations": observations, "abstract_actions": len(built_here),
                       "names": doc["names"][:8]})
    statuses: dict[str, int] = {}
    for a in aas:
        statuses[a["status"]] = statuses.get(a["status"], 0) + 1
    out = {"path": path, "format_version": m["format_version"], "khc_version": m["khc_version"],
           "sources": m["sources"], "options": m["options"],
           "hierarchy_variable": m["hierarchy_variable"], "levels": levels,
           "abstract_actions": [{k: a[k] for k in ("name", "level", "lower", "upper", "status",
                                                  "mean_steps", "alphas")} for a in aas],
           "solver_status": statuses, "compile": None}
    from khc.hierarchy.compile import report_path

    report = Path(report_path(path))
    if report.is_file():  # the last compile's report, when it is still beside the artefact
        try:
            out["compile"] = json.loads(report.read_text(encoding="utf-8"))
        except ValueError:
            out["compile"] = None
    return out


def run(args: argparse.Namespace) -> int:
    s = summary(args.file)
    if args.format == "json":
        print(json.dumps(s, indent=1, sort_keys=True))
        return 0
    w = sys.stdout.write
    w(f"{s['path']}: khc {s['khc_version']}, format {s['format_version']}\n")
    for src in s["sources"]:
        w(f"  source {src['path']}  sha256 {src['sha256'][:16]}\n")
    o = s["options"]
    w(f"  solver {o['solver']} (time limit {o['time_limit']} s, precision {o['precision']}), "
      f"R+ {o['r_plus']:g}, R- {o['r_minus']:g}, discount {o['discount']}, "
      f"M {o['simulations']}, seed {o['seed']}\n")
    w(f"  hierarchy over '{s['hierarchy_variable']}': {len(s['levels'])} levels below the "
      "root\n\n")
    w("  depth  states  actions  observations  abstract actions\n")
    for lv in s["levels"]:
        w(f"  {lv['depth']:>5}  {lv['states']:>6}  {lv['actions']:>7}  {lv['observations']:>12}"
          f"  {lv['abstract_actions']:>16}\n")
    w(f"\n  {len(s['abstract_actions'])} abstract actions; solver status "
      f"{s['solver_status']}\n")
    c = s.get("compile")
    if c:
        shared = f", {c['shared']} the same problem as one of those" if c.get("shared") else ""
        w(f"  last compile: {c['solved']} solved{shared}, {c['cached']} from the cache; "
          + ", ".join(f"{k} {v:.2f} s" for k, v in c["stages"].items()) + "\n")
        w("  per level: " + ", ".join(f"level {k} {v['time_s']:.2f} s ({v['solved']} solved)"
                                      for k, v in sorted(c["levels"].items())) + "\n")
    return 0
