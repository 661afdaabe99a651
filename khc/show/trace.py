"""A ``khc run --trace`` file read back (docs/run.md; docs/show.md, "Runs"), and the bottom
beliefs of its steps replayed.

The trace is JSON lines: one line per step (:func:`khc.run.episodes.step_record`: the action,
the observation, the true state, the policies in control, the most likely node per level),
and after each episode's steps one ``outcome`` line (:func:`khc.run.episodes.outcome_record`,
or an ``error`` line where an external environment misbehaved). :func:`read_trace` turns it
into frozen records and refuses a bad line with its number (:class:`TraceError`, one located
line, exit code 2), so a hand-edited or truncated trace says where it broke.

The trace does not carry the belief (a line per step of 10,000 probabilities would be most of
a large world's trace). :func:`replay_beliefs` recomputes it, with no change to the trace's
format: starting from the run's start belief, it feeds the steps' actions and observations
through the filter every planner runs (:class:`khc.run.policy.BeliefFilter`, the same
arithmetic), so on the world the run used it gives the beliefs the run had; the trace's
``most_likely`` names are checked against them (:func:`check_replay`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from khc.errors import InputError

if TYPE_CHECKING:
    import numpy as np

#: the ``outcome`` values a trace's last line of an episode may have (docs/run.md)
OUTCOMES = ("success", "failure", "error")


class TraceError(InputError):
    """A trace line that is not what ``khc run --trace`` writes (``path:LINE: why``)."""


@dataclass(frozen=True, slots=True)
class Step:
    """One concrete step of a run, as its trace line says. ``step`` counts from 1 in each
    episode; ``control`` is the stack of policies that chose the action, outermost first;
    ``most_likely[d - 1]`` is the most likely node of level ``d`` after the step (the last
    one a bottom state); ``state`` is the true state after the step (``None`` where the
    environment did not say); ``line`` the trace's line number."""

    episode: int
    step: int
    action: str
    observation: str
    state: str | None
    control: tuple[str, ...]
    most_likely: tuple[str, ...]
    line: int

    @property
    def cell(self) -> str:
        """The most likely bottom state after the step."""
        return self.most_likely[-1]


@dataclass(frozen=True, slots=True)
class Outcome:
    """An episode's last line: ``outcome`` is ``success``, ``failure`` or ``error``; ``start``,
    ``goal`` and ``final`` are absent (``None``) on an ``error`` line."""

    episode: int
    outcome: str
    steps: int
    failure: str | None
    detail: str | None
    start: str | None
    goal: str | None
    final: str | None
    line: int


@dataclass(frozen=True, slots=True)
class Episode:
    """One episode's steps in order, and its outcome (``None`` where the trace ends before
    it, a run that was killed)."""

    index: int
    steps: tuple[Step, ...]
    outcome: Outcome | None

    @property
    def start(self) -> str | None:
        return self.outcome.start if self.outcome is not None else None

    @property
    def goal(self) -> str | None:
        return self.outcome.goal if self.outcome is not None else None

    def control_changes(self) -> tuple[int, ...]:
        """Indices into :attr:`steps` where the policies in control differ from the step
        before: where control passed between policies (and levels)."""
        return tuple(i for i in range(1, len(self.steps))
                     if self.steps[i].control != self.steps[i - 1].control)


@dataclass(frozen=True, slots=True)
class Trace:
    path: str
    episodes: tuple[Episode, ...]

    def episode(self, index: int = 0) -> Episode:
        for ep in self.episodes:
            if ep.index == index:
                return ep
        have = ", ".join(str(e.index) for e in self.episodes) or "none"
        raise TraceError(f"no episode {index} in the trace (it has: {have})", path=self.path)


def read_trace(path: str | Path) -> Trace:
    """Read a trace file; :class:`TraceError` at the first bad line, :class:`InputError` when
    the file cannot be read."""
    path = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("no such trace file", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the trace: {getattr(exc, 'strerror', None) or exc}",
                         path=path) from None
    return parse_trace(text.splitlines(), path)


def parse_trace(lines: Iterable[str], path: str = "<trace>") -> Trace:
    """The trace of these lines (``path`` names them in errors); blank lines are skipped."""
    steps: dict[int, list[Step]] = {}
    outcomes: dict[int, Outcome] = {}
    order: list[int] = []
    for n, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw)
        except ValueError as exc:
            raise TraceError(f"not JSON ({exc.msg}, column {exc.colno})", path=path,
                             line=n) from None
        if not isinstance(obj, dict):
            raise TraceError(f"a trace line is a JSON object, not {_kind(obj)}", path=path,
                             line=n)
        episode = _field(obj, "episode", int, path, n)
        if episode < 0:
            raise TraceError(f"'episode' is {episode}, not a non-negative number", path=path,
                             line=n)
        if episode in outcomes:
            raise TraceError(f"episode {episode} goes on after its outcome line "
                             f"(line {outcomes[episode].line})", path=path, line=n)
        if episode not in steps:
            steps[episode] = []
            order.append(episode)
        if "outcome" in obj:
            outcomes[episode] = _outcome(obj, episode, path, n)
        else:
            got = _step(obj, episode, path, n)
            before = steps[episode]
            expected = before[-1].step + 1 if before else 1
            if got.step != expected:
                raise TraceError(f"episode {episode}: step {got.step} where step {expected} "
                                 "was due", path=path, line=n)
            before.append(got)
    if not order:
        raise TraceError("the trace has no lines", path=path)
    return Trace(path, tuple(Episode(e, tuple(steps[e]), outcomes.get(e)) for e in order))


def _kind(v) -> str:
    return {list: "an array", str: "a string", bool: "a boolean", type(None): "null",
            dict: "an object"}.get(type(v), "a number")


def _field(obj: dict, key: str, kind, path: str, line: int, *, optional: bool = False):
    if key not in obj:
        if optional:
            return None
        raise TraceError(f"no '{key}' in the line", path=path, line=line)
    v = obj[key]
    if v is None and optional:
        return None
    ok = isinstance(v, kind) and not (kind is int and isinstance(v, bool))
    if not ok:
        want = {int: "a whole number", str: "a string", list: "an array", dict: "an object"}
        raise TraceError(f"'{key}' is {_kind(v)}, not {want[kind]}", path=path, line=line)
    return v


def _step(obj: dict, episode: int, path: str, n: int) -> Step:
    step = _field(obj, "step", int, path, n)
    action = _field(obj, "action", str, path, n)
    observation = _field(obj, "observation", str, path, n)
    state = _field(obj, "state", str, path, n, optional=True)
    control = _field(obj, "control", list, path, n)
    if not all(isinstance(c, str) for c in control):
        raise TraceError("'control' is an array of policy names (strings)", path=path, line=n)
    likely = _field(obj, "most_likely", dict, path, n)
    try:
        levels = sorted((int(k), v) for k, v in likely.items())
    except ValueError:
        raise TraceError("'most_likely' maps level numbers (\"1\", \"2\", ...) to names",
                         path=path, line=n) from None
    if not levels or [k for k, _ in levels] != list(range(1, len(levels) + 1)) or \
            not all(isinstance(v, str) for _, v in levels):
        raise TraceError("'most_likely' maps every level 1, 2, ... to a node's name",
                         path=path, line=n)
    return Step(episode, step, action, observation, state, tuple(control),
                tuple(v for _, v in levels), n)


def _outcome(obj: dict, episode: int, path: str, n: int) -> Outcome:
    outcome = _field(obj, "outcome", str, path, n)
    if outcome not in OUTCOMES:
        raise TraceError(f"'outcome' is {outcome!r}, not one of {', '.join(OUTCOMES)}",
                         path=path, line=n)
    steps = _field(obj, "step" if outcome == "error" else "steps", int, path, n)
    text = {k: _field(obj, k, str, path, n, optional=True)
            for k in ("failure", "detail", "start", "goal", "final")}
    if outcome != "error":
        for k in ("start", "goal", "final"):
            if text[k] is None:
                raise TraceError(f"no '{k}' in the outcome line", path=path, line=n)
    if outcome == "error":
        text["detail"] = _field(obj, "error", str, path, n, optional=True)
    return Outcome(episode, outcome, steps, text["failure"], text["detail"], text["start"],
                   text["goal"], text["final"], n)


# ------------------------------------------------------------------------------ beliefs
def check_names(episode: Episode, states: Sequence[str], actions: Sequence[str],
                observations: Sequence[str], path: str = "<trace>") -> None:
    """:class:`TraceError` at the first line naming an action, observation or state the world
    does not have (a trace of another world)."""
    known = {"action": set(actions), "observation": set(observations), "state": set(states)}
    for s in episode.steps:
        for what, value in (("action", s.action), ("observation", s.observation),
                            ("state", s.state)):
            if value is not None and value not in known[what]:
                raise TraceError(f"{what} {value!r} is not one of the world's (a trace of "
                                 "another world?)", path=path, line=s.line)
    if episode.outcome is not None:
        for what in ("start", "goal", "final"):
            value = getattr(episode.outcome, what)
            if value is not None and value not in known["state"]:
                raise TraceError(f"{what} {value!r} is not a state of the world", path=path,
                                 line=episode.outcome.line)


def replay_beliefs(model, episode: Episode, *, belief="known",
                   path: str = "<trace>") -> np.ndarray:
    """``(len(steps) + 1, S)``: the bottom belief before the first step (row 0) and after
    each step, replayed through the run's filter from ``belief``: ``known`` (a point mass on
    the episode's start, as ``khc run`` by default), ``uniform``, or a vector over the states.
    ``known`` needs the start, which the outcome line gives: a trace cut before it is refused
    (:class:`TraceError`) unless another belief is given."""
    import numpy as np

    from khc.run.policy import BeliefFilter
    from khc.run.runner import start_belief

    check_names(episode, model.states, model.actions, model.observations, path)
    n = model.n_states
    if isinstance(belief, str):
        if belief not in ("known", "uniform"):
            raise InputError(f"unknown start belief {belief!r} (known, uniform)", path=path)
        if belief == "known" and episode.start is None:
            raise TraceError(f"episode {episode.index} has no outcome line, so its start "
                             "is unknown: replay it from --belief uniform", path=path)
        start = model.states.index(episode.start) if episode.start is not None else 0
        b = start_belief(n, start, belief)         # as the run made it (khc run, khc bench)
    else:
        b = np.asarray(belief, dtype=np.float64)
        if b.shape != (n,) or not np.isfinite(b).all() or (b < 0).any() or b.sum() <= 0:
            raise InputError(f"a start belief is {n} non-negative numbers with a positive sum",
                             path=path)
        b = b / b.sum()
    action_of = {a: i for i, a in enumerate(model.actions)}
    obs_of = {o: i for i, o in reversed(list(enumerate(model.observations)))}
    filt = BeliefFilter(model)
    out = np.empty((len(episode.steps) + 1, n))
    out[0] = b
    for k, s in enumerate(episode.steps, start=1):
        b = filt.step(b, action_of[s.action], obs_of[s.observation])
        out[k] = b
    return out


def check_replay(sst, episode: Episode, beliefs: np.ndarray, path: str = "<trace>") -> None:
    """:class:`TraceError` at the first step whose replayed belief's most likely node at some
    level is not the one the trace recorded: the trace is not of this world (or another
    start belief was used)."""
    import numpy as np

    depth = sst.depth
    maps = {d: sst.ancestor_map(d) for d in range(1, depth)}
    for k, s in enumerate(episode.steps, start=1):
        if len(s.most_likely) != depth:
            raise TraceError(f"the line names {len(s.most_likely)} levels, the world has "
                             f"{depth}", path=path, line=s.line)
        b = beliefs[k]
        for d in range(1, depth + 1):
            lv = sst.levels[d]
            w = b if d == depth else np.bincount(maps[d], weights=b, minlength=lv.size)
            got = lv.names[int(np.argmax(w))]
            if got != s.most_likely[d - 1]:
                raise TraceError(f"the replayed belief's most likely node at level {d} is "
                                 f"{got}, the trace says {s.most_likely[d - 1]}: a trace of "
                                 "another world, or of a run with another start belief "
                                 "(--belief)", path=path, line=s.line)
