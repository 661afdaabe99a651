"""Benchmark: the HTML trace viewer's page size and its cost in a browser, by world size
(docs/show.md, "The trace viewer (HTML)").

    python bench/bench_viewer.py [--worlds paper12,3x3x3,10k] [--repeat 3] [--out DIR]

For each world (``paper12`` is examples/paper12.kh, any other name a ``khc gen --config``
preset): ``khc compile`` (with khc's cache of solved abstract actions), ``khc run`` from its
first state to its last (``--seed 1 --trace``), then ``khc show WORLD.kh --trace ... -o run.html``
(its wall time, in a fresh process). The page is then opened ``--repeat`` times in Debian's
headless Chromium (the browser test's start-up, tests/test_show_html.py): the script's own time
from its first line to the drawn first step (``data-draw-ms``, which the page records), and
the script's time to show each step in turn through the slider's ``input`` event (the DOM
updates; the repaint after them is not counted). Prints one row per world: cells, steps, page
bytes, ``khc show`` seconds, and the medians.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

PER_STEP = """
const s = document.getElementById('step'), n = Number(s.max), t0 = performance.now();
for (let k = 0; k <= n; k++) { s.value = k; s.dispatchEvent(new Event('input')); }
return (performance.now() - t0) / (n + 1);
"""


def khc(*args: str) -> float:
    """Run ``python -m khc ARGS`` from this checkout; its wall time."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "khc", *args], check=True, env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return time.perf_counter() - t


def khc_api():
    sys.path.insert(0, str(ROOT))
    import khc as api

    return api


def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    for arg in ("--headless=new", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1280,900", f"--user-data-dir={tempfile.mkdtemp()}"):
        options.add_argument(arg)
    if os.geteuid() == 0:
        options.add_argument("--no-sandbox")
    return webdriver.Chrome(options=options,
                            service=Service(shutil.which("chromedriver") or
                                            "/usr/lib/chromium/chromedriver"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worlds", default="paper12,3x3x3,10k")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, help="where the worlds, traces and pages go "
                    "(default: a temporary folder)")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="khc-bench-viewer-"))
    out.mkdir(parents=True, exist_ok=True)
    driver = browser()
    print(f"{'world':>8} {'cells':>6} {'steps':>6} {'page KB':>8} {'show s':>7} "
          f"{'open ms':>8} {'ms/step':>8}")
    try:
        for name in args.worlds.split(","):
            kh = out / f"{name}.kh"
            if name == "paper12":
                shutil.copy(ROOT / "examples" / "paper12.kh", kh)
            else:
                khc("gen", "--config", name, "-o", str(kh))
            art, trace, page = out / f"{name}.hpomdp", out / f"{name}.jsonl", out / f"{name}.html"
            khc("compile", str(kh), "-o", str(art))
            states = khc_api().load(art).bottom.model.states
            cells = len(states)
            khc("run", str(art), "--goal", states[-1], "--start", states[0], "--seed", "1",
                "--trace", str(trace))
            wall = khc("show", str(kh), "--trace", str(trace), "-o", str(page))
            steps = sum(1 for line in trace.read_text().splitlines() if '"outcome"' not in line)
            opened, per = [], []
            for _ in range(args.repeat):
                driver.get(page.resolve().as_uri())
                opened.append(float(driver.execute_script(
                    "return document.body.dataset.drawMs")))
                per.append(driver.execute_script(PER_STEP))
            print(f"{name:>8} {cells:>6} {steps:>6} {page.stat().st_size / 1024:>8.0f} "
                  f"{wall:>7.2f} {statistics.median(opened):>8.0f} "
                  f"{statistics.median(per):>8.2f}", flush=True)
    finally:
        driver.quit()
    return 0


if __name__ == "__main__":
    sys.exit(main())
