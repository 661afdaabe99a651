"""The HTML trace viewer (khc/show/html.py and its template), checked in a real browser.

The browser tests start Debian's headless Chromium through its chromedriver with Selenium (no
browser download: the driver and the binary are the installed ones), load the written page
from file://, and compare what the page drew (SVG elements, their attributes, the panel's
text) with the scene it was given, step by step, through the slider, the keyboard and the
play button. They skip, saying why, where selenium, chromium or chromedriver is missing;
`.ci/run` installs the browser.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import time
from pathlib import Path

import pytest

from khc.show.html import SceneError, check_scene, render, sparse_belief

DARKEST = "rgb(128,0,38)"      # the heat map's colour for a step's largest belief
WHITE = "#ffffff"              # a cell of zero belief


# --- a small fixed scene: a 3x2 grid, a wall, two regions, two episodes ------------------

def small_scene() -> dict:
    names = ["A", "B", "C", "D", "E", "F"]
    cells = [{"name": n, "x": i % 3, "y": i // 3, "path": ["R2" if i % 3 == 2 else "R1"]}
             for i, n in enumerate(names)]

    def step(k, action, obs, state, belief, control, likely):
        i = sorted(belief)
        return {"step": k, "action": action, "observation": obs, "state": state,
                "likely": likely, "control": control,
                "most_likely": {"1": cells[likely]["path"][0], "2": names[likely]},
                "belief": {"i": i, "p": [belief[j] for j in i]}}

    return {
        "title": "small", "subtitle": "a fixed scene for the viewer's tests",
        "form": "grid", "width": 3, "height": 2, "cells": cells,
        "walls": [[1, 1, 2, 1]],                      # between B (above) and E
        "edges": [],
        "outlines": [{"level": 1, "name": "R1 | R2", "segments": [[2, 0, 2, 2]]}],
        "episodes": [
            {"episode": 0, "start": "A", "goal": "F", "outcome": "success", "failure": None,
             "steps": [
                 step(0, None, None, 0, {0: 0.5, 3: 0.5}, [], 0),
                 step(1, "right", "B", 1, {1: 0.8, 4: 0.2}, ["LP1:R2", "R1_to_R2"], 1),
                 step(2, "right", "F", 2, {5: 0.6, 2: 0.3, 1: 0.1}, ["LP1:R2", "R1_to_R2"], 5),
                 step(3, "down", "F", 5, {5: 1.0}, ["LP2:F"], 5),
             ]},
            {"episode": 1, "start": "D", "goal": "C", "outcome": "failure",
             "failure": "step_bound",
             "steps": [
                 step(0, None, None, 3, {3: 1.0}, [], 3),
                 step(1, "up", "A", 0, {0: 0.9, 1: 0.1}, ["LP1:R2"], 0),
             ]},
        ],
    }


def graph_scene() -> dict:
    s = small_scene()
    s["form"] = "graph"
    s["walls"], s["outlines"] = [], []
    s["edges"] = [[0, 1], [1, 2], [2, 5], [0, 3], [3, 4], [4, 5]]
    return s


# --- no browser needed ---------------------------------------------------------------

def test_sparse_belief_drops_zeros_and_rounds():
    b = sparse_belief([0.0, 0.123456, 0.876544, 5e-5])
    assert b == {"i": [1, 2], "p": [0.1235, 0.8765]}
    assert sparse_belief([0.0, 0.0]) == {"i": [], "p": []}
    # the floor is a share of the largest: a uniform belief over many cells is all written
    flat = sparse_belief([1 / 50_000] * 50_000)
    assert flat["i"] == list(range(50_000)) and set(flat["p"]) == {2e-5}


@pytest.mark.parametrize("break_it, words", [
    (lambda s: s.pop("cells"), "no 'cells'"),
    (lambda s: s.update(form="hex"), "not 'grid' or 'graph'"),
    (lambda s: s["episodes"][0]["steps"][1].update(state=6), "state 6 is not a cell index"),
    (lambda s: s["episodes"][0]["steps"][1]["belief"]["p"].append(0.1), "differ in length"),
    (lambda s: s["episodes"][0]["steps"][1]["belief"].update(i=[1, 9]), "out of range"),
    (lambda s: s["episodes"][0]["steps"][1]["belief"].update(p=[1.5, 0.2]), "outside [0, 1]"),
    (lambda s: s["episodes"][1].update(steps=[]), "has no steps"),
    (lambda s: s.update(edges=[[0, 7]]), "out of range"),
])
def test_check_scene_refuses_what_cannot_be_drawn(break_it, words):
    s = small_scene()
    break_it(s)
    with pytest.raises(SceneError, match=re.escape(words)):
        check_scene(s)


def test_page_is_self_contained():
    page = render(small_scene())
    # nothing is fetched: no external script, stylesheet, image or font
    assert not re.search(r"""<(script|link|img)[^>]+(src|href)=""", page)
    assert "http://" not in page.replace('xmlns="http://www.w3.org/2000/svg"', "") \
        .replace('"http://www.w3.org/2000/svg"', "")
    assert "https://" not in page
    # the scene inside reads back as it was given
    m = re.search(r'<script type="application/json" id="scene">(.*?)</script>', page, re.S)
    assert json.loads(m.group(1)) == small_scene()


def test_scene_text_cannot_end_the_script():
    s = small_scene()
    s["cells"][2]["name"] = "C</script><b>x"
    s["title"] = "<b>t</b>"
    page = render(s)
    assert "</script><b>" not in page
    assert "<b>t</b>" not in page


# --- the browser -----------------------------------------------------------------------

def _missing(reason: str):
    """Skip saying why; fail instead where KHC_REQUIRE_BROWSER is set (.ci/run sets it once
    it has installed the browser, so the test cannot quietly stop running there)."""
    if os.environ.get("KHC_REQUIRE_BROWSER"):
        pytest.fail(f"KHC_REQUIRE_BROWSER is set but {reason}")
    pytest.skip(reason)


def _find_browser() -> tuple[str, str]:
    """The Chromium binary and its chromedriver, or skip saying which is missing."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        _missing("selenium is not installed (it is in khc's `test` extra: "
                 "pip install '.[test]')")
    binary = os.environ.get("KHC_CHROMIUM") or next(
        (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome"))
         if p), None)
    driver = os.environ.get("KHC_CHROMEDRIVER") or shutil.which("chromedriver")
    missing = [name for name, path in (("chromium", binary), ("chromedriver", driver))
               if not path]
    if missing:
        _missing(f"no {' and no '.join(missing)} on PATH (Debian: apt-get install chromium "
                    "chromium-driver; or set KHC_CHROMIUM / KHC_CHROMEDRIVER)")
    return binary, driver


@pytest.fixture(scope="module")
def browser():
    binary, driver_path = _find_browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="khc-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for arg in ("--headless=new", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1280,900", f"--user-data-dir={profile}",
                "--no-first-run", "--disable-extensions"):
        options.add_argument(arg)
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        options.add_argument("--no-sandbox")       # Chromium refuses to run as root otherwise
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    # an explicit chromedriver: Selenium Manager would otherwise try to download one
    driver = webdriver.Chrome(options=options, service=Service(driver_path))
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def open_page(driver, path: Path) -> None:
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get_log("browser")                      # drop what earlier pages logged
    driver.get(path.resolve().as_uri())
    WebDriverWait(driver, 20).until(
        lambda d: d.execute_script("return document.body.dataset.ready === 'true'")
        or _errors(d))
    assert not _errors(driver), _errors(driver)


def open_scene(driver, scene: dict, page: Path) -> None:
    """Write ``scene``'s page (:func:`render`) to ``page`` and open it."""
    page.write_text(render(scene), encoding="utf-8")
    open_page(driver, page)


def _errors(driver) -> list[str]:
    return [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]


# everything a step shows, read in one round trip
DRAWN = """
const cell = [...document.querySelectorAll('#cells > *')];
const truth = document.getElementById('truth'), likely = document.getElementById('likely');
const t = document.querySelector('.cell.true');
const panel = id => document.querySelector('aside dd#' + id).textContent;
return {
  step: Number(document.body.dataset.step), slider: Number(document.getElementById('step').value),
  label: document.getElementById('step-label').textContent,
  action: panel('action'), observation: panel('observation'), state: panel('state'),
  likelyText: panel('most-likely'),
  control: [...document.querySelectorAll('#control li')].map(li => li.textContent),
  beliefTop: [...document.querySelectorAll('#belief-top li')].map(li => li.textContent),
  truth: [Number(truth.getAttribute('cx')), Number(truth.getAttribute('cy')),
          truth.getAttribute('visibility')],
  likely: [Number(likely.getAttribute('cx')), Number(likely.getAttribute('cy')),
           likely.getAttribute('visibility')],
  trueCell: t ? t.dataset.name : null,
  names: cell.map(c => c.dataset.name), tags: cell.map(c => c.tagName),
  centres: cell.map(c => c.tagName === 'rect'
      ? [Number(c.getAttribute('x')) + Number(c.getAttribute('width')) / 2,
         Number(c.getAttribute('y')) + Number(c.getAttribute('height')) / 2]
      : [Number(c.getAttribute('cx')), Number(c.getAttribute('cy'))]),
  belief: cell.map(c => Number(c.dataset.belief)), fill: cell.map(c => c.getAttribute('fill')),
  tips: cell.map(c => c.querySelector('title').textContent),
  groups: cell.map(c => c.dataset.group || null),
  walls: document.querySelectorAll('#walls line').length,
  outlines: document.querySelectorAll('#outlines path').length,
  edges: document.querySelectorAll('#edges line').length,
  trail: document.getElementById('trail').getAttribute('points'),
  play: document.getElementById('play').textContent,
  max: Number(document.getElementById('step').max),
};
"""


def drawn(driver) -> dict:
    return driver.execute_script(DRAWN)


def set_slider(driver, k: int) -> None:
    """Move the slider as a user's drag does: a new value, then an `input` event."""
    driver.execute_script(
        "const s = document.getElementById('step'); s.value = arguments[0];"
        "s.dispatchEvent(new Event('input', {bubbles: true}));", k)


def check_step(d: dict, scene: dict, episode: int, k: int) -> None:
    """What the page shows is step ``k`` of ``episode`` in ``scene``."""
    s = scene["episodes"][episode]["steps"][k]
    names = [c["name"] for c in scene["cells"]]
    assert d["step"] == d["slider"] == k
    assert d["label"].startswith(f"step {s['step']} of ")
    assert d["action"] == (s["action"] if s["action"] is not None else "— (start)")
    assert d["observation"] == (s["observation"] if s["observation"] is not None else "—")
    assert d["control"] == (s["control"] or ["—"])
    assert d["likelyText"] == " › ".join(
        s["most_likely"][lv] for lv in sorted(s["most_likely"], key=int))
    # the true-state marker sits on the true state's cell, which alone is outlined
    assert d["state"] == names[s["state"]]
    assert d["trueCell"] == names[s["state"]]
    assert d["truth"] == [*d["centres"][s["state"]], "visible"]
    assert d["likely"] == [*d["centres"][s["likely"]], "visible"]
    # the heat map: each cell's belief as the step has it, the largest darkest, zeros white
    want = [0.0] * len(names)
    for i, p in zip(s["belief"]["i"], s["belief"]["p"]):
        want[i] = p
    assert d["belief"] == pytest.approx(want)
    top = max(want)
    for i, p in enumerate(want):
        if p == top:
            assert d["fill"][i] == DARKEST, (names[i], d["fill"][i])
        elif p == 0:
            assert d["fill"][i] == WHITE, (names[i], d["fill"][i])
            assert "belief" not in d["tips"][i]
        else:
            assert d["fill"][i] not in (WHITE, DARKEST)
            assert f"belief {p:.3g}" in d["tips"][i]
    best = max(range(len(want)), key=lambda i: want[i])
    assert d["beliefTop"][0] == f"{names[best]}{want[best]:.3f}"
    # the true path so far, one point per step with a known state
    assert len(d["trail"].split()) == k + 1


@pytest.mark.browser
def test_slider_shows_each_step(browser, tmp_path):
    scene = small_scene()
    open_scene(browser, scene, tmp_path / "small.html")
    d = drawn(browser)
    # the map: one SVG rect per cell, in the state order, named; the wall and the outline
    assert d["tags"] == ["rect"] * 6
    assert d["names"] == [c["name"] for c in scene["cells"]]
    assert d["centres"] == [[(c["x"] + 0.5) * 40, (c["y"] + 0.5) * 40] for c in scene["cells"]]
    assert (d["walls"], d["outlines"], d["edges"]) == (1, 1, 0)
    assert d["tips"][2].startswith("C — R2")
    assert d["max"] == 3
    check_step(d, scene, 0, 0)
    for k in (2, 1, 3, 0):
        set_slider(browser, k)
        check_step(drawn(browser), scene, 0, k)
    assert not _errors(browser)


@pytest.mark.browser
def test_keyboard_and_buttons_step(browser, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    scene = small_scene()
    open_scene(browser, scene, tmp_path / "small.html")
    body = browser.find_element(By.TAG_NAME, "body")
    body.send_keys(Keys.ARROW_RIGHT)
    check_step(drawn(browser), scene, 0, 1)
    body.send_keys(Keys.END)
    check_step(drawn(browser), scene, 0, 3)
    body.send_keys(Keys.ARROW_RIGHT)                # past the end: stays
    check_step(drawn(browser), scene, 0, 3)
    body.send_keys(Keys.HOME)
    check_step(drawn(browser), scene, 0, 0)
    # on the focused slider an arrow moves one step, not two
    slider = browser.find_element(By.ID, "step")
    slider.send_keys(Keys.ARROW_RIGHT)
    check_step(drawn(browser), scene, 0, 1)
    slider.send_keys(Keys.ARROW_RIGHT)
    check_step(drawn(browser), scene, 0, 2)
    browser.find_element(By.ID, "prev").click()
    check_step(drawn(browser), scene, 0, 1)
    browser.find_element(By.ID, "last").click()
    check_step(drawn(browser), scene, 0, 3)
    # the second episode, from the selector
    from selenium.webdriver.support.ui import Select
    Select(browser.find_element(By.ID, "episode")).select_by_index(1)
    d = drawn(browser)
    assert d["max"] == 1
    check_step(d, scene, 1, 0)
    assert browser.find_element(By.ID, "outcome").text == "failure (step_bound)"
    browser.find_element(By.ID, "next").click()
    check_step(drawn(browser), scene, 1, 1)
    assert not _errors(browser)


@pytest.mark.browser
def test_play_advances_to_the_end_and_pause_stops(browser, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select, WebDriverWait

    scene = small_scene()
    open_scene(browser, scene, tmp_path / "small.html")
    Select(browser.find_element(By.ID, "speed")).select_by_value("20")
    # every step the page shows, in order, recorded in the page (polling could miss some)
    browser.execute_script(
        "window.seen = []; new MutationObserver(() => window.seen.push("
        "Number(document.body.dataset.step))).observe(document.body, "
        "{attributes: true, attributeFilter: ['data-step']});")
    play = browser.find_element(By.ID, "play")
    play.click()
    WebDriverWait(browser, 20, poll_frequency=0.05).until(
        lambda b: drawn(b)["step"] == 3 and "play" in drawn(b)["play"])
    check_step(drawn(browser), scene, 0, 3)
    assert browser.execute_script("return window.seen") == [1, 2, 3]   # each step, then stop
    # play at the end starts again from the first step; pause holds the step shown
    Select(browser.find_element(By.ID, "speed")).select_by_value("0.5")
    play.click()
    check_step(drawn(browser), scene, 0, 0)
    assert "pause" in play.text and play.get_attribute("aria-pressed") == "true"
    play.click()
    assert "play" in play.text
    held = drawn(browser)["step"]
    time.sleep(0.3)
    assert drawn(browser)["step"] == held
    # space toggles play on the page
    from selenium.webdriver.common.keys import Keys
    Select(browser.find_element(By.ID, "speed")).select_by_value("20")
    browser.find_element(By.TAG_NAME, "body").send_keys(Keys.SPACE)
    WebDriverWait(browser, 20, poll_frequency=0.01).until(lambda d: drawn(d)["step"] == 3)
    assert not _errors(browser)


@pytest.mark.browser
def test_graph_form_and_escaped_names(browser, tmp_path):
    scene = graph_scene()
    scene["cells"][2]["name"] = "C</script><b>x"
    open_scene(browser, scene, tmp_path / "graph.html")
    d = drawn(browser)
    assert d["tags"] == ["circle"] * 6
    assert (d["walls"], d["outlines"], d["edges"]) == (0, 0, 6)
    assert d["names"][2] == "C</script><b>x"           # drawn as text, not markup
    set_slider(browser, 2)
    d = drawn(browser)
    check_step(d, scene, 0, 2)
    assert d["state"] == "C</script><b>x"
    assert d["truth"][:2] != d["likely"][:2]            # the belief is wrong at this step
    assert not _errors(browser)


# --- real runs: khc compile, khc run --trace, the page of the trace ----------------------

ROOT = Path(__file__).resolve().parent.parent
PAPER12 = ROOT / "examples" / "paper12.kh"


@pytest.fixture(scope="module")
def p12_runs(compiled_artefact, tmp_path_factory):
    """paper12 compiled, and three traces of it: one run from C1, one from C1 believed
    anywhere (--belief uniform), three episodes from random starts (one of them arrives
    elsewhere with seed 3)."""
    from khc.cli.main import main

    _, artefact = compiled_artefact(PAPER12)
    d = tmp_path_factory.mktemp("p12-traces")
    one, uniform, three = d / "one.jsonl", d / "uniform.jsonl", d / "three.jsonl"
    for out, extra in ((one, []), (uniform, ["--belief", "uniform"])):
        assert main(["run", str(artefact), "--goal", "C12", "--start", "C1", "--seed", "1",
                     "--trace", str(out), *extra]) == 0
    assert main(["run", str(artefact), "--goal", "C12", "--episodes", "3", "--seed", "3",
                 "--trace", str(three), "--format", "json"]) == 0
    return artefact, one, three, uniform


def _trace_rows(path: Path) -> list[list[dict]]:
    """The trace's step lines per episode, read as plain JSON (not through khc.show.trace)."""
    episodes: dict[int, list[dict]] = {}
    for line in path.read_text().splitlines():
        row = json.loads(line)
        episodes.setdefault(row["episode"], [])
        if "outcome" not in row:
            episodes[row["episode"]].append(row)
        else:
            episodes[row["episode"]].insert(0, row)      # the outcome first, then the steps
    return [episodes[e] for e in sorted(episodes)]


def _viewer(world: Path, trace: Path, out: Path, *options: str) -> Path:
    """``khc show WORLD --trace TRACE -o OUT``, in this process."""
    from khc.cli.main import main

    assert main(["show", str(world), "--trace", str(trace), "-o", str(out), *options]) == 0
    return out


def check_run_step(d: dict, outcome: dict, row: dict | None, belief: str = "known") -> None:
    """The page shows this trace line (``row``; ``None``: the start, before any step, from
    the start ``belief`` the run had)."""
    if row is None:
        assert d["step"] == 0 and d["action"] == "— (start)"
        assert d["state"] == d["trueCell"] == outcome["start"]
        if belief == "known":      # all the belief on the start
            assert [n for n, p in zip(d["names"], d["belief"]) if p > 0] == [outcome["start"]]
        else:                      # the same everywhere, every cell drawn darkest
            assert d["belief"] == pytest.approx([1 / len(d["names"])] * len(d["names"]),
                                                rel=1e-3)
            assert set(d["fill"]) == {DARKEST}
        return
    assert d["label"].startswith(f"step {row['step']} of {outcome['steps']}")
    assert (d["action"], d["observation"]) == (row["action"], row["observation"])
    assert d["state"] == d["trueCell"] == row["state"]
    assert d["truth"] == [*d["centres"][d["names"].index(row["state"])], "visible"]
    assert d["control"] == row["control"]
    levels = [row["most_likely"][k] for k in sorted(row["most_likely"], key=int)]
    assert d["likelyText"] == " › ".join(levels)
    # the replayed belief's largest cell is the run's own most likely bottom state, and it is
    # drawn darkest; the belief written sums to one (to its rounding)
    best = max(range(len(d["belief"])), key=lambda i: d["belief"][i])
    assert d["names"][best] == levels[-1]
    assert d["fill"][best] == DARKEST
    assert d["likely"] == [*d["centres"][best], "visible"]
    assert sum(d["belief"]) == pytest.approx(1.0, abs=2e-3)


@pytest.mark.browser
@pytest.mark.parametrize("world, belief", [("kh", "known"), ("hpomdp", "known"),
                                           ("kh", "uniform")])
def test_a_paper12_run_step_by_step(browser, p12_runs, tmp_path, world, belief):
    artefact, one, _, uniform = p12_runs
    trace = one if belief == "known" else uniform
    page = _viewer(PAPER12 if world == "kh" else artefact, trace, tmp_path / "run.html",
                   "--belief", belief)
    open_page(browser, page)
    d = drawn(browser)
    assert d["tags"] == ["rect"] * 12
    assert sorted(d["names"]) == sorted(f"C{i}" for i in range(1, 13))
    # the hierarchy's outlines: buildings, rooms, sections
    assert d["outlines"] == 3
    (outcome, *rows), = _trace_rows(trace)
    assert d["max"] == len(rows)
    check_run_step(d, outcome, None, belief)
    for k, row in enumerate(rows, start=1):
        set_slider(browser, k)
        check_run_step(drawn(browser), outcome, row)
    # the same steps again by playing from the start
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select, WebDriverWait

    set_slider(browser, 0)
    Select(browser.find_element(By.ID, "speed")).select_by_value("20")
    browser.find_element(By.ID, "play").click()
    WebDriverWait(browser, 20, poll_frequency=0.02).until(
        lambda b: drawn(b)["step"] == len(rows))
    check_run_step(drawn(browser), outcome, rows[-1])
    assert not _errors(browser)


@pytest.mark.browser
def test_a_trace_of_several_episodes(browser, p12_runs, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    artefact, _, three, _ = p12_runs
    page = _viewer(artefact, three, tmp_path / "three.html")
    open_page(browser, page)
    episodes = _trace_rows(three)
    choose = Select(browser.find_element(By.ID, "episode"))
    assert [o.text for o in choose.options] == [
        f"episode {e[0]['episode']} ({e[0]['outcome']})" for e in episodes]
    for e, (outcome, *rows) in enumerate(episodes):
        choose.select_by_index(e)
        d = drawn(browser)
        assert d["max"] == len(rows)
        check_run_step(d, outcome, None)
        set_slider(browser, len(rows))
        check_run_step(drawn(browser), outcome, rows[-1])
        want = outcome["outcome"] + (f" ({outcome['failure']})" if outcome["failure"] else "")
        assert browser.find_element(By.ID, "outcome").text == want
    assert not _errors(browser)


@pytest.mark.browser
def test_the_page_opens_at_the_episode_asked_for(browser, p12_runs, tmp_path):
    artefact, _, three, _ = p12_runs
    page = _viewer(artefact, three, tmp_path / "three.html", "--episode", "2")
    open_page(browser, page)
    outcome, *rows = _trace_rows(three)[2]
    d = drawn(browser)
    assert d["max"] == len(rows)
    check_run_step(d, outcome, None)
    assert browser.execute_script("return document.getElementById('episode').value") == "2"


def test_cli_refusals(p12_runs, run_khc, tmp_path):
    artefact, one, three, _ = p12_runs
    out = tmp_path / "x.html"
    lines = one.read_text().splitlines()
    row = json.loads(lines[1])
    row["most_likely"]["4"] = "C3"                        # not what this world's belief says
    lines[1] = json.dumps(row)
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join(lines) + "\n")
    for argv, words in [
        ([], "give --trace"),
        (["--trace", str(three), "--episode", "7"], "no episode 7 in the trace"),
        (["--trace", str(three), "--steps", "1"], "shows every step"),
        (["--trace", str(bad)], f"{bad}:2: the replayed belief's most likely node at level 4"),
    ]:
        code, _, err = run_khc("show", str(artefact), "-o", str(out), *argv)
        assert code == 2, err
        assert words in err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert not out.exists()


#: a corridor A1 A2 A3, and B1 B2 that no pair joins to it: B1 and B2 are cut off
CUT_WORLD = """world viewer_cut;

import navigation(sigma = 0.5);

values cell = {A1, A2, A3, B1, B2};
abstract Left, Right;

pairs is_at_right = {(A2, A1), (A3, A2), (B2, B1)};
pairs is_in = {(A1, Left), (A2, Left), (A3, Left), (B1, Right), (B2, Right)};
"""


@pytest.mark.browser
def test_a_world_cut_in_two_and_a_world_drawn_as_a_graph(browser, compiled_artefact,
                                                         run_khc, tmp_path):
    """The cut cells hatched (and only they), and carry's states as discs joined by its
    most likely moves, each step as its trace says."""
    world = tmp_path / "viewer_cut.kh"
    world.write_text(CUT_WORLD)
    for kh, goal, start, form in [(world, "A3", "A1", "grid"),
                                  (ROOT / "examples" / "carry.kh", "robot_loc=C3,holding=box",
                                   "robot_loc=C1,holding=nothing", "graph")]:
        if form == "graph":
            pytest.importorskip("networkx", reason="the graph form's layout needs networkx "
                                "(pip install 'khc[show]')")
        _, artefact = compiled_artefact(kh)
        trace, page = tmp_path / f"{kh.stem}.jsonl", tmp_path / f"{kh.stem}.html"
        code, _, err = run_khc("run", str(artefact), "--goal", goal, "--start", start,
                               "--seed", "1", "--trace", str(trace))
        assert code == 0, err
        _viewer(kh, trace, page)
        open_page(browser, page)
        d = drawn(browser)
        (outcome, *rows), = _trace_rows(trace)
        cut = browser.execute_script(
            "return [...document.querySelectorAll('#cut .cut-mark')].map(m => m.dataset.name)"
            ".concat(['|'], [...document.querySelectorAll('#cells .cut')]"
            ".map(c => c.dataset.name))")
        legend = browser.execute_script("return document.getElementById('cut-legend').hidden")
        notes = browser.execute_script(
            "return [...document.querySelectorAll('header .note')].map(n => n.textContent)")
        if form == "grid":
            assert d["tags"] == ["rect"] * 5
            assert cut == ["B1", "B2", "|", "B1", "B2"] and legend is False
            # the check's warning, located, under the title
            assert len(notes) == 1 and re.match(r".*viewer_cut\.kh:\d+:\d+: warning\[KH804\]",
                                                notes[0])
        else:
            assert d["tags"] == ["circle"] * 5 and d["edges"] > 0
            assert cut == ["|"] and legend is True and notes == []
            # each disc's edge names its top-level node, the first of its tooltip's path
            assert d["groups"] == [t.split(" — ")[1].split(" › ")[0].split("\n")[0]
                                   for t in d["tips"]]
            assert set(d["groups"]) == {"West-nothing", "East-nothing", "West-box",
                                        "East-box"}
        for k, row in enumerate(rows, start=1):
            set_slider(browser, k)
            check_run_step(drawn(browser), outcome, row)
        assert not _errors(browser)


def test_walls_and_outlines_lie_on_the_grid_lines(tmp_path):
    """paper12 without the pair (C5, C2): its wall is the line between C2 (column 1) and C5
    (column 2); the hierarchy's lines are drawn once each, at their coarsest level."""
    from khc.show import html
    from khc.show.layout import layout

    world = tmp_path / "walled.kh"
    world.write_text(PAPER12.read_text().replace("(C5, C2), ", ""))
    lay = layout(world)
    assert html._wall_segments(lay) == [[2, 0, 2, 1]]
    outlines = {o["level"]: o["segments"] for o in html._outlines(lay)}
    # the outer edge (2 rows x 6 columns: 16 unit lines) and B1 | B2 at level 1
    assert len(outlines[1]) == 16 + 2 and [4.0, 0.0, 4.0, 1.0] in outlines[1]
    segs = [tuple(s) for lv in outlines.values() for s in lv]
    assert len(segs) == len(set(segs))


@pytest.mark.browser
def test_a_step_whose_true_state_is_not_known(browser, tmp_path):
    """An external environment need not say its state: the ring is hidden, the panel says so,
    and the path so far leaves the step out."""
    scene = small_scene()
    scene["episodes"][0]["steps"][2]["state"] = None
    open_scene(browser, scene, tmp_path / "unknown.html")
    set_slider(browser, 2)
    d = drawn(browser)
    assert d["state"] == "not known" and d["trueCell"] is None
    assert d["truth"][2] == "hidden" and d["likely"][2] == "visible"
    assert len(d["trail"].split()) == 2
    set_slider(browser, 3)
    d = drawn(browser)
    assert d["trueCell"] == "F" and d["truth"][2] == "visible"
    assert len(d["trail"].split()) == 3
    assert not _errors(browser)
