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
from khc.solvers.belief import sample_index

#: seconds to wait for an external environment's reply
REPLY_TIMEOUT = 30.0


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


class JsonLinesEnvironment:
    """An environment on the other end of a pair of pipes (a child process, or khc's own
    stdin/stdout when the robot started khc)."""

    def __init__(self, reader: IO[str], writer: IO[str], model: POMDP,
                 process: subprocess.Popen | None = None, timeout: float = REPLY_TIMEOUT) -> None:
        self.reader, self.writer, self.model = reader, writer, model
        self.process, self.timeout = process, timeout
        # names checked in every reply: sets, not a search of a large world's names per step
        self._observations = frozenset(model.observations)
        self._states = frozenset(model.states)
        self._state: str | None = None
        # a reader thread, so a silent environment is noticed (a timeout) rather than waited on
        self._lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    @classmethod
    def spawn(cls, command: str, model: POMDP, timeout: float = REPLY_TIMEOUT):
        try:
            proc = subprocess.Popen(shlex.split(command), stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE, text=True, bufsize=1)
        except (OSError, ValueError) as exc:
            raise UsageError(f"cannot start environment {command!r}: {exc}") from exc
        return cls(proc.stdout, proc.stdin, model, proc, timeout)

    @classmethod
    def stdio(cls, model: POMDP, timeout: float = REPLY_TIMEOUT):
        return cls(sys.stdin, sys.stdout, model, None, timeout)

    def _pump(self) -> None:
        for line in self.reader:
            self._lines.put(line)
        self._lines.put("")  # end of stream

    @property
    def state(self) -> str | None:
        return self._state

    def send(self, message: dict) -> None:
        try:
            self.writer.write(json.dumps(message) + "\n")
            self.writer.flush()
        except (BrokenPipeError, OSError, ValueError) as exc:
            raise InputError(f"the environment closed its input ({exc})") from exc

    def step(self, action: str) -> str:
        self.send({"action": action})
        line = self._readline()
        try:
            reply = json.loads(line)
        except ValueError:
            raise InputError(f"the environment's reply is not JSON: {line.strip()[:80]!r}") \
                from None
        if not isinstance(reply, dict) or "observation" not in reply:
            raise InputError(f"the environment's reply has no \"observation\": "
                             f"{line.strip()[:80]!r}")
        obs = reply["observation"]
        if not isinstance(obs, str) or obs not in self._observations:
            raise InputError(f"the environment replied with unknown observation {obs!r}")
        state = reply.get("state")
        if state is not None and (not isinstance(state, str) or state not in self._states):
            raise InputError(f"the environment replied with unknown state {state!r}")
        self._state = state
        return obs

    def _readline(self) -> str:
        try:
            line = self._lines.get(timeout=self.timeout)
        except queue.Empty:
            raise InputError(f"the environment sent no reply within {self.timeout:g} s") \
                from None
        if not line:
            code = self.process.poll() if self.process else None
            raise InputError("the environment closed its output" +
                             (f" (exit code {code})" if code is not None else ""))
        return line

    def close(self) -> None:
        if self.process is None:
            return
        with contextlib.suppress(InputError):  # already gone: there is nothing to tell it
            self.send({"done": True})
        for stream in (self.process.stdin, self.process.stdout):
            if stream:
                with contextlib.suppress(OSError):  # the pipe may be broken already
                    stream.close()
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
