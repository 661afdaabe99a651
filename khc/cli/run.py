"""``khc run world.hpomdp --goal C12``: plan for a task request and act on it."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def register(sub) -> None:
    from khc.run import CONFIDENCE, REPLY_TIMEOUT

    p = sub.add_parser("run", help="plan and act on a task request with a compiled hierarchy",
                       description="Build the hierarchical policy for a goal (paper Algorithm 2) "
                       "and execute it (Algorithms 3-6) in a simulator or against an external "
                       "environment (docs/run.md).")
    p.add_argument("file", metavar="FILE", help="the .hpomdp artefact")
    p.add_argument("--goal", required=True, help="goal state: a name (C12) or var=value,...")
    start = p.add_mutually_exclusive_group()
    start.add_argument("--start", help="start state (known to the robot); default: sampled")
    p.add_argument("--belief", default=None,
                   help="initial belief: 'known' (a point mass on the true start, the "
                   "default), 'uniform', or a JSON file {state: probability}")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=None,
                   help="concrete step bound (default: 2 x states + 20)")
    p.add_argument("--planner", choices=("hp", "fp", "tlp"), default="hp",
                   help="hp: the hierarchy (default); fp: one flat POMDP; tlp: building-to-"
                   "building policies, then a flat POMDP over the goal's building")
    p.add_argument("--confidence", type=float, default=CONFIDENCE, metavar="P",
                   help="belief at the goal a run must reach before it may end (default "
                   f"{CONFIDENCE}; 0: end whenever the bottom policy terminates)")
    add_abstract_action_args(p)
    p.add_argument("--env", default="sim", help="'sim' (default), 'stdio' (JSON lines on "
                   "stdin/stdout), or a command to start an environment process")
    p.add_argument("--env-timeout", type=float, default=None, metavar="S",
                   help="seconds to wait for each reply of an external environment (default "
                   f"{REPLY_TIMEOUT:g}); past it the run ends with an error naming the step")
    p.add_argument("--trace", metavar="FILE", help="write every step as JSON lines")
    p.add_argument("--format", choices=("text", "json"), default="text")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import khc
    from khc.errors import UsageError
    from khc.run import REPLY_TIMEOUT
    from khc.run.env import EnvironmentFailure, JsonLinesEnvironment
    from khc.run.episodes import ShortestPaths, outcome_record, sample_start, summarise
    from khc.run.policy import RunLimits, goal_index
    from khc.run.reachable import request_reach
    from khc.run.runner import run_episode

    if args.episodes < 1:
        raise UsageError("--episodes must be at least 1")
    timeout = REPLY_TIMEOUT if args.env_timeout is None else args.env_timeout
    if args.env_timeout is not None and args.env == "sim":
        raise UsageError("--env-timeout is for an external environment (--env stdio or "
                         "--env COMMAND)")
    if not timeout > 0:
        raise UsageError("--env-timeout must be positive")
    h = khc.load(args.file)
    model = h.bottom.model
    goal = goal_index(h, args.goal)
    start = goal_index(h, args.start) if args.start else None
    belief = args.belief or "known"
    if belief not in ("known", "uniform"):
        belief = _belief_file(belief, model)
    elif belief == "known" and start is None and args.env != "sim":
        raise UsageError("an external environment's start is unknown to khc: give --start, or "
                         "--belief uniform")
    # before any planning: a start that cannot reach the goal is refused (exit 1), a belief
    # only partly able to reach it is warned about once (khc.run.reachable, docs/run.md)
    vector = belief if not isinstance(belief, str) else \
        np.full(model.n_states, 1.0 / model.n_states) if belief == "uniform" else None
    reach = request_reach(model, goal, start=start, belief=vector)
    if reach.warning:
        print(f"khc: warning: {reach.warning}", file=sys.stderr)
    limits = RunLimits(max_steps=args.max_steps or 0, confidence=args.confidence,
                       interrupt=args.interrupt,
                       abstract_arrival=abstract_arrival_arg(args.abstract_arrival),
                       request_arrival=not args.no_request_arrival)
    rng = np.random.default_rng(args.seed)
    paths = ShortestPaths(model)
    cache: dict = {}
    from khc.cli._loops import for_run
    from khc.run.planners import planner as make_planner

    try:
        # line-buffered: every step is in the file once taken, whatever ends the run after it
        trace = open(args.trace, "w", encoding="utf-8", buffering=1) \
            if args.trace else None  # noqa: SIM115
    except OSError as exc:
        raise UsageError(f"cannot write the trace {args.trace}: {exc.strerror or exc}") from exc
    out = sys.stderr if args.env == "stdio" else sys.stdout
    verbose = args.episodes == 1 and args.format == "text"
    # the first episode's start, and its line, before the planner's initialisation and the
    # loading of the solver's loops (~1 s): the run says what it does at once (docs/run.md)
    first = start if start is not None else sample_start(rng, reach.able, goal, paths)
    if verbose:
        _announce(model, goal, first, belief, out)
    for_run(h.options)                      # never waits for the compiled loops' first build
    # HP prepares each request's skeletons before it rather than every group's now: a large
    # world's run touches a handful of its thousands (init_time_s sums what it built)
    chosen = make_planner(args.planner, h, cache, on_demand=args.planner == "hp")
    episodes = []
    try:
        for k in range(args.episodes):
            s0 = first if k == 0 else \
                start if start is not None else sample_start(rng, reach.able, goal, paths)
            env = None
            if args.env == "stdio":
                env = JsonLinesEnvironment.stdio(model, timeout)
            elif args.env != "sim":
                env = JsonLinesEnvironment.spawn(args.env, model, timeout)
            step_fn = _stepper(h, out, trace, k, verbose)
            try:
                ep, policy = run_episode(h, goal, s0, belief=belief, env=env, rng=rng,
                                         limits=limits, cache=cache, paths=paths,
                                         on_step=step_fn, planner=chosen)
            except EnvironmentFailure as exc:
                # the episode's steps so far are in the trace already; its last line says why
                # it stopped (docs/run.md, "External environments that misbehave")
                if trace:
                    trace.write(json.dumps({"episode": k, "outcome": "error", "step": exc.step,
                                            "action": exc.action, "error": exc.reason}) + "\n")
                raise exc.in_episode(k) if args.episodes > 1 else exc from None
            episodes.append(ep)
            if trace:
                trace.write(json.dumps(outcome_record(k, ep, model)) + "\n")
            if verbose:
                verdict = "reached the goal" if ep.success else \
                    f"failed ({ep.failure}: {ep.detail})"
                print(f"{verdict}: {ep.steps} steps, final state {model.states[ep.final]}, "
                      f"shortest path {ep.sp_initial:g}, planning {ep.planning_time_s * 1e3:.1f}"
                      " ms", file=out)
    finally:
        if trace:
            trace.close()
    summary = summarise(episodes)
    summary["planner"] = args.planner
    summary["init_time_s"] = chosen.init_time_s if args.planner != "fp" else None
    if args.format == "json":
        print(json.dumps(summary, sort_keys=True), file=out)
    elif not verbose:
        _print_summary(summary, out)
    return 0 if all(e.success for e in episodes) or args.episodes > 1 else 1


def _announce(model, goal: int, s0: int, belief, out) -> None:
    print(f"goal {model.states[goal]}, start {model.states[s0]}, belief "
          f"{belief if isinstance(belief, str) else 'from file'}", file=out, flush=True)


def _stepper(h, out, trace, episode: int, verbose: bool):
    from khc.run.episodes import step_record

    depth = h.sst.depth
    shown = [0]

    def on_step(policy, stack, action, obs, state) -> None:
        if trace:
            trace.write(json.dumps(step_record(episode, policy, stack, action, obs, state))
                        + "\n")
        if verbose:
            likely = " ".join(_argmax_name(policy, d) for d in range(1, depth + 1))
            print(f"{policy.steps:>4}  {' > '.join(stack):<46} {action:<8} obs {obs:<7} "
                  f"true {state or '?':<7} most likely {likely}", file=out)
            for ev in policy.trace[shown[0]:]:
                if ev.kind in ("terminate", "help"):
                    if ev.kind == "terminate" and ev.policy == policy.final.name:
                        what = "the goal is believed reached"
                    elif ev.kind == "terminate" and ev.level == depth:
                        what = "control passes to the next policy"
                    elif ev.kind == "terminate":
                        what = f"control passes down to level {ev.level + 1}"
                    else:
                        what = f"control passes up to level {ev.level - 1}"
                    print(f"      {ev.policy}: {ev.kind} ({what})", file=out)
            shown[0] = len(policy.trace)

    return on_step


def add_abstract_action_args(p) -> None:
    """``--interrupt``, ``--abstract-arrival`` and ``--no-request-arrival``: how HP's
    abstract actions and request policies end (``khc run`` and ``khc bench``;
    :class:`khc.run.policy.RunLimits`)."""
    from khc.run import ABSTRACT_ARRIVAL

    p.add_argument("--interrupt", action="store_true",
                   help="HP: every level decides again at each step, so an abstract action "
                   "ends as soon as the policy that chose it would choose another (default: it "
                   "runs until its own policy terminates, Algorithm 4)")
    p.add_argument("--abstract-arrival", default=str(ABSTRACT_ARRIVAL), metavar="P",
                   help="HP: an abstract action ends once its target holds more than this of its "
                   f"level's belief (default {ABSTRACT_ARRIVAL}; 'off': only when its own "
                   "policy terminates)")
    p.add_argument("--no-request-arrival", action="store_true",
                   help="HP: a request's policy above the bottom level passes control down "
                   "only when it chooses to (by default also once the goal's node holds more "
                   "than the abstract arrival's share of its level's belief)")


def abstract_arrival_arg(text: str) -> float | None:
    """``--abstract-arrival`` (of ``khc run`` and ``khc bench``): a probability in (0, 1], or
    ``off``."""
    from khc.errors import UsageError

    if text.strip().lower() == "off":
        return None
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"--abstract-arrival is a probability or 'off', not {text!r}") from None
    if not 0.0 < value <= 1.0:
        raise UsageError(f"--abstract-arrival is a probability above 0 (or 'off'), not {text}")
    return value


def _argmax_name(policy, level: int) -> str:
    b = policy.level_belief(level)
    return policy.h.sst.levels[level].names[int(np.argmax(b))]


def _belief_file(path: str, model) -> np.ndarray:
    from khc.errors import InputError

    from pathlib import Path

    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the belief: {exc}", path=path) from exc
    if not isinstance(doc, dict):
        raise InputError("a belief file is a JSON object {state: probability}", path=path)
    b = np.zeros(model.n_states)
    # one look-up per entry: a search of the names per entry is quadratic in a large world's
    # belief file (the first of equal names, as tuple.index gives)
    index = {s: i for i, s in reversed(list(enumerate(model.states)))}
    for name, p in doc.items():
        if name not in index:
            raise InputError(f"unknown state {name!r} in the belief", path=path)
        if not isinstance(p, (int, float)) or p < 0:
            raise InputError(f"probability of {name!r} is not a non-negative number", path=path)
        b[index[name]] = p
    if b.sum() <= 0:
        raise InputError("the belief has no mass", path=path)
    return b / b.sum()


def _print_summary(s: dict, out) -> None:
    def f(x, fmt="{:.3f}"):
        return "-" if x is None else fmt.format(x)

    print(f"planner             {s['planner']}" + (
        f" (initialisation {s['init_time_s']:.2f} s)" if s["init_time_s"] else ""), file=out)
    print(f"episodes            {s['episodes']}", file=out)
    print(f"success ratio       {f(s['success_ratio'])}", file=out)
    if s.get("expected_success_mean") is not None:
        print(f"expected success    {f(s['expected_success_mean'])} (the belief at the goal "
              "where arrival was declared)", file=out)
    print(f"path relative cost  {f(s['path_relative_cost_mean'])} "
          f"(std {f(s['path_relative_cost_std'])})", file=out)
    print(f"relative error      {f(s['relative_error_mean'])} "
          f"(std {f(s['relative_error_std'])})", file=out)
    print(f"planning time       {f(s['planning_time_s_mean'] and s['planning_time_s_mean'] * 1e3, '{:.1f}')}"
          f" ms mean, {f(s['planning_time_s_median'] and s['planning_time_s_median'] * 1e3, '{:.1f}')} ms median", file=out)
    print(f"steps               {f(s['steps_mean'], '{:.1f}')} mean", file=out)
    if s["failures"]:
        print(f"failures            {s['failures']}", file=out)
