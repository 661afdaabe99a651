"""The hierarchy of POMDPs (paper section 5.2, Algorithm 1) and the .hpomdp artefact."""

from __future__ import annotations

import hashlib
import json
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import khc
from khc.hierarchy import artefact
from khc.hierarchy.build import Options, bottom_level, content_key
from khc.hierarchy.canon import canonical
from khc.hierarchy.local import (ABSB_G, ABSB_NG, EXTRA, NONE, TERMINATE, LocalPOMDP, Rewards,
                                 build_local)
from khc.hierarchy.sst import build_sst
from khc.pipeline import bottom_pomdp
from khc.pomdp.model import POMDP
from khc.solvers import solve

ROOT = Path(__file__).resolve().parent.parent
PAPER12 = ROOT / "examples" / "paper12.kh"
#: fast settings for tests: a loose precision, few simulations, and a time limit no solve
#: reaches (the precision stops them): a solve cut where a slow or busy machine got to would
#: make two runs of one task differ for a reason that is not what a test checks
FAST = dict(precision=5.0, time_limit=600.0, simulations=30)


@pytest.fixture(scope="module")
def paper12():
    r = bottom_pomdp(PAPER12)
    kb = r.check.kb
    return r.bottom, build_sst(r.bottom, kb.hierarchy.variable, kb.hierarchy.parent)


@pytest.fixture(scope="module")
def compiled_p12(tmp_path_factory):
    out = tmp_path_factory.mktemp("p12") / "p12.hpomdp"
    h = khc.compile_file(PAPER12, cache_dir=False, **FAST)
    artefact.write(h, out, [str(PAPER12)])
    return h, out


# ---- SST and neighbours ---------------------------------------------------------------------
def test_sst_levels_of_paper12(paper12) -> None:
    _, sst = paper12
    assert [lvl.size for lvl in sst.levels] == [1, 2, 3, 6, 12]
    names = {lvl.depth: lvl.names for lvl in sst.levels}
    c12 = sst.ancestors(names[4].index("C12"))
    assert [names[d][i] for d, i in zip(range(4, -1, -1), c12)] == \
        ["C12", "S6", "R3", "B2", "root"]
    assert names[3][sst.levels[4].parent[names[4].index("C3")]] == "S2"
    assert names[1][sst.levels[2].parent[names[2].index("R2")]] == "B1"


def test_neighbours_lift_up_the_tree(paper12) -> None:
    _, sst = paper12
    sections = sst.levels[3]
    nb = {sections.names[i]: {sections.names[j] for j in sections.neighbours[i]}
          for i in range(sections.size)}
    assert nb["S1"] == {"S2", "S3"}  # S3 because C2 and C5 are adjacent
    assert nb["S3"] == {"S1", "S4", "S5"}
    rooms = sst.levels[2]
    assert {rooms.names[j] for j in rooms.neighbours[rooms.names.index("R2")]} == {"R1", "R3"}


# ---- the local POMDP of one abstract action, by hand (S1 -> S2) --------------------------------
def _s1_to_s2(paper12):
    bottom, sst = paper12
    sections, cells = sst.levels[3], sst.levels[4]
    children = sections.children_of(cells)
    i, j = sections.names.index("S1"), sections.names.index("S2")
    return build_local(bottom_level(bottom), children[i], set(children[j].tolist()),
                       cells.neighbours, Rewards(), 0.95, ("S1", "S2"))


def test_local_sets_of_s1_to_s2(paper12) -> None:
    local = _s1_to_s2(paper12)
    m = local.model
    # eq:def-states-aa: C(S1) = {C1, C2}; their neighbours outside S1: C3, C4 (S2) and C5 (S3)
    assert m.states == ("C1", "C2", "C3", "C4", "C5", EXTRA, ABSB_G, ABSB_NG)
    assert local.n_children == 2
    assert [m.states[g] for g in local.goal] == ["C3", "C4"]
    # eq:def-actions-aa: every move changes some local state (e.g. right C2 -> C5)
    assert m.actions == ("up", "down", "left", "right", TERMINATE)
    # eq:def-observations-aa: what C1..C5 can see through the sigma-0.5 kernel, never across
    # walls: C5 sees C6 (right) and C8 (diagonal), C2 and C4 see C7
    assert m.observations == tuple(f"C{k}" for k in range(1, 9)) + (NONE, EXTRA)


def test_local_transitions(paper12) -> None:
    m = _s1_to_s2(paper12).model
    T = np.stack(m.T)
    s, a = {n: i for i, n in enumerate(m.states)}, {n: i for i, n in enumerate(m.actions)}
    np.testing.assert_allclose(T.sum(axis=2), 1.0)
    # inside: the bottom POMDP's probabilities (right from C2 reaches C5)
    assert T[a["right"], s["C2"], s["C5"]] == pytest.approx(0.9)
    # eq:aa-t-2: leaving the local states goes to extra (right from C5 reaches C6)
    assert T[a["right"], s["C5"], s[EXTRA]] == pytest.approx(0.9)
    # eq:aa-t-3 / eq:aa-t-4: extra and the absorbing states do not move
    for x in (EXTRA, ABSB_G, ABSB_NG):
        assert T[a["up"], s[x], s[x]] == 1.0
    # eq:aa-t-5 / eq:aa-t-6: terminate from a goal state -> absb_g, from any other -> absb_ng
    assert T[a[TERMINATE], s["C3"], s[ABSB_G]] == 1.0
    assert T[a[TERMINATE], s["C4"], s[ABSB_G]] == 1.0
    for x in ("C1", "C2", "C5", EXTRA):
        assert T[a[TERMINATE], s[x], s[ABSB_NG]] == 1.0


def test_local_observations(paper12) -> None:
    m = _s1_to_s2(paper12).model
    Z = np.stack(m.Z)
    s, a = {n: i for i, n in enumerate(m.states)}, {n: i for i, n in enumerate(m.actions)}
    o = {n: i for i, n in enumerate(m.observations)}
    np.testing.assert_allclose(Z.sum(axis=2), 1.0)
    bottom, _ = paper12
    bz = bottom.model.Z[0].toarray()
    bs = {n: i for i, n in enumerate(bottom.model.states)}
    # eq:aa-o-1: the bottom observation probabilities inside
    assert Z[a["up"], s["C5"], o["C6"]] == pytest.approx(bz[bs["C5"], bs["C6"]])
    assert (Z[a[TERMINATE], :, o[NONE]] == 1.0).all()                 # eq:aa-o-2
    assert Z[a["up"], s[ABSB_G], o[NONE]] == 1.0                     # eq:aa-o-3
    assert Z[a["up"], s[ABSB_NG], o[NONE]] == 1.0
    assert Z[a["up"], s[EXTRA], o[EXTRA]] == 1.0                      # eq:aa-o-4


def test_local_rewards(paper12) -> None:
    m = _s1_to_s2(paper12).model
    R = np.stack(m.R)
    s, a = {n: i for i, n in enumerate(m.states)}, {n: i for i, n in enumerate(m.actions)}
    t = a[TERMINATE]
    assert R[t, s["C1"], s[ABSB_NG]] == -100        # eq:aa-r-1-2: from C(S1)
    assert R[t, s["C3"], s[ABSB_G]] == 100          # ... from a goal state
    assert R[t, s["C5"], s[ABSB_NG]] == 100         # ... from another neighbour
    assert R[t, s[EXTRA], s[ABSB_NG]] == 100        # ... from extra
    assert R[a["right"], s["C2"], s["C5"]] == -100  # eq:aa-r-3: entering S3's cell
    assert R[a["right"], s["C5"], s[EXTRA]] == -100  # eq:aa-r-4: entering extra
    assert R[a["up"], s[EXTRA], s[EXTRA]] == -100   # eq:aa-r-5: acting in extra
    assert R[t, s[ABSB_G], s[ABSB_G]] == 100        # eq:aa-r-6
    assert R[a["down"], s["C1"], s["C3"]] == -1     # eq:aa-r-7: an ordinary step
    assert R[a["right"], s["C1"], s["C2"]] == -1
    # the marked non-executable move (no cell above C1) is penalised
    assert R[a["up"], s["C1"], s["C1"]] == -100


def test_a_slip_out_is_a_late_arrival(paper12) -> None:
    """``slip_delay`` d (issue 21, docs/hierarchy.md "A slip out is a late arrival"): an
    abstract action's ``terminate`` from ``extra`` leads to ``absb_g`` and is rewarded so that
    it is worth an arrival d steps late, ``gamma^d R+ / (1 - gamma)``; everything else is the
    paper's. ``None`` is the paper's eq:aa-t-6 (``absb_ng``, R+ once: the test above)."""
    from khc.hierarchy.local import slip_reward

    bottom, sst = paper12
    sections, cells = sst.levels[3], sst.levels[4]
    children = sections.children_of(cells)
    i, j = sections.names.index("S1"), sections.names.index("S2")

    def local(rw):
        return build_local(bottom_level(bottom), children[i], set(children[j].tolist()),
                           cells.neighbours, rw, 0.95, ("S1", "S2")).model

    paper, late = local(Rewards()), local(Rewards(slip_delay=4.0))
    s, a = {n: k for k, n in enumerate(late.states)}, {n: k for k, n in enumerate(late.actions)}
    t, x = a[TERMINATE], s[EXTRA]
    T, R = np.stack(late.T), np.stack(late.R)
    assert T[t, x, s[ABSB_G]] == 1.0 and T[t, x].sum() == 1.0
    assert R[t, x, s[ABSB_G]] == pytest.approx((0.95 ** 4 - 0.95) * 100 / 0.05)
    assert slip_reward(Rewards(slip_delay=0.0), 0.95) == pytest.approx(100.0)  # = arriving
    # the value of terminating there: the reward, then absb_g's R+ at every step
    v_goal = 100 / 0.05
    assert R[t, x, s[ABSB_G]] + 0.95 * v_goal == pytest.approx(0.95 ** 4 * v_goal)
    # nothing else differs from the paper's construction
    T0, R0 = np.stack(paper.T), np.stack(paper.R)
    T0[t, x], R0[t, x] = T[t, x], R[t, x]
    np.testing.assert_array_equal(T0, T)
    np.testing.assert_array_equal(R0, R)
    assert np.stack(paper.T)[t, x, s[ABSB_NG]] == 1.0
    # a request's local policies keep their own extra (help leaves it: eq:help-T-mod-1)
    goal = {int(children[j][0])}
    skel_r = Rewards(slip_delay=4.0)
    from khc.hierarchy.local import local_skeleton
    req = local_skeleton(bottom_level(bottom), children[i], cells.neighbours, 0.95,
                         with_help=True).with_goal(goal, skel_r, ("S1", "S1"),
                                                   local_policy=True).model
    req0 = local_skeleton(bottom_level(bottom), children[i], cells.neighbours, 0.95,
                          with_help=True).with_goal(goal, Rewards(), ("S1", "S1"),
                                                    local_policy=True).model
    np.testing.assert_array_equal(np.stack(req.T), np.stack(req0.T))
    np.testing.assert_array_equal(np.stack(req.R), np.stack(req0.R))


def test_a_request_waits_where_a_move_cannot_be_made(paper12) -> None:
    """``nonexec_wait``: in a request's local policy a move that cannot be made (paper12: no
    cell above C1) is a wait at the step cost, as an open move is; an abstract action still
    gives it R-, as both do without the option; ``nonexec_penalty`` off frees it everywhere.
    Only those rewards differ."""
    from khc.hierarchy.local import local_skeleton

    bottom, sst = paper12
    sections, cells = sst.levels[3], sst.levels[4]
    children = sections.children_of(cells)
    i, j = sections.names.index("S1"), sections.names.index("S2")
    level = bottom_level(bottom)

    def request(rw):
        return local_skeleton(level, children[i], cells.neighbours, 0.95,
                              with_help=True).with_goal({int(children[i][0])}, rw,
                                                        ("S1", "S1"), local_policy=True).model

    def abstract(rw):
        return build_local(level, children[i], set(children[j].tolist()), cells.neighbours,
                           rw, 0.95, ("S1", "S2")).model

    wait, strict = Rewards(nonexec_wait=True), Rewards()
    free = Rewards(nonexec_penalty=False)
    m = request(wait)
    s, a = {n: k for k, n in enumerate(m.states)}, {n: k for k, n in enumerate(m.actions)}
    up, down, c1 = a["up"], a["down"], s["C1"]
    assert np.stack(m.T)[up, c1, c1] == 1.0                      # it stays where it is
    for rw, want in ((wait, -1.0), (strict, -100.0), (free, -1.0)):
        R = np.stack(request(rw).R)
        assert R[up, c1, c1] == want, rw                        # where it leads (C1)
        assert R[down, c1, s["C2"]] == -1.0                      # an open move: the step
    # the rows that differ are exactly those of a move where it cannot be made
    strict_m = request(strict)
    R_wait, R_strict = np.stack(m.R), np.stack(strict_m.R)
    bm = bottom.model
    differ = (R_wait != R_strict).any(axis=2)
    cannot = np.zeros_like(differ)
    for k, act in enumerate(m.actions):
        for t, state in enumerate(m.states):
            if act in bm.actions and state in bm.states:
                cannot[k, t] = bottom.nonexec[bm.actions.index(act), bm.states.index(state)]
    assert cannot[up, c1] and np.array_equal(differ, cannot)
    np.testing.assert_array_equal(np.stack(m.T), np.stack(strict_m.T))
    for rw, want in ((wait, -100.0), (strict, -100.0), (free, -1.0)):
        m = abstract(rw)
        s, a = {n: k for k, n in enumerate(m.states)}, {n: k for k, n in enumerate(m.actions)}
        assert np.stack(m.R)[a["up"], s["C1"], s["C1"]] == want, rw
    assert Options().rewards().nonexec_wait is Options().nonexec_wait is True


def test_nonexec_wait_is_recorded_and_an_older_artefact_reads_as_strict(
        tmp_path, run_khc) -> None:
    """The compile records ``nonexec_wait`` (``--no-nonexec-wait`` for False); an artefact
    written before the option existed has no such key and planned its requests with R- for a
    move that cannot be made, so it loads as False."""
    out = tmp_path / "p.hpomdp"
    code, _, err = run_khc("compile", str(PAPER12), "-o", str(out), "--no-cache", "-M", "5",
                           "--no-nonexec-wait")
    assert code == 0, err
    assert artefact.read(out).manifest["options"]["nonexec_wait"] is False
    assert khc.load(out).options.nonexec_wait is False
    with zipfile.ZipFile(out) as z:
        members = {i.filename: z.read(i.filename) for i in z.infolist()}
    manifest = json.loads(members.pop("manifest.json"))
    manifest["options"]["nonexec_wait"] = "yes"                  # damaged: one line
    forged = tmp_path / "forged.hpomdp"
    forged.write_bytes(artefact.to_bytes(members, manifest))
    with pytest.raises(khc.errors.InputError, match="option nonexec_wait"):
        khc.load(forged)
    code, _, err = run_khc("compile", str(PAPER12), "-o", str(out), "--no-cache", "-M", "5")
    assert code == 0, err
    with zipfile.ZipFile(out) as z:
        members = {i.filename: z.read(i.filename) for i in z.infolist()}
    manifest = json.loads(members.pop("manifest.json"))
    assert manifest["options"]["nonexec_wait"] is True
    del manifest["members"], manifest["options"]["nonexec_wait"]
    old = tmp_path / "old.hpomdp"
    old.write_bytes(artefact.to_bytes(members, manifest))
    assert khc.load(old).options.nonexec_wait is False
    code, _, err = run_khc("run", str(old), "--goal", "C12", "--start", "C1")
    assert code == 0, err


def test_slip_delay_is_recorded_and_an_older_artefact_reads_as_the_papers(
        tmp_path, run_khc) -> None:
    """The compile records ``slip_delay`` (6 by default, ``null`` for ``--slip-delay paper``);
    an artefact written before the option existed has no such key and was compiled the paper's
    way, so it loads as ``None`` and its abstract actions (rebuilt from the level below and
    checked against their digests when used) are accepted."""
    out = tmp_path / "p.hpomdp"
    code, _, err = run_khc("compile", str(PAPER12), "-o", str(out), "--no-cache", "-M", "5",
                           "--slip-delay", "paper")
    assert code == 0, err
    assert artefact.read(out).manifest["options"]["slip_delay"] is None
    with zipfile.ZipFile(out) as z:
        members = {i.filename: z.read(i.filename) for i in z.infolist()}
    manifest = json.loads(members.pop("manifest.json"))
    del manifest["members"], manifest["options"]["slip_delay"]
    old = tmp_path / "old.hpomdp"
    old.write_bytes(artefact.to_bytes(members, manifest))
    h = khc.load(old)
    assert h.options.slip_delay is None
    for bad in (-1.0, "6"):                  # a damaged manifest's option: one line
        manifest["options"]["slip_delay"] = bad
        forged = tmp_path / "forged.hpomdp"
        forged.write_bytes(artefact.to_bytes(members, manifest))
        with pytest.raises(khc.errors.InputError, match="option slip_delay"):
            khc.load(forged)
    del manifest["options"]["slip_delay"]
    assert all(a.alphas is not None for a in h.actions)     # each one rebuilt and checked
    code, _, err = run_khc("run", str(old), "--goal", "C12", "--start", "C1")
    assert code == 0, err
    code, _, err = run_khc("compile", str(PAPER12), "-o", str(out), "--no-cache", "-M", "5")
    assert code == 0, err
    assert artefact.read(out).manifest["options"]["slip_delay"] == Options().slip_delay == 6.0
    for bad in ("-1", "x", "inf"):
        with pytest.raises(SystemExit) as exc:                 # argparse's usage error
            run_khc("compile", str(PAPER12), "-o", str(out), f"--slip-delay={bad}")
        assert exc.value.code == 2
    with pytest.raises(khc.errors.UsageError, match="slip delay"):
        khc.compile_file(PAPER12, cache_dir=False, slip_delay=-2.0)


def test_an_abstract_action_may_be_solved_from_a_wider_start(paper12) -> None:
    """``start_spread`` p (docs/hierarchy.md, "The start an abstract action is solved from"):
    an abstract action's start belief keeps 1 - p on its source's children, uniform as
    before, and puts p uniformly on its area's other cells (neither the source's nor the
    target's); nothing else of its local POMDP changes, and a request's policies keep their
    start. The solve key leaves it out: the start is in the local POMDP's own digest."""
    from khc.hierarchy.local import local_skeleton, spread_start

    bottom, sst = paper12
    sections, cells = sst.levels[3], sst.levels[4]
    children = sections.children_of(cells)
    i, j = sections.names.index("S1"), sections.names.index("S2")

    def local(rw, **kw):
        return local_skeleton(bottom_level(bottom), children[i], cells.neighbours, 0.95,
                              **kw).with_goal(set(children[j].tolist()), rw, ("S1", "S2"))

    plain, wide = local(Rewards()), local(Rewards(start_spread=0.3))
    n, k = len(wide.states), wide.n_children
    other = np.setdiff1d(np.arange(k, n), wide.goal)
    assert len(other) and len(wide.goal)
    start = wide.model.start
    assert start.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(start[:k], 0.7 / k)
    np.testing.assert_allclose(start[other], 0.3 / len(other))
    assert not start[wide.goal].any() and not start[n:].any()
    np.testing.assert_allclose(plain.model.start[:k], 1.0 / k)
    for which in ("T", "Z", "R"):
        np.testing.assert_array_equal(np.stack(getattr(plain.model, which)),
                                      np.stack(getattr(wide.model, which)))
    # a request's local policy is solved from its own start, whatever the option
    goal = {int(children[i][0])}
    req = [local_skeleton(bottom_level(bottom), children[i], cells.neighbours, 0.95,
                          with_help=True).with_goal(goal, rw, ("S1", "S1"),
                                                    local_policy=True).model.start
           for rw in (Rewards(), Rewards(start_spread=0.3))]
    np.testing.assert_array_equal(*req)
    # an area with no cells but the source's and the target's keeps the start it had
    base = np.array([0.5, 0.5, 0.0, 0.0, 0.0])
    assert spread_start(base, 2, 3, np.array([2]), 0.3) is base
    assert Options(start_spread=0.3).solve_key() == Options().solve_key()
    assert "start_spread" not in Options().solve_key()


def test_start_spread_is_recorded_checked_and_rebuilt(tmp_path, run_khc) -> None:
    """``khc compile --start-spread P`` records P; loading rebuilds every abstract action with
    that start and checks it against the digest the compile recorded; an artefact from before
    the option loads as 0 (its abstract actions were solved from the source alone); a share
    outside [0, 1) is refused at the command line, by the API and in a manifest."""
    out = tmp_path / "p.hpomdp"
    code, _, err = run_khc("compile", str(PAPER12), "-o", str(out), "--no-cache", "-M", "5",
                           "--start-spread", "0.3")
    assert code == 0, err
    assert artefact.read(out).manifest["options"]["start_spread"] == 0.3
    h = khc.load(out)
    assert h.options.start_spread == 0.3
    assert all(a.alphas is not None for a in h.actions)     # each one rebuilt and checked
    wide = next(a for a in h.actions if a.level == h.sst.depth - 1).local
    assert wide.model.start[wide.n_children:len(wide.states)].sum() == pytest.approx(0.3)
    code, _, err = run_khc("run", str(out), "--goal", "C12", "--start", "C1")
    assert code == 0, err
    with zipfile.ZipFile(out) as z:
        members = {i.filename: z.read(i.filename) for i in z.infolist()}
    manifest = json.loads(members.pop("manifest.json"))
    del manifest["members"]
    for bad in (1.0, -0.1, "0.3"):
        manifest["options"]["start_spread"] = bad
        forged = tmp_path / "forged.hpomdp"
        forged.write_bytes(artefact.to_bytes(members, manifest))
        with pytest.raises(khc.errors.InputError, match="option start_spread"):
            khc.load(forged)
    # the same artefact said to be compiled without it: its abstract actions do not rebuild
    # to their digests, which loading says in one line
    manifest["options"]["start_spread"] = 0.0
    forged.write_bytes(artefact.to_bytes(members, manifest))
    with pytest.raises(khc.errors.InputError, match="recompile"):
        [a.alphas for a in khc.load(forged).actions]
    code, _, err = run_khc("compile", str(PAPER12), "-o", str(out), "--no-cache", "-M", "5")
    assert code == 0, err
    with zipfile.ZipFile(out) as z:
        members = {i.filename: z.read(i.filename) for i in z.infolist()}
    manifest = json.loads(members.pop("manifest.json"))
    assert manifest["options"]["start_spread"] == 0.0
    del manifest["members"], manifest["options"]["start_spread"]
    old = tmp_path / "old.hpomdp"
    old.write_bytes(artefact.to_bytes(members, manifest))
    h = khc.load(old)
    assert h.options.start_spread == 0.0 and all(a.alphas is not None for a in h.actions)
    for bad in ("1", "-0.5", "x"):
        with pytest.raises(SystemExit) as exc:                 # argparse's usage error
            run_khc("compile", str(PAPER12), "-o", str(out), f"--start-spread={bad}")
        assert exc.value.code == 2
    with pytest.raises(khc.errors.UsageError, match="start spread"):
        khc.compile_file(PAPER12, cache_dir=False, start_spread=1.0)


def test_abstract_rewards_eq_r8(compiled_p12) -> None:
    h, _ = compiled_p12
    r1_r2 = next(aa for aa in h.actions if aa.name == "R1_to_R2")
    m = r1_r2.local.model
    R = np.stack(m.R)
    s, a = {n: i for i, n in enumerate(m.states)}, {n: i for i, n in enumerate(m.actions)}
    # an abstract action run from its own start: a step; from another state: R-
    goal = {m.states[g] for g in r1_r2.local.goal}
    assert goal == {"S3", "S4"}
    assert R[a["S1_to_S3"], s["S1"], s["S3"]] == -1   # from its own start, into the goal
    assert R[a["S1_to_S2"], s["S1"], s["S2"]] == -1
    assert R[a["S1_to_S2"], s["S2"], s["S2"]] == -100  # from a state it was not built for


def test_abstract_level_rows_sum_to_one(compiled_p12) -> None:
    h, _ = compiled_p12
    for d in range(1, h.sst.depth):
        model = h.models[d]
        for t in model.T:
            np.testing.assert_allclose(np.asarray(t.sum(axis=1)).ravel(), 1.0)
        for aa in h.actions:
            if aa.level == d:
                row = aa.row(h.sst.levels[d].size, h.options.simulations)
                allowed = {aa.source, *h.sst.levels[d].neighbours[aa.source].tolist()}
                assert set(np.flatnonzero(row)) <= allowed        # eq:T-s0-unreach
                assert row.sum() == pytest.approx(1.0)



def test_an_abstract_action_changes_only_its_source_node(compiled_p12) -> None:
    """eq:T-not-s0 and eq:O-aa: the level model's T is the identity but the source's row, which
    is the simulated outcome; Z is the identity (a well-formed csr either way)."""
    h, _ = compiled_p12
    for d in range(1, h.sst.depth):
        n = h.sst.levels[d].size
        model = h.models[d]
        for k, aa in enumerate(a for a in h.actions if a.level == d):
            expected = np.eye(n)
            expected[aa.source] = aa.row(n, h.options.simulations)
            t = model.T[k]
            assert t.has_canonical_format and t.shape == (n, n)
            assert np.count_nonzero(t.data) == t.nnz
            np.testing.assert_array_equal(t.toarray(), expected)
            np.testing.assert_array_equal(model.Z[k].toarray(), np.eye(n))

def test_one_abstract_action_per_ordered_neighbour_pair(compiled_p12) -> None:
    h, _ = compiled_p12
    for d in range(1, h.sst.depth):
        lvl = h.sst.levels[d]
        pairs = {(aa.source, aa.target) for aa in h.actions if aa.level == d}
        expected = {(i, int(j)) for i in range(lvl.size) for j in lvl.neighbours[i]}
        assert pairs == expected
    names = {aa.name for aa in h.actions}
    assert {"S1_to_S2", "S2_to_S1", "S1_to_S3", "S3_to_S1", "B1_to_B2", "B2_to_B1"} <= names


def test_section_actions_mostly_reach_their_target(compiled_p12) -> None:
    h, _ = compiled_p12
    for aa in h.actions:
        row = aa.row(h.sst.levels[aa.level].size, h.options.simulations)
        assert row[aa.target] >= 0.8, (aa.name, aa.counts)


# ---- inspect, determinism, cache ------------------------------------------------------------
def test_inspect_json_levels(compiled_p12, run_khc) -> None:
    _, out = compiled_p12
    code, text, _ = run_khc("inspect", "--format", "json", str(out))
    assert code == 0
    doc = json.loads(text)
    assert [lv["states"] for lv in doc["levels"]] == [2, 3, 6, 12]
    assert [lv["abstract_actions"] for lv in doc["levels"]] == [2, 4, 14, 0]
    assert doc["levels"][-1]["actions"] == 4 and doc["levels"][-1]["observations"] == 12


def test_compile_is_deterministic_across_runs_and_jobs(tmp_path, run_khc) -> None:
    outs = []
    for k, jobs in enumerate(["1", "1", "2"]):
        out = tmp_path / f"p{k}.hpomdp"
        code, _, err = run_khc("compile", str(PAPER12), "-o", str(out), "--no-cache",
                               "--precision", "5", "--simulations", "30", "--jobs", jobs)
        assert code == 0, err
        outs.append(out.read_bytes())
    assert outs[0] == outs[1] == outs[2]


def test_cache_recompile_solves_nothing(tmp_path, run_khc) -> None:
    cache = tmp_path / "cache"
    args = ["--cache", str(cache), "--precision", "5", "--simulations", "30", "--jobs", "1",
            "--format", "json"]
    code, first, _ = run_khc("compile", str(PAPER12), "-o", str(tmp_path / "a.hpomdp"), *args)
    assert code == 0
    code, second, _ = run_khc("compile", str(PAPER12), "-o", str(tmp_path / "b.hpomdp"), *args)
    assert code == 0
    a, b = json.loads(first), json.loads(second)
    assert a["solved"] > 0 and b["solved"] == 0 and b["cached"] == a["abstract_actions"]
    assert (tmp_path / "a.hpomdp").read_bytes() == (tmp_path / "b.hpomdp").read_bytes()


def test_changing_one_wall_resolves_only_what_changed(tmp_path, run_khc) -> None:
    cache = tmp_path / "cache"
    args = ["--cache", str(cache), "--precision", "5", "--simulations", "30", "--jobs", "1",
            "--format", "json"]
    world = tmp_path / "w.kh"
    base = PAPER12.read_text()
    world.write_text(base.replace('import navigation(sigma = 0.5);',
                                  'import "%s"(sigma = 0.5);' % (ROOT / "stdlib" /
                                                                 "navigation.kh")))
    code, first, err = run_khc("compile", str(world), "-o", str(tmp_path / "a.hpomdp"), *args)
    assert code == 0, err
    # close the doorway between C10 and C9 (inside room R3): only actions near it change
    before = world.read_text()
    world.write_text(before.replace("(C10, C9),", ""))
    assert world.read_text() != before
    code, second, err = run_khc("compile", str(world), "-o", str(tmp_path / "b.hpomdp"), *args)
    assert code == 0, err
    a, b = json.loads(first), json.loads(second)
    assert 0 < b["solved"] < a["abstract_actions"]


def test_artefact_is_a_handful_of_stored_members(compiled_p12) -> None:
    """Arrays packed per level: the members are the manifest, the bottom, each SST level and,
    for a level with abstract actions, its index and its pack -- not one per abstract action
    -- and every one is stored, so that a reader slices the file."""
    h, good = compiled_p12
    with zipfile.ZipFile(good) as z:
        infos = z.infolist()
    names = [i.filename for i in infos]
    assert names[0] == "manifest.json" and names[1:] == sorted(names[1:])
    with_actions = sorted({a.level for a in h.actions})
    assert set(names) == {"manifest.json", "bottom.json", "bottom.bin",
                          *(f"levels/{d}.json" for d in range(h.sst.depth + 1)),
                          *(f"levels/{d}.actions.json" for d in with_actions),
                          *(f"levels/{d}.aa.bin" for d in with_actions)}
    assert len(names) == 3 + h.sst.depth + 1 + 2 * len(with_actions) < len(h.actions)
    assert all(i.compress_type == zipfile.ZIP_STORED for i in infos)


def test_loading_reads_no_abstract_action_until_one_is_used(compiled_p12) -> None:
    h, good = compiled_p12
    loaded = khc.load(good)
    assert loaded.actions.loaded == 0
    assert [loaded.models[d].actions for d in range(1, h.sst.depth)] == \
        [h.models[d].actions for d in range(1, h.sst.depth)]
    policy = khc.plan(loaded, "C12", start="C1")
    rng = np.random.default_rng(0)
    bottom = loaded.bottom.model
    state = bottom.states.index("C1")
    for _ in range(3):
        a = bottom.actions.index(policy.act())
        state = int(rng.choice(bottom.n_states, p=np.asarray(bottom.T[a][[state]].todense()
                                                             ).ravel()))
        policy.observe(int(rng.choice(bottom.n_observations,
                                      p=np.asarray(bottom.Z[a][[state]].todense()).ravel())))
    # a request runs one abstract action per level above the bottom, not all of them
    assert 0 < loaded.actions.loaded < len(h.actions)


def test_load_round_trips(compiled_p12) -> None:
    """compile -> write -> load gives the same hierarchy: bottom POMDP, levels, every abstract
    action's local POMDP and policy, and the same plans."""
    h, out = compiled_p12
    loaded = khc.load(out)
    assert [a.name for a in loaded.actions] == [a.name for a in h.actions]
    for x, y in zip(loaded.actions, h.actions):
        assert np.array_equal(x.alphas, y.alphas) and x.counts == y.counts
        assert np.array_equal(x.alpha_actions, y.alpha_actions)
        for which in ("T", "Z", "R"):
            assert np.array_equal(x.local.model.stack(which), y.local.model.stack(which))
        assert (x.local.model.states, x.local.model.actions, x.local.model.observations) == \
            (y.local.model.states, y.local.model.actions, y.local.model.observations)
        for f in ("states", "actions", "observations", "goal"):
            assert np.array_equal(getattr(x.local, f), getattr(y.local, f))
        assert (x.source, x.target, x.level, x.key, x.mean_steps, x.lower, x.upper,
                x.status) == (y.source, y.target, y.level, y.key, y.mean_steps, y.lower,
                              y.upper, y.status)
    a, b = loaded.bottom, h.bottom
    assert (a.model.states, a.model.actions, a.model.observations) == \
        (b.model.states, b.model.actions, b.model.observations)
    for which in ("T", "Z", "R"):
        for m1, m2 in zip(getattr(a.model, which), getattr(b.model, which)):
            assert type(m1) is type(m2) and (abs(m1 - m2)).max() == 0
    assert np.array_equal(a.nonexec, b.nonexec) and np.array_equal(a.state_values,
                                                                   b.state_values)
    assert a.values == b.values and a.variables == b.variables
    for x, y in zip(loaded.sst.levels, h.sst.levels):
        assert x.names == y.names and np.array_equal(x.parent, y.parent)
        assert all(np.array_equal(p, q) for p, q in zip(x.neighbours, y.neighbours))
    for d in range(1, h.sst.depth):
        assert (loaded.models[d].T[0] != h.models[d].T[0]).nnz == 0
        assert np.array_equal(loaded.models[d].steps, h.models[d].steps)
    p1, p2 = khc.plan(loaded, "C12", start="C1"), khc.plan(h, "C12", start="C1")
    for x, y in zip(p1.policies, p2.policies):
        assert x.name == y.name and np.array_equal(x.alphas, y.alphas)
    assert p1.act() == p2.act()


# ---- damaged artefacts ----------------------------------------------------------------------
def _reseal(data: bytes) -> bytes:
    """``data`` with its whole-file sha256 made to match again: what a writer with a bug, or a
    careful forger, would leave, so that the checks inside the file are what a test meets."""
    data = bytearray(data)
    assert data[-64 - len(artefact.SEAL):-64] == artefact.SEAL
    data[-64:] = hashlib.sha256(data[:-64 - len(artefact.SEAL)]).hexdigest().encode()
    return bytes(data)


def _rezip(src: Path, dst: Path, edit) -> None:
    with zipfile.ZipFile(src) as z:
        items = [(i, z.read(i.filename)) for i in z.infolist()]
    with zipfile.ZipFile(dst, "w") as z:
        for info, data in edit(items):
            z.writestr(info, data)
        z.comment = artefact.SEAL + b"0" * 64
    dst.write_bytes(_reseal(dst.read_bytes()))


def _manifest_edit(change):
    def edit(items):
        out = []
        for info, data in items:
            if info.filename == "manifest.json":
                m = json.loads(data)
                change(m)
                data = json.dumps(m).encode()
            out.append((info, data))
        return out
    return edit


def _repack(src: Path, dst: Path, edit) -> None:
    """Rewrite an artefact with ``edit(members)`` applied and its checksums made consistent
    again (what a careful forger would do: only the limits catch it)."""
    with zipfile.ZipFile(src) as z:
        members = {i.filename: z.read(i.filename) for i in z.infolist()}
    manifest = json.loads(members.pop("manifest.json"))
    del manifest["members"]
    edit(members)
    dst.write_bytes(artefact.to_bytes(members, manifest))


def _member_start(path: Path, name: str) -> int:
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(name)
    raw = path.read_bytes()
    n, m = int.from_bytes(raw[info.header_offset + 26:info.header_offset + 28], "little"), \
        int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
    return info.header_offset + 30 + n + m


def _flip(path: Path, dst: Path, at: int, *, reseal: bool = True) -> None:
    """One byte of ``path`` flipped into ``dst``, its whole-file digest made to match again
    unless not ``reseal`` (:func:`_reseal`)."""
    data = bytearray(path.read_bytes())
    data[at] ^= 0xFF
    dst.write_bytes(_reseal(data) if reseal else bytes(data))


@pytest.mark.parametrize("damage,reason", [
    ("truncate", "damaged"), ("flip-manifest", "damaged"), ("flip-bottom", "checksum"),
    ("remove", "missing"), ("newer", "newer"), ("foreign", "not a khc"),
    ("deflated", "zip bomb"), ("text", "not a zip"), ("extra", "unexpected member"),
    ("odd-name", "unexpected member"), ("short", "wrong size"),
])
def test_damaged_artefact_is_refused(compiled_p12, tmp_path, run_khc, damage, reason) -> None:
    """Refused when opened (``khc inspect`` reads only the manifest) or, for a member's bytes,
    before the member is used (``khc.load`` reads the bottom and the levels)."""
    _, good = compiled_p12
    bad = tmp_path / "bad.hpomdp"
    data = good.read_bytes()
    if damage == "truncate":
        bad.write_bytes(data[: len(data) // 2])
    elif damage == "flip-manifest":
        _flip(good, bad, _member_start(good, "manifest.json") + 20)
    elif damage == "flip-bottom":
        _flip(good, bad, _member_start(good, "bottom.bin") + 5)
    elif damage == "remove":
        _rezip(good, bad, lambda items: [x for x in items if x[0].filename != "levels/2.json"])
    elif damage == "newer":
        _rezip(good, bad, _manifest_edit(lambda m: m.update(format_version=99)))
    elif damage == "foreign":
        _rezip(good, bad, _manifest_edit(lambda m: m.update(format="something-else")))
    elif damage == "deflated":
        def deflate(items):
            for info, d in items:
                if info.filename == "levels/3.aa.bin":
                    info.compress_type = zipfile.ZIP_DEFLATED
                yield info, d
        _rezip(good, bad, lambda items: list(deflate(items)))
    elif damage == "text":
        bad.write_text("states: 3\n")
    elif damage == "extra":
        _rezip(good, bad, lambda items: items + [(zipfile.ZipInfo("payload.py"), b"x")])
    elif damage == "odd-name":
        _repack(good, bad, lambda members: members.update({"../levels/9.json": b"{}"}))
    elif damage == "short":
        _rezip(good, bad, lambda items: [(i, d[:-1] if i.filename == "levels/1.json" else d)
                                         for i, d in items])
    code, out, err = run_khc("inspect", str(bad))
    if damage == "flip-bottom":
        assert code == 0, err            # inspect reads the manifest, not the bottom
        code, out, err = run_khc("run", str(bad), "--goal", "C12", "--start", "C1")
    assert code == 2, (code, out, err)
    assert reason in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    with pytest.raises(khc.errors.InputError, match=reason):
        khc.load(bad)


def _damage_chunk(good: Path, bad: Path, name: str) -> None:
    """Flip one byte inside abstract action ``name``'s chunk (its policy)."""
    with zipfile.ZipFile(good) as z:
        for info in z.infolist():
            if info.filename.endswith(".actions.json"):
                for s in json.loads(z.read(info))["abstract_actions"]:
                    if s["name"] == name:
                        pack = info.filename.replace(".actions.json", ".aa.bin")
                        at = s["chunk"]["offset"] + s["chunk"]["size"] // 2
    _flip(good, bad, _member_start(good, pack) + at)


def test_damaged_abstract_action_is_refused_when_used(compiled_p12, tmp_path, run_khc) -> None:
    """A damaged byte in one abstract action's chunk: opening does not read it, a run that
    uses it is refused in one line (exit 2) before the chunk is used, --verify finds it."""
    _, good = compiled_p12
    bad = tmp_path / "bad.hpomdp"
    _damage_chunk(good, bad, "B1_to_B2")
    assert run_khc("inspect", str(bad))[0] == 0
    code, _, err = run_khc("inspect", "--verify", str(bad))
    assert code == 2 and "B1_to_B2" in err and "checksum" in err
    assert len(err.strip().splitlines()) == 1
    code, _, err = run_khc("run", str(bad), "--goal", "C12", "--start", "C1")
    assert code == 2, err
    assert "B1_to_B2 fails its checksum" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    # a request that stays in building 1 never needs it
    code, _, err = run_khc("run", str(bad), "--goal", "C2", "--start", "C1")
    assert code == 0, err
    loaded = khc.load(bad)
    k = next(n for n, s in enumerate(loaded.actions.summaries) if s.name == "B1_to_B2")
    with pytest.raises(khc.errors.InputError, match="checksum"):
        loaded.actions[k]
    assert run_khc("inspect", "--verify", str(good))[0] == 0


@pytest.mark.parametrize("edit,reason", [
    ("digest", "not the one the compile solved"), ("source", "not the one the compile solved"),
    ("alphas", "does not fit")])
def test_abstract_action_whose_rebuilt_local_pomdp_differs_is_refused(
        compiled_p12, tmp_path, run_khc, edit, reason) -> None:
    """An abstract action's local POMDP is rebuilt from the level below, not read: an index
    consistent with every checksum whose digest, or whose source node, says otherwise than the
    rebuilt model (a damaged index, or a khc that builds local POMDPs differently), or whose
    policy does not fit the rebuilt model, is refused in one line when the action is used."""
    h, good = compiled_p12
    bad = tmp_path / "other.hpomdp"
    n = h.level_actions(1)[0]

    def change(members):
        doc = json.loads(members["levels/1.actions.json"])
        s = doc["abstract_actions"][0]
        if edit == "digest":
            s["local"] = "0" * 64
        elif edit == "source":
            s["source"], s["target"] = s["target"], s["source"]
        else:
            shape = s["chunk"]["policy"]["alphas"]["shape"]
            shape[:] = [shape[0] * shape[1], 1]              # the same bytes, one column
        members["levels/1.actions.json"] = json.dumps(doc).encode()
    _repack(good, bad, change)
    loaded = khc.load(bad)
    with pytest.raises(khc.errors.InputError, match=reason):
        loaded.actions[n]
    code, _, err = run_khc("inspect", "--verify", str(bad))      # finds it without a run
    assert code == 2 and reason in err and len(err.strip().splitlines()) == 1, err
    if edit != "source":     # (a moved source changes the level's model: the run goes elsewhere)
        code, _, err = run_khc("run", str(bad), "--goal", "C12", "--start", "C1")
        assert code == 2 and reason in err and "Traceback" not in err, err
        assert len(err.strip().splitlines()) == 1
    assert khc.load(good).actions[n].digest == h.actions[n].digest


@pytest.mark.parametrize("version", [1, 2])
def test_older_artefact_asks_for_a_recompile(tmp_path, run_khc, version) -> None:
    """An artefact khc wrote in format 1 (one zip member per array) or 2 (packed, with the
    local POMDPs deflated in the chunks), both in tests/data/artefact, written by earlier khc,
    is refused in one line, exit 2."""
    old = ROOT / "tests" / "data" / "artefact" / f"format{version}_paper12.hpomdp"
    with zipfile.ZipFile(old) as z:
        assert json.loads(z.read("manifest.json"))["format_version"] == version
        assert ("aa/0.alphas.npy" in z.namelist()) == (version == 1)
    for command in (["inspect", str(old)], ["run", str(old), "--goal", "C12", "--start", "C1"]):
        code, _, err = run_khc(*command)
        assert code == 2 and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1
        assert f"older khc (format {version}" in err and "recompile" in err
    with pytest.raises(khc.errors.InputError, match="recompile"):
        khc.load(old)


def test_compile_errors_exit_1_with_diagnostics(tmp_path, run_khc) -> None:
    bad = tmp_path / "bad.kh"
    bad.write_text(PAPER12.read_text().replace("(C1, S1), ", ""))
    code, _, err = run_khc("compile", str(bad), "-o", str(tmp_path / "x.hpomdp"), "--no-cache")
    assert code == 1 and "KH604" in err
    assert not (tmp_path / "x.hpomdp").exists()


@pytest.mark.parametrize("command", ["compile", "pomdp", "asp"])
def test_unwritable_output_is_refused_in_one_line(tmp_path, run_khc, command) -> None:
    code, _, err = run_khc(command, str(PAPER12), "-o", str(tmp_path / "no" / "such" / "x"))
    assert code == 2 and "cannot write" in err and "Traceback" not in err


def test_unknown_solver_is_a_usage_error(tmp_path, run_khc) -> None:
    code, _, err = run_khc("compile", str(PAPER12), "-o", str(tmp_path / "x.hpomdp"),
                           "--solver", "nope")
    assert code == 2 and "unknown solver" in err


def test_options_recorded(compiled_p12) -> None:
    _, out = compiled_p12
    m = artefact.read(out).manifest
    assert m["options"]["simulations"] == 30 and m["options"]["r_plus"] == 100.0
    assert m["options"]["solver"] == Options().solver
    assert m["sources"][0]["path"].endswith("paper12.kh")


def test_written_files_get_ordinary_permissions(tmp_path) -> None:
    """Atomic writes go through a private temporary file; the result is as open() makes it."""
    import os
    import stat

    from khc.fsutil import atomic_write_text

    target = tmp_path / "x.txt"
    atomic_write_text(target, "hello\n")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert target.read_text() == "hello\n"


def test_ancestor_map(paper12) -> None:
    _, sst = paper12
    cells = sst.levels[4].names
    sections = sst.ancestor_map(3)
    assert sst.levels[3].names[sections[cells.index("C3")]] == "S2"
    assert [sst.levels[1].names[b] for b in sst.ancestor_map(1)] == ["B1"] * 8 + ["B2"] * 4
    assert (sst.ancestor_map(4) == np.arange(12)).all()



def test_forked_workers_take_tasks_before_their_warm_up() -> None:
    """A forked worker is handed tasks as soon as it is started; a spawned one only once its
    warm-up (importing numpy, scipy and khc) is done."""
    from concurrent.futures import Future
    from contextlib import ExitStack
    from khc.hierarchy import build

    with ExitStack() as stack:
        solving = build._Solving(stack, 3)
        pending, finished = Future(), Future()
        finished.set_result(True)
        solving.ready = [pending, finished]
        solving.method = "spawn"
        assert solving._workers() == 1
        solving.method = "fork"
        assert solving._workers() == 2


def _section_tasks(sections):
    """The sections' abstract actions as solver tasks, and each one's result solved alone."""
    from khc.hierarchy import build

    locals_, steps, opts = sections
    tasks = [build.solve_task(local, opts, steps, build.content_key(local, opts, steps))
             for local in locals_]
    return tasks, {t[-1]: build.solve_and_simulate(t) for t in tasks}


def _same_results(got: dict, alone: dict) -> None:
    """Every task solved once, each with the result it has alone (but for its time)."""
    assert got.keys() == alone.keys()
    for k, e in got.items():
        assert {f: v for f, v in e.items() if f != "solve_time"} == \
            {f: v for f, v in alone[k].items() if f != "solve_time"}


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_the_parent_and_ready_workers_share_a_level(sections, method) -> None:
    """Once the workers are ready they take tasks from the back of the queue while the parent
    solves from the front; every task is solved once, and its result is the one the parent
    alone computes, with forked and with spawned workers."""
    from concurrent.futures import wait
    from contextlib import ExitStack
    from khc.hierarchy import build

    tasks, alone = _section_tasks(sections)
    got: dict[str, dict] = {}
    with ExitStack() as stack:
        solving = build._Solving(stack, 2)
        solving.method = method
        solving._start()
        wait(solving.ready)
        for t in tasks:
            solving.offer(t, lambda e: got.__setitem__(e["key"], e), 0)
        solving.finish(lambda e: got.__setitem__(e["key"], e))
    assert solving.in_workers > 0
    _same_results(got, alone)


def test_tasks_offered_while_a_level_is_built_reach_the_workers(sections, monkeypatch) -> None:
    """Tasks handed over one by one while the level is still being built: the parent solves
    the first at once (its time decides on the workers), the workers start and take the next
    ones before the build ends, and every task's result is the one the parent alone
    computes."""
    from contextlib import ExitStack
    from khc.hierarchy import build

    tasks, alone = _section_tasks(sections)
    monkeypatch.setitem(build.POOL_WORTH_S, "fork", 0.0)
    monkeypatch.setitem(build.POOL_WORTH_S, "spawn", 0.0)
    got: dict[str, dict] = {}
    with ExitStack() as stack:
        solving = build._Solving(stack, 2)
        handed = 0
        for n, t in enumerate(tasks):
            solving.offer(t, lambda e: got.__setitem__(e["key"], e), len(tasks) - n - 1)
            if n == 0:
                assert solving.solved == 1 and len(got) == 1   # the first, by the parent
            handed = max(handed, len(solving.inflight) + solving.in_workers)
        assert solving.pool is not None and handed > 0        # before the build's end
        assert solving.solved == 1                            # the parent only built
        solving.finish(lambda e: got.__setitem__(e["key"], e))
    assert solving.in_workers > 0 and solving.solved + solving.in_workers == len(tasks)
    _same_results(got, alone)


def test_worker_processes_give_the_same_artefact(tmp_path, run_khc) -> None:
    """A world whose abstract actions are worth workers (2x2x2 at sigma 1.0): with --jobs 2
    some are solved in a worker process, and the artefact is the one --jobs 1 writes."""
    world = tmp_path / "w.kh"
    code, _, err = run_khc("gen", "--config", "2x2x2", "--sigma", "1.0", "--seed", "0", "-o",
                           str(world))
    assert code == 0, err
    outs = []
    for jobs in ("1", "2"):
        out = tmp_path / f"j{jobs}.hpomdp"
        # a time limit no solve reaches: one that stopped where a slow machine got to would
        # make the two artefacts differ for a reason that is not the workers'
        code, stdout, err = run_khc("compile", str(world), "-o", str(out), "--no-cache",
                                    "--jobs", jobs, "--format", "json", "--time-limit", "600")
        assert code == 0, err
        summary = json.loads(stdout)
        assert summary["jobs"] == int(jobs)
        assert (summary["solved_in_workers"] > 0) == (jobs == "2")
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]


@pytest.mark.parametrize("given, expected", [(None, "1"), ("3", "3")])
def test_the_command_keeps_blas_single_threaded_unless_told(given, expected) -> None:
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    out = subprocess.run([sys.executable, "-c", "import os, khc.cli.main; "
                          "print(os.environ['OPENBLAS_NUM_THREADS'])"], env=env, cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    assert out.strip() == expected


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forked workers are Linux-only")
def test_workers_fork_only_when_it_is_safe(monkeypatch) -> None:
    """Forked workers inherit the parent's BLAS: only when it runs one thread, and only from a
    process with no other thread."""
    import threading

    from khc.hierarchy import build

    for k, v in build._WORKER_THREADS.items():
        monkeypatch.setenv(k, v)
    assert build.start_method() == "fork"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    assert build.start_method() == "spawn"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert build.start_method() == "spawn"
    finally:
        stop.set()
        t.join()
    assert build.start_method() == "fork"


# ---- isomorphic abstract actions (khc.hierarchy.canon) ---------------------------------------
# Local POMDPs that are the same problem up to a relabelling of states, actions and observations
# share one solve; the shared policy and simulation counts are mapped back exactly.
def _build():
    from khc.hierarchy import build

    return build


@pytest.fixture(scope="module")
def sections(paper12):
    """Every abstract action between the sections of paper12 (the level above the cells)."""
    bottom, sst = paper12
    opts = Options(**FAST)
    level, below = sst.levels[sst.depth - 1], sst.levels[sst.depth]
    model = bottom_level(bottom)
    children = level.children_of(below)
    out = []
    for i in range(level.size):
        for j in level.neighbours[i]:
            out.append(build_local(model, children[i], set(children[int(j)].tolist()),
                                   below.neighbours, opts.rewards(), opts.discount,
                                   (level.names[i], level.names[int(j)])))
    return out, model.steps, opts


def _steps(local, level_steps):
    return _build()._problem(local, level_steps, None)[1]


def _shuffled(local: LocalPOMDP, rng) -> LocalPOMDP:
    """``local`` with its states, actions and observations renumbered at random within their
    blocks (children, other states, specials; actions, terminate; observations, none/extra)."""
    m = local.model
    nc, n, na, no = local.n_children, len(local.states), len(local.actions), \
        len(local.observations)
    ps = np.concatenate([rng.permutation(nc), nc + rng.permutation(n - nc),
                         np.arange(n, m.n_states)])
    pa = np.concatenate([rng.permutation(na), np.arange(na, m.n_actions)])
    po = np.concatenate([rng.permutation(no), np.arange(no, m.n_observations)])
    T = tuple(np.asarray(m.T[a])[np.ix_(ps, ps)] for a in pa)
    Z = tuple(np.asarray(m.Z[a])[np.ix_(ps, po)] for a in pa)
    R = tuple(np.asarray(m.R[a])[np.ix_(ps, ps)] for a in pa)
    model = POMDP(tuple(m.states[i] for i in ps), tuple(m.actions[i] for i in pa),
                  tuple(m.observations[i] for i in po), T, Z, R, m.discount,
                  np.asarray(m.start)[ps], m.values, None, dict(m.meta))
    inv = np.argsort(ps)
    return LocalPOMDP(model, local.states[ps[:n]], nc, local.actions[pa[:na]],
                      local.observations[po[:no]], np.sort(inv[local.goal]))


def test_a_renumbered_local_pomdp_gets_the_same_key(sections) -> None:
    locals_, steps, opts = sections
    rng = np.random.default_rng(3)
    for local in locals_:
        key = content_key(local, opts, steps, canonical(local, _steps(local, steps)))
        for _ in range(3):
            other = _shuffled(local, rng)
            assert content_key(other, opts, steps,
                               canonical(other, _steps(other, steps))) == key


def test_a_changed_entry_changes_the_key(sections) -> None:
    locals_, steps, opts = sections
    local = locals_[0]
    m = local.model
    T = [np.array(t) for t in m.T]
    row = T[0][0]
    k = int(np.flatnonzero(row)[0])
    row[k] -= 1e-9
    row[-1] += 1e-9                      # still a distribution, one entry moved by 1e-9
    changed = LocalPOMDP(POMDP(m.states, m.actions, m.observations, tuple(T), m.Z, m.R,
                               m.discount, m.start), local.states, local.n_children,
                         local.actions, local.observations, local.goal)
    a = content_key(local, opts, steps, canonical(local, _steps(local, steps)))
    b = content_key(changed, opts, steps, canonical(changed, _steps(changed, steps)))
    assert a != b


def test_a_new_revision_of_the_solver_misses_the_cache(sections, monkeypatch) -> None:
    """Entries solved by a backend whose answers have changed since are not found again."""
    from khc.solvers import get

    locals_, steps, opts = sections
    before = content_key(locals_[0], opts, steps)
    monkeypatch.setattr(type(get(opts.solver)), "revision", get(opts.solver).revision + 1)
    assert content_key(locals_[0], opts, steps) != before


def test_the_relabelling_keeps_the_blocks(sections) -> None:
    locals_, steps, _ = sections
    for local in locals_:
        r = canonical(local, _steps(local, steps))
        m = local.model
        nc, n, na = local.n_children, len(local.states), len(local.actions)
        assert sorted(r.states[:nc]) == list(range(nc))
        assert sorted(r.states[nc:n]) == list(range(nc, n))
        assert list(r.states[n:]) == list(range(n, m.n_states))       # extra, absb_g, absb_ng
        assert list(r.actions[na:]) == list(range(na, m.n_actions))   # terminate
        no = m.n_observations
        assert list(r.observations[no - 2:]) == [no - 2, no - 1]     # none, extra


def test_a_shared_policy_is_exact_for_each_member(sections) -> None:
    """The canonical model's policy, mapped back, has the same value at every belief of the
    original model as the canonical policy at the relabelled belief, and picks the matching
    action; the simulation counts map back to the same local states."""
    locals_, steps, opts = sections
    rng = np.random.default_rng(5)
    local = max(locals_, key=lambda x: x.model.n_states)
    other = _shuffled(local, rng)
    r = canonical(other, _steps(other, steps))
    canon_model = r.model(other.model)
    res = solve(canon_model, "dense", opts.settings(), trusted=True)
    alphas, actions = r.alphas_back(np.asarray(res.policy.alphas),
                                    np.asarray(res.policy.actions))
    beliefs = rng.dirichlet(np.ones(other.model.n_states), size=20)
    canon_beliefs = beliefs[:, r.states]
    v_back = (beliefs @ alphas.T)
    v_canon = (canon_beliefs @ np.asarray(res.policy.alphas).T)
    np.testing.assert_allclose(v_back, v_canon, rtol=0, atol=1e-9)
    k = v_canon.argmax(axis=1)
    assert (actions[k] == r.actions[np.asarray(res.policy.actions)[k]]).all()
    ends = np.arange(1, len(other.states) + 1)
    back = r.states_back(ends)
    assert (back[r.states[:len(ends)]] == ends).all()


def test_isomorphic_abstract_actions_are_solved_once() -> None:
    """paper12's 20 abstract actions are 8 problems; the artefact's policies of two that share
    one are the same vectors, relabelled."""
    h = khc.compile_file(PAPER12, cache_dir=False, **FAST)
    assert h.stats["solved"] == len({a.key for a in h.actions}) < len(h.actions)
    assert h.stats["shared"] == len(h.actions) - h.stats["solved"] and h.stats["cached"] == 0
    exact = {content_key(a.local, h.options, h.models[a.level + 1].steps) for a in h.actions}
    assert len(exact) == len(h.actions)          # no two are equal without relabelling
    by_key: dict[str, list] = {}
    for a in h.actions:
        by_key.setdefault(a.key, []).append(a)
    pairs = [g for g in by_key.values() if len(g) > 1]
    assert pairs
    for a, b in (g[:2] for g in pairs):
        steps = h.models[a.level + 1].steps
        ra, rb = canonical(a.local, _steps(a.local, steps)), canonical(b.local,
                                                                        _steps(b.local, steps))
        np.testing.assert_array_equal(a.alphas[:, ra.states], b.alphas[:, rb.states])
        assert (np.argsort(ra.actions)[a.alpha_actions] ==
                np.argsort(rb.actions)[b.alpha_actions]).all()


# ---- an abstract level holds its outcomes only ----------------------------------------------
def test_abstract_level_gathers_what_its_stacked_matrices_hold(compiled_p12) -> None:
    """An abstract level keeps each abstract action's row from its source, not |A| matrices of
    |S| x |S| (quadratic in the world): its matrices built one at a time are the identity but
    for that row, and gathering rows without them gives exactly what the stacked matrices
    give, each row's entries in column order (the local POMDPs sum them in that order)."""
    from khc.hierarchy.local import _rows

    h, _ = compiled_p12
    for d in range(1, h.sst.depth):
        m = h.models[d]
        n = len(m.states)
        assert m.outcomes is not None and m.outcomes.shape == (len(m.actions), n)
        for a, aa in enumerate(x for x in h.actions if x.level == d):
            t = m.T[a].toarray()
            want = np.eye(n)
            want[aa.source] = aa.row(n, h.options.simulations)
            assert np.array_equal(t, want) and np.array_equal(m.Z[a].toarray(), np.eye(n))
        rng = np.random.default_rng(d)
        for _ in range(5):
            acts = rng.choice(len(m.actions), size=min(3, len(m.actions)), replace=False)
            states = np.sort(rng.choice(n, size=min(4, n), replace=False))
            for which in ("T", "Z"):
                got = m.gather(which, acts, states)
                want = _rows(m.stacked(which), (acts[:, None] * n + states[None, :]).ravel())
                for g, w in zip(got, want):
                    assert np.array_equal(g, w), which
    assert h.models[h.sst.depth].outcomes is None            # the bottom is the bottom POMDP


def test_signatures_are_invariant_and_a_lone_one_is_keyed_as_numbered(compiled_p12) -> None:
    """Abstract actions that share a solve (the same problem under a relabelling) have the
    same signature, so the build never keys apart what it could share; one whose signature is
    alone in its level is keyed as numbered, without a canonical relabelling."""
    from khc.hierarchy.build import _signatures

    h, _ = compiled_p12
    alone_seen = shared_seen = 0
    for d in range(1, h.sst.depth):
        level, below = h.sst.levels[d], h.sst.levels[d + 1]
        sigs = _signatures(level, below, h.models[d + 1], level.children_of(below))
        actions = [h.actions[n] for n in h.level_actions(d)]
        assert len(sigs) == len(actions)
        by_key: dict[str, set] = {}
        for aa, sig in zip(actions, sigs):
            by_key.setdefault(aa.key, set()).add(sig)
        assert all(len(v) == 1 for v in by_key.values())
        shared_seen += sum(len(v) > 0 for k, v in by_key.items()
                           if sum(a.key == k for a in actions) > 1)
        for aa, sig in zip(actions, sigs):
            if sigs.count(sig) == 1:
                alone_seen += 1
                assert aa.key == content_key(aa.local, h.options, h.models[d + 1].steps)
    assert alone_seen and shared_seen


@pytest.mark.parametrize("world", ["paper12", "3x2x2"])
def test_every_abstract_action_is_what_its_digest_says(world, tmp_path) -> None:
    """The build takes an abstract action's digest, numbering and key from an earlier one
    built from the same skeleton and goal, or equal as numbered, without building it again:
    each one's local POMDP, rebuilt, must be what its digest says (a reader refuses it
    otherwise), and its key the one its own problem gets."""
    import khc.cli.main
    from khc.hierarchy.build import local_digest

    if world == "paper12":
        path = PAPER12
    else:
        path = tmp_path / "w.kh"
        assert khc.cli.main.main(["gen", "--config", world, "-o", str(path)]) == 0
    h = khc.compile_file(path, cache_dir=False, **FAST)
    by_key: dict[str, str] = {}
    for aa in h.actions:
        local = aa.local
        steps = h.models[aa.level + 1].steps
        assert local_digest(local, steps) == aa.digest, aa.name
        by_key.setdefault(aa.digest, aa.key)
        assert by_key[aa.digest] == aa.key          # equal problems as numbered: one key
    if world != "paper12":      # a generated world's sections repeat
        assert len({a.digest for a in h.actions}) < len(h.actions)


def test_any_byte_changed_is_refused_before_use(compiled_p12, tmp_path, run_khc) -> None:
    """The artefact ends with the sha256 of every byte before it (its zip comment): flipping
    any one byte of the file — a zip local header, the central directory, a member, the digest
    itself — is refused by the reader before it looks at anything else, and by the commands
    in one line with exit 2."""
    _, good = compiled_p12
    data = bytearray(good.read_bytes())
    bad = tmp_path / "bad.hpomdp"
    seal = len(data) - 64 - len(artefact.SEAL)
    for at in range(len(data)):                  # the reader's first gate, on every byte
        data[at] ^= 0xFF
        if seal <= at < seal + len(artefact.SEAL):
            assert not artefact._sealed(data, "x")     # no digest: refused once parsed
        else:
            with pytest.raises(khc.errors.InputError, match="whole-file sha256"):
                artefact._sealed(data, "x")
        data[at] ^= 0xFF
    assert artefact._sealed(data, "x")
    for at in range(0, len(data), max(1, len(data) // 300)):    # the whole reader, from files
        _flip(good, bad, at, reseal=False)
        with pytest.raises(khc.errors.InputError):
            artefact.read(bad)
    rng = np.random.default_rng(0)
    for at in [13, 28, len(data) - 1, len(data) - 70, *rng.integers(len(data), size=4)]:
        _flip(good, bad, int(at), reseal=False)
        for command in (["inspect", str(bad)], ["run", str(bad), "--goal", "C12", "--start",
                                                "C1"]):
            code, _, err = run_khc(*command)
            assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    artefact.read(good)


def test_artefact_does_not_depend_on_where_it_was_built(tmp_path, run_khc) -> None:
    """The world's sources are recorded by name (the world relative to its folder, khc's own
    modules as ``stdlib:NAME``) with their sha256: the same world compiled from two folders,
    named relatively or absolutely, gives the same bytes, with no path of the builder's."""
    outs = []
    for where, name in (("a", "paper12.kh"), ("b/c", None)):
        folder = tmp_path / where
        folder.mkdir(parents=True)
        (folder / "paper12.kh").write_bytes(PAPER12.read_bytes())
        world = name or str(folder / "paper12.kh")
        out = tmp_path / f"{where.replace('/', '_')}.hpomdp"
        code, _, err = run_khc("compile", world, "-o", str(out), "--no-cache",
                               *[f"--{k.replace('_', '-')}={v}" for k, v in FAST.items()],
                               cwd=folder)
        assert code == 0, err
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    with zipfile.ZipFile(tmp_path / "a.hpomdp") as z:
        m = json.loads(z.read("manifest.json"))
        text = b"".join(z.read(n) for n in z.namelist() if n.endswith(".json"))
    assert [s["path"] for s in m["sources"]] == ["paper12.kh", "stdlib:navigation"]
    assert str(tmp_path).encode() not in text and str(ROOT).encode() not in text


@pytest.mark.parametrize("change,reason", [
    (lambda m: m.update(run="import os"), "unknown field 'run'"),
    (lambda m: m["options"].update(shell="rm -rf /"), "unknown option 'shell'"),
    (lambda m: m["options"].update(simulations="100"), "option simulations is str"),
    (lambda m: m["options"].update(simulations=True), "option simulations is bool"),
    (lambda m: m["options"].update(discount=[0.9]), "option discount is list"),
    (lambda m: m.update(sources=["/etc/passwd"]), "a source is not a path and a sha256"),
    (lambda m: m.update(levels={"0": {}}), "levels is not a list"),
    (lambda m: m["levels"][1].update(depth=7), "level 1 is not described as level 1"),
    (lambda m: m["levels"][1].update(states=-3), "level 1's states is not an integer"),
    (lambda m: m["levels"][2].update(code="x"), "unknown field 'code' in level 2"),
    (lambda m: m["bottom"].pop("states"), "bottom is not"),
    (lambda m: m.update(hierarchy_variable=None), "hierarchy_variable is not a string"),
    (lambda m: m.update(members=[]), "members is not an object"),
])
def test_hostile_manifest_is_refused(compiled_p12, tmp_path, run_khc, change, reason) -> None:
    """A manifest that passes every checksum (resealed) but holds an unknown field, an unknown
    option, or a value of the wrong type is refused by name when opened, in one line (exit 2)."""
    _, good = compiled_p12
    bad = tmp_path / "hostile.hpomdp"
    _rezip(good, bad, _manifest_edit(change))
    code, _, err = run_khc("inspect", str(bad))
    assert code == 2 and reason in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1
    with pytest.raises(khc.errors.InputError, match="manifest"):
        khc.load(bad)


def test_a_killed_writes_temporary_file_is_removed_by_the_next_write(tmp_path) -> None:
    """A SIGKILL mid-write leaves ``.NAME.khc-HOST-PID-XXXX.tmp``; the next write of the same
    target removes it once its process is gone, and leaves a live process's, another target's
    and another host's alone."""
    import os
    import subprocess
    import sys

    from khc import fsutil

    target = tmp_path / "w.hpomdp"
    prefix = fsutil._temp_prefix(str(target))
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead_pid = int(dead.stdout)                       # exited: its pid names no process
    stale = tmp_path / f"{prefix}{dead_pid}-abcd1234.tmp"
    live = tmp_path / f"{prefix}{os.getppid()}-efgh5678.tmp"
    other_target = tmp_path / f"{fsutil._temp_prefix(str(tmp_path / 'v.hpomdp'))}{dead_pid}-x.tmp"
    other_host = tmp_path / f".w.hpomdp.khc-elsewhere-{dead_pid}-y.tmp"
    for f in (stale, live, other_target, other_host):
        f.write_bytes(b"half")
    fsutil.atomic_write_bytes(target, b"whole")
    assert target.read_bytes() == b"whole"
    assert not stale.exists()
    assert live.exists() and other_target.exists() and other_host.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        p.name for p in (target, live, other_target, other_host))
