"""``khc inspect world.hpomdp``: what a compiled hierarchy holds."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("inspect", help="summarise a compiled .hpomdp artefact",
                       description="Print an artefact's levels, abstract actions, solver "
                       "statistics and where the compile time went. It reads the manifest (and "
                       "with --format json the levels' summaries), whatever the world's size; "
                       "--verify checks every byte and every abstract action.")
    p.add_argument("file", metavar="FILE", help="the .hpomdp artefact")
    p.add_argument("--format", choices=("text", "json"), default="text")
    p.add_argument("--verify", action="store_true",
                   help="check every member and every abstract action's chunk against its "
                   "sha256 (reads the whole file), and rebuild every abstract action's local "
                   "POMDP against its digest")
    p.set_defaults(run=run)


def summary(path: str, *, actions: bool = True, verify: bool = False) -> dict:
    """What ``khc inspect`` shows: from the manifest, and with ``actions`` every abstract
    action's summary and each level's first names (the levels' summaries); ``verify`` checks
    the whole artefact first (:meth:`khc.hierarchy.artefact.Artefact.verify`)."""
    from khc.errors import InputError
    from khc.hierarchy import artefact

    art = artefact.read(path)
    if verify:
        art.verify()
        from khc.hierarchy.load import from_artefact

        # every abstract action's local POMDP, rebuilt by this khc, is the one solved
        from_artefact(art).actions.check_all()
    m = art.manifest
    bottom = m.get("bottom")
    try:
        levels, aas, statuses = [], [], {}
        depth = len(m["levels"]) - 1
        for entry in m["levels"][1:]:
            d, count = entry["depth"], entry["abstract_actions"]
            if d == depth:
                n_actions, observations = bottom["actions"], bottom["observations"]
            else:
                n_actions, observations = count, entry["states"]
            for k, v in entry.get("solver_status", {}).items():
                statuses[k] = statuses.get(k, 0) + v
            level = {"depth": d, "states": entry["states"], "actions": n_actions,
                     "observations": observations, "abstract_actions": count}
            if actions:
                level["names"] = art.json(f"levels/{d}.json")["names"][:8]
            levels.append(level)
        if actions:
            # in the order the compile built them, as khc.load gives them: bottom up
            for entry in reversed(m["levels"][1:]):
                if entry["abstract_actions"]:
                    doc = art.json(f"levels/{entry['depth']}.actions.json")
                    aas += [{"level": entry["depth"], **{k: a[k] for k in (
                        "name", "lower", "upper", "status", "mean_steps", "alphas")}}
                        for a in doc["abstract_actions"]]
        n_aas = sum(entry["abstract_actions"] for entry in m["levels"])
    except (KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"damaged artefact (inconsistent manifest: {exc})", path=path) \
            from exc
    out = {"path": path, "format_version": m["format_version"], "khc_version": m["khc_version"],
           "sources": m["sources"], "options": m["options"],
           "hierarchy_variable": m["hierarchy_variable"], "levels": levels,
           "n_abstract_actions": n_aas, "solver_status": statuses, "compile": None,
           "verified": verify}
    if actions:
        out["abstract_actions"] = aas
    report = Path(artefact.report_path(path))
    if report.is_file():  # the last compile's report, when it is still beside the artefact
        try:
            out["compile"] = json.loads(report.read_text(encoding="utf-8"))
        except ValueError:
            out["compile"] = None
    return out


def run(args: argparse.Namespace) -> int:
    s = summary(args.file, actions=args.format == "json", verify=args.verify)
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
    w(f"\n  {s['n_abstract_actions']} abstract actions; solver status "
      f"{s['solver_status']}\n")
    if s["verified"]:
        w("  every member and abstract action verified (sha256)\n")
    c = s.get("compile")
    if c:
        shared = f", {c['shared']} the same problem as one of those" if c.get("shared") else ""
        w(f"  last compile: {c['solved']} solved{shared}, {c['cached']} from the cache; "
          + ", ".join(f"{k} {v:.2f} s" for k, v in c["stages"].items()) + "\n")
        w("  per level: " + ", ".join(f"level {k} {v['time_s']:.2f} s ({v['solved']} solved)"
                                      for k, v in sorted(c["levels"].items())) + "\n")
    return 0
