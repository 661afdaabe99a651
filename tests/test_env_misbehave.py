"""``khc run --env CMD`` against environments that misbehave (docs/run.md, "External
environments that misbehave"; docs/reliability.md).

Each environment is a small Python script written to ``tmp_path``: it answers the first steps
well, then dies, hangs, prints garbage (text and bytes that are not UTF-8), names an unknown
observation or state, or sends a value of the wrong type. Every run must end with exit code 2
and one line on stderr naming the step (and the action), no traceback, the environment process
gone, and the trace written so far kept: every line JSON, the steps taken, then one ``"outcome":
"error"`` line with the same step and reason.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: steps each environment answers well before it misbehaves
GOOD_STEPS = 3

ENVIRONMENT = r'''
import json, os, sys, time

mode, good, pid_file = sys.argv[1], int(sys.argv[2]), sys.argv[3]
with open(pid_file, "w") as f:
    f.write(str(os.getpid()))
for step, line in enumerate(sys.stdin, 1):
    if json.loads(line).get("done"):
        break
    if step <= good:
        print(json.dumps({"observation": "C1", "state": "C1"}), flush=True)
    elif mode == "die":
        sys.exit(3)
    elif mode == "hang":
        time.sleep(600)
    elif mode == "garbage":
        print("Segmentation fault (not really)", flush=True)
    elif mode == "bytes":
        sys.stdout.buffer.write(b"\xff\xfe\x00\x01\n")
        sys.stdout.flush()
    elif mode == "no-observation":
        print(json.dumps({"obs": "C1"}), flush=True)
    elif mode == "unknown-observation":
        print(json.dumps({"observation": "C99"}), flush=True)
    elif mode == "wrong-type":
        print(json.dumps({"observation": 7}), flush=True)
    elif mode == "endless":
        sys.stdout.buffer.write(b"x" * (2 << 20))          # a line with no end in sight
        sys.stdout.flush()
    elif mode == "unknown-state":
        print(json.dumps({"observation": "C1", "state": ["C1"]}), flush=True)
'''

#: mode -> (what the one line says after "step N (action ...): ")
CASES = {
    "die": "the environment exited with code 3 before replying",
    "garbage": "the environment's reply is not JSON: 'Segmentation fault (not really)'",
    "bytes": "the environment's reply is not UTF-8 text: b'\\xff\\xfe\\x00\\x01\\n'",
    "no-observation": "the environment's reply has no \"observation\": '{\"obs\": \"C1\"}'",
    "unknown-observation": "the environment replied with unknown observation 'C99' (the world "
                           "has 12: C1, C2, C3, C4, C5, ...)",
    "wrong-type": "the environment replied with unknown observation 7 (a number, not a name)",
    "unknown-state": "the environment replied with unknown state ['C1'] (an array, not a name)",
    "endless": "the environment sent a reply line longer than 1,048,576 bytes: b'"
               + "x" * 75 + "...",
}


@pytest.fixture(scope="module")
def p12(compiled_artefact):
    return compiled_artefact(ROOT / "examples" / "paper12.kh")


def _environment(tmp_path: Path, mode: str, good: int = GOOD_STEPS) -> tuple[str, Path]:
    script = tmp_path / "env.py"
    script.write_text(ENVIRONMENT, encoding="utf-8")
    pid_file = tmp_path / "env.pid"
    return f"{sys.executable} {script} {mode} {good} {pid_file}", pid_file


def _check_gone(pid_file: Path) -> None:
    """The environment process was stopped and reaped (khc waits for its child)."""
    pid = int(pid_file.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def _check_trace(trace: Path, steps: int, reason: str, episode: int = 0) -> None:
    """The trace as written so far: JSON lines, ``steps`` steps, then the error line."""
    lines = [json.loads(x) for x in trace.read_text(encoding="utf-8").splitlines()]
    assert [x["step"] for x in lines[:-1]] == list(range(1, steps + 1))
    assert all(x["episode"] == episode and x["observation"] == "C1" for x in lines[:-1])
    last = lines[-1]
    assert last["outcome"] == "error" and last["episode"] == episode
    assert last["step"] == steps + 1 and last["error"] == reason
    assert last["action"] in ("up", "down", "left", "right")


def _one_line(err: str, prefix: str, reason: str) -> str:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"khc: error: {prefix} (action '"), err
    assert lines[0].endswith(f"): {reason}"), err
    return lines[0]


@pytest.mark.parametrize("mode", sorted(CASES))
def test_a_misbehaving_environment_ends_the_run_with_one_line(p12, run_khc, tmp_path,
                                                              mode) -> None:
    _, artefact = p12
    command, pid_file = _environment(tmp_path, mode)
    trace = tmp_path / "trace.jsonl"
    code, _, err = run_khc("run", str(artefact), "--goal", "C12", "--start", "C1",
                           "--env", command, "--trace", str(trace))
    assert code == 2, err
    _one_line(err, f"step {GOOD_STEPS + 1}", CASES[mode])
    _check_trace(trace, GOOD_STEPS, CASES[mode])
    _check_gone(pid_file)


def test_an_environment_that_hangs_is_timed_out_and_stopped(p12, tmp_path) -> None:
    """A real ``khc`` process (the timeout and the stopping of the environment as a user meets
    them); the ``timeout=`` of subprocess only turns a hang into a failure."""
    _, artefact = p12
    command, pid_file = _environment(tmp_path, "hang")
    trace = tmp_path / "trace.jsonl"
    done = subprocess.run([sys.executable, "-m", "khc", "run", str(artefact), "--goal", "C12",
                           "--start", "C1", "--env", command, "--env-timeout", "0.5",
                           "--trace", str(trace)],
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True,
                          text=True, timeout=120)
    reason = "the environment sent no reply within 0.5 s (--env-timeout)"
    assert done.returncode == 2, done.stderr
    _one_line(done.stderr, f"step {GOOD_STEPS + 1}", reason)
    _check_trace(trace, GOOD_STEPS, reason)
    _check_gone(pid_file)


def test_the_error_names_the_episode_when_there_are_several(p12, run_khc, tmp_path) -> None:
    _, artefact = p12
    command, _ = _environment(tmp_path, "die", good=1)
    trace = tmp_path / "trace.jsonl"
    code, _, err = run_khc("run", str(artefact), "--goal", "C12", "--start", "C1",
                           "--episodes", "3", "--env", command, "--trace", str(trace))
    assert code == 2
    _one_line(err, "episode 0, step 2", CASES["die"])
    _check_trace(trace, 1, CASES["die"])


def test_stdio_environment_that_stops_replying(p12, tmp_path) -> None:
    """``--env stdio``: the robot that started khc closes khc's stdin after two replies."""
    _, artefact = p12
    trace = tmp_path / "trace.jsonl"
    replies = json.dumps({"observation": "C1"}) + "\n"
    done = subprocess.run([sys.executable, "-m", "khc", "run", str(artefact), "--goal", "C12",
                           "--start", "C1", "--env", "stdio", "--trace", str(trace),
                           "--format", "json"],                # no step lines on stderr
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), input=replies * 2,
                          capture_output=True, text=True, timeout=120)
    reason = "the environment closed its output before replying"
    assert done.returncode == 2, done.stderr
    _one_line(done.stderr, "step 3", reason)
    sent = [json.loads(x) for x in done.stdout.splitlines()]
    assert sent[-1] == {"done": True}            # told the episode is over, as a process is
    assert [x["action"] for x in sent[:-1]] == \
        [json.loads(x)["action"] for x in trace.read_text().splitlines()[:2]] + \
        [json.loads(trace.read_text().splitlines()[-1])["action"]]
    _check_trace(trace, 2, reason)


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_env_timeout_must_be_positive(p12, run_khc, value) -> None:
    _, artefact = p12
    code, _, err = run_khc("run", str(artefact), "--goal", "C12", "--start", "C1",
                           "--env", "stdio", "--env-timeout", value)
    assert code == 2 and "--env-timeout must be positive" in err


def test_env_timeout_needs_an_external_environment(p12, run_khc) -> None:
    _, artefact = p12
    code, _, err = run_khc("run", str(artefact), "--goal", "C12", "--start", "C1",
                           "--env-timeout", "5")
    assert code == 2 and "--env-timeout is for an external environment" in err


def test_stdio_environment_is_told_done(p12, tmp_path) -> None:
    """``--env stdio`` with a robot that answers every step (examples/env_corridor.py, wired to
    khc's stdin and stdout): the run reaches the goal and the robot is sent ``{"done": true}``
    after the last action, on khc's stdout, as a spawned environment is."""
    _, artefact = p12
    log = tmp_path / "robot-heard.jsonl"
    # the robot: the example environment, with what it hears from khc copied to a file
    tee = tmp_path / "robot.py"
    tee.write_text(
        "import subprocess, sys\n"
        f"log = open({str(log)!r}, 'w')\n"
        f"env = subprocess.Popen([sys.executable, {str(ROOT / 'examples' / 'env_corridor.py')!r},"
        f" {str(artefact)!r}, 'C1'], stdin=subprocess.PIPE, stdout=sys.stdout, text=True)\n"
        "for line in sys.stdin:\n"
        "    log.write(line); log.flush()\n"
        "    env.stdin.write(line); env.stdin.flush()\n"
        "env.stdin.close(); sys.exit(env.wait())\n", encoding="utf-8")
    robot = subprocess.Popen([sys.executable, str(tee)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE)
    try:
        done = subprocess.run([sys.executable, "-m", "khc", "run", str(artefact), "--goal",
                               "C12", "--start", "C1", "--env", "stdio", "--format", "json"],
                              env=dict(os.environ, PYTHONPATH=str(ROOT)), stdin=robot.stdout,
                              stdout=robot.stdin, stderr=subprocess.PIPE, text=True,
                              timeout=120)
        robot.stdin.close()
        assert robot.wait(timeout=30) == 0
    finally:
        robot.kill()
    assert done.returncode == 0, done.stderr
    heard = [json.loads(x) for x in log.read_text().splitlines()]
    assert heard[-1] == {"done": True}
    assert all("action" in x for x in heard[:-1]) and len(heard) > 1
    summary = json.loads(done.stderr.strip().splitlines()[-1])
    assert summary["success_ratio"] == 1.0 and summary["steps_mean"] == len(heard) - 1


@pytest.mark.parametrize("how", ["pipe", "text"])
def test_a_reply_line_is_read_up_to_the_limit(how) -> None:
    """Both readers (a file descriptor's, split here; a text stream's ``readline``) give the
    lines under :data:`khc.run.env.MAX_REPLY` and stop at the first one as long."""
    import io

    from khc.run import env as E

    lines = [b'{"observation": "C1"}\n', b"y" * (E.MAX_REPLY - 1) + b"\n",
             b"z" * E.MAX_REPLY + b"\n", b"never read\n"]
    if how == "pipe":
        r, w = os.pipe()
        writer = subprocess.Popen([sys.executable, "-c",
                                   "import os, sys; os.write(1, sys.stdin.buffer.read())"],
                                  stdin=subprocess.PIPE, stdout=w)
        os.close(w)
        writer.stdin.write(b"".join(lines))
        writer.stdin.close()
        reader = os.fdopen(r, "rb")
    else:
        reader = io.StringIO(b"".join(lines).decode())
    got = E._Lines(reader)
    first, second, third = (got.get(timeout=30) for _ in range(3))
    assert first in (lines[0], lines[0].decode()) and len(second) == E.MAX_REPLY
    assert isinstance(third, E.ReplyTooLong) and "longer than 1,048,576" in str(third)
    got.thread.join(timeout=30)
    assert not got.thread.is_alive() and got.queue.empty()
    if how == "pipe":
        writer.wait(timeout=30)
        reader.close()
