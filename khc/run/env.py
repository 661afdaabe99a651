"""Environments a hierarchical policy acts in.

* :class:`Simulator`: samples the true next state and the observation from the bottom POMDP
  (seeded; the default).
* :class:`JsonLinesEnvironment`: an external process or robot, spoken to in JSON lines. khc
  writes ``{"action": "up"}``; the environment answers ``{"observation": "C3"}``, and may add
  ``"state": "C3"`` (its true state, for the metrics). At the end khc writes ``{"done": true}``.
  docs/run.md has the protocol.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import shlex
import subprocess
import sys
import threading
from typing import IO, Protocol

import numpy as np
import scipy.sparse as sp

from khc.errors import InputError, UsageError
from khc.pomdp.model import POMDP
from khc.run import REPLY_TIMEOUT
from khc.solvers.belief import sample_index



class Environment(Protocol):
    def step(self, action: str) -> str: ...

    @property
    def state(self) -> str | None: ...

    def close(self) -> None: ...


class Simulator:
    """The true state evolves by the bottom POMDP; observations are sampled from it too."""

    def __init__(self, model: POMDP, start: int, rng: np.random.Generator) -> None:
        self.model = model
        self.s = int(start)
        self.rng = rng

    @property
    def state(self) -> str:
        return self.model.states[self.s]

    def step(self, action: str) -> str:
        a = self.model.actions.index(action)
        self.s = sample_row(self.rng, self.model.T[a], self.s)
        o = sample_row(self.rng, self.model.Z[a], self.s)
        return self.model.observations[o]

    def close(self) -> None:
        return None


def _row(m, i: int) -> np.ndarray:
    r = m[[i]]
    return (r.toarray() if hasattr(r, "toarray") else np.asarray(r)).ravel()


def sample_row(rng: np.random.Generator, m, i: int) -> int:
    """:func:`khc.solvers.belief.sample_index` of row ``i`` of ``m``, the same index for the
    same generator state, read from a canonical csr row's stored entries alone: the running
    sum over the dense row is constant across its zeros, so its first value above the draw is
    at a stored entry, and its total is the stored entries'. A dense row of a 50,000-cell world
    (its fancy indexing and cumulative sum) cost ~1.2 ms per step."""
    if not (sp.issparse(m) and m.format == "csr" and m.has_canonical_format):
        return sample_index(rng, _row(m, i))
    lo, hi = m.indptr[i], m.indptr[i + 1]
    if hi == lo:                                 # an empty row: as sample_index of zeros
        return sample_index(rng, np.zeros(m.shape[1]))
    c = np.cumsum(m.data[lo:hi])
    k = int(np.searchsorted(c, rng.random() * c[-1], side="right"))
    # past the last entry (the draw rounded up to the total): sample_index's last index
    return int(m.indices[lo + k]) if k < hi - lo else m.shape[1] - 1


class EnvironmentFailure(InputError):
    """An external environment that misbehaved at one step of an episode: it died, sent
    nothing within the timeout, or replied with something that is not an observation of the
    world. One line naming the step (exit code 2, as for any unreadable input); the CLI adds
    the episode when there are several, and writes it into the trace (docs/run.md)."""

    def __init__(self, reason: str, *, step: int, action: str,
                 episode: int | None = None) -> None:
        self.reason, self.step, self.action, self.episode = reason, step, action, episode
        where = f"step {step} (action {action!r})"
        if episode is not None:
            where = f"episode {episode}, {where}"
        super().__init__(f"{where}: {reason}")

    def in_episode(self, episode: int) -> EnvironmentFailure:
        return EnvironmentFailure(self.reason, step=self.step, action=self.action,
                                  episode=episode)


#: seconds an environment that misbehaved is given to exit once told (or terminated) before
#: it is killed; a well-behaved one gets :data:`CLOSE_TIMEOUT` after ``{"done": true}``
KILL_TIMEOUT = 1.0
CLOSE_TIMEOUT = 5.0
#: how much of a bad reply an error message quotes
QUOTE = 80
#: the longest reply line read (bytes or characters): a reply is an observation's name and
#: perhaps a state's; an environment that sends a line without end is refused at this length
#: rather than read into memory for ever
MAX_REPLY = 1 << 20
#: how much an environment's output is read at a time
_CHUNK = 1 << 16


class ReplyTooLong(ValueError):
    """A line from the environment longer than :data:`MAX_REPLY` (the reading stops there)."""

    def __init__(self, start) -> None:
        self.start = start
        super().__init__(f"a reply line longer than {MAX_REPLY:,} bytes")


class _Lines:
    """The lines of a stream, read by a daemon thread so that a silent environment is noticed
    (a timeout) rather than waited on. Each item is a line (bytes or str, as the stream
    gives), ``None`` at the end of the stream, or the exception that ended the reading (a
    text stream's decoding error: it used to kill the thread with a traceback, and khc then
    waited the whole timeout for a reply already refused; :class:`ReplyTooLong`).

    Both kinds of stream are read in chunks and split into lines here; one with a file
    descriptor is read from it with ``os.read``, so that the thread holds no lock of Python's
    file objects while it waits. A thread waiting in ``sys.stdin.buffer.readline`` made the
    interpreter abort at exit ("could not acquire lock for <stdin> at interpreter shutdown")
    whenever the robot that started khc kept its pipe open after the run."""

    def __init__(self, reader: IO) -> None:
        self.queue: queue.Queue = queue.Queue()
        try:
            fd = reader.fileno()
        except (AttributeError, OSError, ValueError):  # io.StringIO and the like
            fd = None
        read = (lambda: reader.read(_CHUNK)) if fd is None else (lambda: os.read(fd, _CHUNK))
        self.thread = threading.Thread(target=self._pump, args=(read,), daemon=True,
                                       name="khc-env-reader")
        self.thread.start()

    def _pump(self, read) -> None:
        """Read chunks with ``read`` (bytes from a file descriptor, or a stream's text) until
        the end, and queue the lines, at most :data:`MAX_REPLY` long each."""
        pending = None
        try:
            while chunk := read():
                newline = b"\n" if isinstance(chunk, bytes) else "\n"
                pending = chunk if pending is None else pending + chunk
                *lines, pending = pending.split(newline)
                for line in lines:
                    if len(line) >= MAX_REPLY:
                        self.queue.put(ReplyTooLong(line[:QUOTE]))
                        return
                    self.queue.put(line + newline)
                if len(pending) > MAX_REPLY:
                    self.queue.put(ReplyTooLong(pending[:QUOTE]))
                    return
        except (OSError, ValueError) as exc:     # UnicodeDecodeError is a ValueError
            self.queue.put(exc)
            return
        if pending:                                     # a last line without its newline
            self.queue.put(pending)
        self.queue.put(None)

    def get(self, timeout: float):
        return self.queue.get(timeout=timeout)


#: khc's own stdin as lines, read by one thread for the whole process: ``--env stdio`` with
#: several episodes makes one environment per episode, and a reader each would race for the
#: robot's replies
_STDIN: _Lines | None = None


def _stdin_lines() -> _Lines:
    global _STDIN
    if _STDIN is None:
        _STDIN = _Lines(getattr(sys.stdin, "buffer", sys.stdin))
    return _STDIN


class JsonLinesEnvironment:
    """An environment on the other end of a pair of pipes (a child process, or khc's own
    stdin/stdout when the robot started khc).

    Every way it can misbehave ends the episode with an :class:`EnvironmentFailure` naming the
    step: it exits or closes its output (with its exit code), sends nothing within
    ``timeout`` seconds, or replies with a line that is not UTF-8, not JSON, not an object
    with an ``"observation"``, or names no observation (or state) of the world. A child process
    is then stopped at once (terminated, killed if it lingers) rather than waited for."""

    def __init__(self, reader: IO, writer: IO[str], model: POMDP,
                 process: subprocess.Popen | None = None, timeout: float = REPLY_TIMEOUT,
                 lines: _Lines | None = None) -> None:
        self.reader, self.writer, self.model = reader, writer, model
        self.process, self.timeout = process, timeout
        # names checked in every reply: sets, not a search of a large world's names per step
        self._observations = frozenset(model.observations)
        self._states = frozenset(model.states)
        self._state: str | None = None
        self._lines = lines or _Lines(reader)
        #: the actions sent so far in this episode (the step an error names)
        self.steps = 0
        #: how the environment misbehaved, once it did: "silent" (no reply in time: stopped
        #: at once by :meth:`close`), "reply" (a bad one) or "gone" (it died)
        self.failed: str | None = None

    @classmethod
    def spawn(cls, command: str, model: POMDP, timeout: float = REPLY_TIMEOUT):
        import io

        try:
            # bytes from the process (a reply that is not UTF-8 is refused by step(), not by
            # the reader thread), text to it
            proc = subprocess.Popen(shlex.split(command), stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE)
        except (OSError, ValueError) as exc:
            raise UsageError(f"cannot start environment {command!r}: {exc}") from exc
        writer = io.TextIOWrapper(proc.stdin, encoding="utf-8", line_buffering=True)
        return cls(proc.stdout, writer, model, proc, timeout)

    @classmethod
    def stdio(cls, model: POMDP, timeout: float = REPLY_TIMEOUT):
        return cls(sys.stdin, sys.stdout, model, None, timeout, lines=_stdin_lines())

    @property
    def state(self) -> str | None:
        return self._state

    def _fail(self, reason: str, action: str, how: str = "reply") -> EnvironmentFailure:
        self.failed = how
        return EnvironmentFailure(reason, step=self.steps, action=action)

    def send(self, message: dict) -> None:
        try:
            self.writer.write(json.dumps(message) + "\n")
            self.writer.flush()
        except (BrokenPipeError, OSError, ValueError) as exc:
            raise InputError(f"the environment closed its input ({self._gone(exc)})") from exc

    def step(self, action: str) -> str:
        self.steps += 1
        try:
            self.send({"action": action})
        except InputError as exc:
            raise self._fail(exc.message, action, "gone") from None
        line = self._readline(action)
        try:
            reply = json.loads(line)
        except ValueError:
            raise self._fail(f"the environment's reply is not JSON: {_quote(line)}",
                             action) from None
        if not isinstance(reply, dict) or "observation" not in reply:
            raise self._fail(f"the environment's reply has no \"observation\": {_quote(line)}",
                             action)
        obs = reply["observation"]
        if not isinstance(obs, str) or obs not in self._observations:
            raise self._fail(f"the environment replied with unknown observation "
                             f"{_quote(obs)}{_names_hint(obs, self.model.observations)}",
                             action)
        state = reply.get("state")
        if state is not None and (not isinstance(state, str) or state not in self._states):
            raise self._fail(f"the environment replied with unknown state {_quote(state)}"
                             f"{_names_hint(state, self.model.states)}", action)
        self._state = state
        return obs

    def _readline(self, action: str) -> str:
        try:
            line = self._lines.get(timeout=self.timeout)
        except queue.Empty:
            raise self._fail(f"the environment sent no reply within {self.timeout:g} s "
                             "(--env-timeout)", action, "silent") from None
        if isinstance(line, ReplyTooLong):
            raise self._fail(f"the environment sent {line}: {_quote(line.start)}", action)
        if isinstance(line, Exception):
            raise self._fail(f"the environment's output cannot be read: {line}", action)
        if line is None:
            raise self._fail(f"the environment {self._gone()} before replying", action, "gone")
        if isinstance(line, bytes):
            try:
                return line.decode("utf-8")
            except UnicodeDecodeError:
                raise self._fail(f"the environment's reply is not UTF-8 text: "
                                 f"{_quote(line)}", action) from None
        return line

    def _gone(self, exc: BaseException | None = None) -> str:
        """How the environment went away, from its exit code where it has one (its output's
        end comes before its exit: give it a moment)."""
        code = None
        if self.process is not None:
            try:
                code = self.process.wait(timeout=KILL_TIMEOUT)
            except subprocess.TimeoutExpired:
                code = None
        if code is None:
            return "closed its output" if exc is None else str(exc)
        if code < 0:
            import signal

            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            return f"was killed by {name}"
        return f"exited with code {code}"

    def close(self) -> None:
        """Tell the environment the episode is over and wait for it (:data:`CLOSE_TIMEOUT`);
        one that misbehaved is told too (a malformed reply does not make it deaf) but given
        :data:`KILL_TIMEOUT`, and one that did not reply is stopped at once. Over ``--env
        stdio`` (no process) the robot is sent ``{"done": true}`` too, khc's streams are left
        open (the next episode speaks over them), and a robot that no longer reads is not an
        error at the end."""
        if self.process is None:
            with contextlib.suppress(InputError):
                self.send({"done": True})
            return
        silent = self.failed == "silent"
        if not silent:
            with contextlib.suppress(InputError):  # already gone: there is nothing to tell it
                self.send({"done": True})
        with contextlib.suppress(OSError, ValueError):  # the pipe may be broken already
            self.writer.close()
        if silent:
            self.process.terminate()
        try:
            self.process.wait(timeout=KILL_TIMEOUT if self.failed else CLOSE_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        # the reader thread ends at the end of the process's output; closing the stream under
        # it would wait for its read (for ever, if a child of the environment holds the pipe)
        self._lines.thread.join(timeout=KILL_TIMEOUT)
        if not self._lines.thread.is_alive():
            with contextlib.suppress(OSError):
                self.reader.close()


def _quote(value) -> str:
    """A bad reply (or part of one) in a message: its repr, cut to :data:`QUOTE` characters."""
    if isinstance(value, str):
        value = value.strip()
    text = repr(value)
    return text if len(text) <= QUOTE else text[:QUOTE - 3] + "..."


def _names_hint(value, names: tuple[str, ...]) -> str:
    """What a name in a reply should have been: a string (for a value of another type), one
    of the world's (for an unknown one: the first few)."""
    if not isinstance(value, str):
        kind = "null" if value is None else "a boolean" if isinstance(value, bool) else \
            "a number" if isinstance(value, (int, float)) else \
            "an array" if isinstance(value, list) else "an object"
        return f" ({kind}, not a name)"
    shown = ", ".join(names[:5]) + (", ..." if len(names) > 5 else "")
    return f" (the world has {len(names)}: {shown})"
