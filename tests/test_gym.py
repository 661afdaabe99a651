"""khc.gym (issue 22, item 4): a Gymnasium environment over a compiled world. It passes
Gymnasium's own checker, is seeded as ``khc run --seed`` is (HP through it takes khc run's
steps), rewards as FP's task POMDP does, and says what to install when gymnasium is missing."""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import khc.gym  # noqa: E402
from khc.errors import UsageError  # noqa: E402
from khc.gym import KhcEnv, PolicyAgent, task_rewards  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PAPER12 = ROOT / "examples" / "paper12.kh"
EXAMPLE = ROOT / "examples" / "gym_hp_vs_random.py"


@pytest.fixture(scope="module")
def p12(compiled_artefact):
    return compiled_artefact(PAPER12)


def _play(env, agent, seed):
    """One episode of ``agent`` (a PolicyAgent) from ``reset(seed=seed)``: the steps as
    (action, observation, true state after it) names, the return, the last info."""
    obs, info = env.reset(seed=seed)
    agent.reset(info)
    steps, total = [], 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(agent.act())
        total += reward
        if info["action"] != "terminate":
            steps.append((info["action"], info["observation"], env.unwrapped.state))
        if terminated or truncated:
            return steps, total, info, terminated, truncated
        agent.observe(obs)


def _khc_run(run_khc, path, tmp_path, *args):
    """``khc run`` with a trace: per episode its (action, observation, state) steps and its
    outcome line."""
    trace = tmp_path / "run.jsonl"
    run_khc("run", str(path), "--goal", "C12", "--trace", str(trace), "--format", "json", *args)
    episodes: dict[int, dict] = {}
    for line in trace.read_text().splitlines():
        row = json.loads(line)
        ep = episodes.setdefault(row["episode"], {"steps": [], "outcome": None})
        if "outcome" in row:
            ep["outcome"] = row
        else:
            ep["steps"].append((row["action"], row["observation"], row["state"]))
    return [episodes[k] for k in sorted(episodes)]


# ---- Gymnasium's checker ------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs", [{}, {"belief": "uniform"}, {"start": "C1"},
                                    {"render_mode": "ansi"}, {"render_mode": "rgb_array"}])
def test_check_env_passes_without_a_warning(p12, kwargs) -> None:
    """gymnasium.utils.env_checker.check_env, on the environment gymnasium.make gives (its
    spec lets the checker make it again in each render mode): no error, and not one of the
    checker's warnings (it warns rather than fails for most of what it finds)."""
    from gymnasium.utils.env_checker import check_env

    _, path = p12
    env = khc.gym.make(str(path), goal="C12", **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    assert env.unwrapped.spec.id == khc.gym.ENV_ID


def test_spaces_and_names(p12) -> None:
    h, path = p12
    env = khc.gym.make(str(path), goal="C12").unwrapped
    m = h.bottom.model
    assert env.action_space == gymnasium.spaces.Discrete(m.n_actions + 1)
    assert env.observation_space == gymnasium.spaces.Discrete(len(m.observations) + 1)
    assert env.action_names == (*m.actions, "terminate")
    assert env.observation_names == (*m.observations, "none")
    obs, info = env.reset(seed=0)
    assert obs == env.none and info["observation"] == "none" and info["goal"] == "C12"
    obs, _, _, _, info = env.step(0)
    assert info["action"] == "up" and env.observation_names[obs] == info["observation"]


# ---- seeds ---------------------------------------------------------------------------------------
def test_same_seed_same_episode_and_khc_runs_generator(p12) -> None:
    """Two environments reset with one seed and given the same actions give the same
    observations, rewards and infos; np_random is the generator khc run makes for --seed
    (np.random.default_rng), and the start is drawn from it as khc run draws it."""
    from khc.run.episodes import ShortestPaths, sample_start
    from khc.run.reachable import request_reach

    h, path = p12
    a, b = (khc.gym.make(str(path), goal="C12") for _ in range(2))
    m = h.bottom.model
    goal = m.states.index("C12")
    able = request_reach(m, goal).able
    starts = set()
    for seed in range(6):
        infos = [e.reset(seed=seed) for e in (a, b)]
        assert infos[0] == infos[1]
        rng = np.random.default_rng(seed)
        assert infos[0][1]["start"] == m.states[sample_start(rng, able, goal, ShortestPaths(m))]
        starts.add(infos[0][1]["start"])
        actions = np.random.default_rng(100 + seed).integers(0, m.n_actions, 15)
        for act in actions:
            assert a.step(act) == b.step(act)
    assert len(starts) > 2                                     # the seed does choose


def test_reset_without_a_seed_goes_on_with_the_generator(p12) -> None:
    _, path = p12
    env = khc.gym.make(str(path), goal="C12")
    env.reset(seed=4)
    first = [env.reset()[1]["start"] for _ in range(5)]
    env.reset(seed=4)
    assert [env.reset()[1]["start"] for _ in range(5)] == first


# ---- the same episodes as khc run ----------------------------------------------------------------
@pytest.mark.parametrize("belief", ["known", "uniform"])
def test_hp_through_the_env_is_khc_run(p12, run_khc, tmp_path, belief) -> None:
    """HP through the environment (PolicyAgent: it sees the start where the belief is known,
    then the observations) takes, for khc run --seed S --episodes 3, the same actions,
    observations and true states, ends after as many steps with the same outcome, and each
    environment episode after the first is reset without a seed, as khc run goes on with its
    generator. The return is the rewards of the states it went through."""
    h, path = p12
    env = khc.gym.make(str(path), goal="C12", belief=belief)
    agent = PolicyAgent(env)
    rewards = env.unwrapped.rewards
    m = h.bottom.model
    for seed in (0, 1, 5):
        runs = _khc_run(run_khc, path, tmp_path, "--seed", str(seed), "--episodes", "3",
                        "--belief", belief)
        assert len(runs) == 3
        for k, run in enumerate(runs):
            steps, total, info, terminated, truncated = _play(env, agent, seed if k == 0
                                                              else None)
            assert steps == run["steps"], (seed, k)
            out = run["outcome"]
            assert info["steps"] == out["steps"] and info["final"] == out["final"]
            assert info["is_success"] == (out["outcome"] == "success")
            assert terminated and not truncated
            states = [m.states.index(out["start"])] + [m.states.index(s) for _, _, s in steps]
            moves = [m.actions.index(a) for a, _, _ in steps]
            expected = sum(rewards[a, s] for a, s in zip(moves, states)) + \
                rewards[env.unwrapped.terminate, states[-1]]
            assert total == pytest.approx(expected)
            assert rewards[env.unwrapped.terminate, states[-1]] == \
                (h.options.r_plus if info["is_success"] else h.options.r_minus)


def test_step_bound_truncates_where_khc_run_fails(p12, run_khc, tmp_path) -> None:
    """--max-steps 2 from C1 (the goal is 5 moves away): khc run fails with step_bound after
    2 steps; the environment truncates at the second move, with the same steps."""
    _, path = p12
    run, = _khc_run(run_khc, path, tmp_path, "--start", "C1", "--max-steps", "2", "--seed", "3")
    assert run["outcome"]["failure"] == "step_bound" and run["outcome"]["steps"] == 2
    env = khc.gym.make(str(path), goal="C12", start="C1", max_steps=2)
    steps, _, info, terminated, truncated = _play(env, PolicyAgent(env), 3)
    assert (terminated, truncated) == (False, True)
    assert steps == run["steps"] and info["failure"] == "step_bound"
    assert not info["is_success"]


def test_declaring_arrival_elsewhere(p12) -> None:
    h, path = p12
    env = khc.gym.make(str(path), goal="C12", start="C1")
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.unwrapped.terminate)
    assert (obs, terminated, truncated) == (env.unwrapped.none, True, False)
    assert reward == h.options.r_minus
    assert info["failure"] == "arrived_elsewhere" and info["final"] == "C1"
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.unwrapped.step(0)


# ---- rewards ------------------------------------------------------------------------------------
def test_rewards_are_fps_task_pomdp(p12) -> None:
    """The reward table is the one khc's local-POMDP construction gives FP's request (every
    bottom state local, terminate rewarded at the goal): for every action, state and
    successor the model can reach, R(s, a, s2) is the table's (a, s); terminate's row is
    R+ at the goal and R- elsewhere."""
    from khc.hierarchy.local import build_local

    h, _ = p12
    d = h.sst.depth
    level, model = h.sst.levels[d], h.models[d]
    m = h.bottom.model
    n = m.n_states
    for goal in (m.states.index("C12"), m.states.index("C5")):
        table = task_rewards(h, goal)
        local = build_local(model, np.arange(n), {goal}, level.neighbours,
                            h.options.rewards(), h.options.discount, ("FP", "g"),
                            local_policy=True)
        R = local.model.stack("R")
        T = local.model.stack("T")
        assert local.states.tolist() == list(range(n))
        for k, a in enumerate(local.actions):
            for s in range(n):
                reach = np.flatnonzero(T[k, s, :n] > 0)
                assert len(reach) and (R[k, s, reach] == table[a, s]).all()
        assert (R[local.terminate, :n, 0] == table[-1]).all()
        assert table[-1, goal] == h.options.r_plus
        assert (np.delete(table[-1], goal) == h.options.r_minus).all()
        # a move into a wall (paper12: no cell above C1) is a wait, at the step cost as an
        # open one (nonexec_wait, the default); with --no-nonexec-wait it costs R-
        up, down, c1 = m.actions.index("up"), m.actions.index("down"), m.states.index("C1")
        assert h.options.nonexec_wait
        assert table[up, c1] == table[down, c1] == h.options.step_cost
        strict = SimpleNamespace(options=dataclasses.replace(h.options, nonexec_wait=False),
                                 bottom=h.bottom, models=h.models, sst=h.sst)
        assert task_rewards(strict, goal)[up, c1] == h.options.r_minus
        assert task_rewards(strict, goal)[down, c1] == h.options.step_cost


# ---- render, errors ---------------------------------------------------------------------------
def test_render_ansi(p12) -> None:
    _, path = p12
    env = khc.gym.make(str(path), goal="C12", start="C1", render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    assert text.splitlines() == [
        "step 0 of at most 44",
        "robot C1      B1 > R1 > S1 > C1               S1: [C1] C2",
        "goal  C12     B2 > R3 > S6 > C12              S6: C11 *C12",
    ]
    env.step(3)
    assert env.render().startswith("step 1 of at most 44: right -> observation ")
    plain = khc.gym.make(str(path), goal="C12")
    plain.reset(seed=0)
    assert plain.render() is None


def test_render_rgb_array_draws_the_map_and_the_episode(p12, monkeypatch) -> None:
    """``rgb_array`` is khc show's map of the world, with the episode so far: the run handed
    to the drawing holds the start, the goal and every move's true state, and the picture
    is an RGB array that changes as the robot moves."""
    pytest.importorskip("matplotlib")
    pytest.importorskip("networkx")
    from khc.show import draw

    _, path = p12
    env = khc.gym.make(str(path), goal="C12", start="C1", render_mode="rgb_array")
    env.reset(seed=0)
    before = env.render()
    assert before.dtype == np.uint8 and before.ndim == 3 and before.shape[2] == 3
    right = env.unwrapped.action_names.index("right")
    states = []
    for _ in range(3):
        env.step(right)
        states.append(env.unwrapped.state)
    seen = []
    real = draw.render
    monkeypatch.setattr(draw, "render", lambda lay, fmt, **kw: seen.append(kw) or real(
        lay, fmt, **kw))
    after = env.render()
    run = seen[0]["run"]
    assert run.episode.start == "C1" and run.episode.goal == "C12"
    assert [s.state for s in run.episode.steps] == states
    assert [s.action for s in run.episode.steps] == ["right"] * 3
    assert run.beliefs.shape == (4, len(env.unwrapped.model.states))
    assert after.shape[2] == 3 and (after.shape != before.shape or (after != before).any())


def test_user_errors(p12) -> None:
    h, path = p12
    with pytest.raises(UsageError, match="unknown state 'C13'; did you mean"):
        khc.gym.make(str(path), goal="C13")
    with pytest.raises(UsageError, match="belief is 'known' or 'uniform'"):
        KhcEnv(h, "C12", belief="file")
    with pytest.raises(UsageError, match="render_mode 'human' is not one of ansi, rgb_array"):
        KhcEnv(h, "C12", render_mode="human")
    env = KhcEnv(h, "C12")
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(UsageError, match="action 9 is not in Discrete"):
        env.step(9)


# ---- the example --------------------------------------------------------------------------------
def test_example_prints_both_returns(p12) -> None:
    _, path = p12
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(EXAMPLE), str(path), "--goal", "C12",
                          "--episodes", "3", "--seed", "1"], capture_output=True, text=True,
                         env=env, timeout=120, check=True).stdout
    lines = out.splitlines()
    assert lines[0].endswith("goal C12, belief known, 3 episodes (seeds 1..3), step bound 44")
    hp, rnd = lines[1].split(), lines[2].split()
    assert hp[:3] == ["HP", "mean", "return"] and rnd[:3] == ["random", "mean", "return"]
    # HP reaches the goal in every episode (khc run --seed 1..3 does): its return is then
    # R+ less its moves' costs
    assert hp[hp.index("success") + 1] == "1.00"
    assert float(hp[3]) > float(rnd[3])


# ---- gymnasium is optional -----------------------------------------------------------------------
def test_missing_gymnasium_is_a_clear_error(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "gymnasium", None)     # import gymnasium now fails
    monkeypatch.delitem(sys.modules, "khc.gym")
    with pytest.raises(ModuleNotFoundError, match=r"pip install 'khc\[gym\]'") as info:
        importlib.import_module("khc.gym")
    assert info.value.name == "gymnasium"


def test_import_khc_never_needs_gymnasium() -> None:
    code = ("import sys; sys.modules['gymnasium'] = None\n"
            "import khc, khc.run.runner, khc.run.planners, khc.cli.main\n"
            "assert 'khc.gym' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                   check=True, timeout=60)


def test_the_agent_takes_khc_runs_execution_options(p12) -> None:
    """``PolicyAgent``'s keywords reach its run limits as ``khc run``'s options do."""
    _, path = p12
    env = khc.gym.make(str(path), goal="C12")
    assert PolicyAgent(env).limits.request_arrival is True
    agent = PolicyAgent(env, request_arrival=False, abstract_arrival=None, interrupt=True)
    assert (agent.limits.request_arrival, agent.limits.abstract_arrival,
            agent.limits.interrupt) == (False, None, True)
