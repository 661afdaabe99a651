"""Benchmark: how soon after the last change ``khc lsp`` has diagnostics, for paper12 and a
10,000-cell world (``khc gen --config 10k``).

    python bench/bench_lsp.py [--repeat 3] [--config 10k]

The server runs as a subprocess (``python -m khc lsp``), driven by pygls's client over stdio.
For each file, measured from the moment the ``didChange`` is sent:

- typo: one keystroke (an incremental change) that puts an unknown value in a pair; the time
  until the push that reports it (the checker finds it, so nothing is grounded);
- fix: the keystroke that takes the typo out again; the time until the first push (the checker's
  diagnostics, published before grounding) and until the full diagnostics (a pull request,
  answered once grounding and weighing are done for that text);
- burst: 50 keystrokes sent back to back (typo, fix, typo, ..., fix); the time from the last
  one until the full diagnostics;
- hover after a burst: another such burst, then a hover request at once; the time until its
  answer (the server answers requests while it catches up).

For reference, ``lint_file`` itself on the same text, in this process ("lint_file alone"): the
server cannot be faster than that for the full diagnostics. Targets (docs/editors.md): 10k world within 2 s of the last change, paper12 within 100 ms.
Needs pygls (``pip install 'khc[lsp]'``).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


async def _bench(files: dict[str, Path], repeat: int) -> dict[str, dict[str, list[float]]]:
    from lsprotocol import types as T
    from pygls.lsp.client import BaseLanguageClient

    client = BaseLanguageClient("bench-lsp", "1")
    pushes: list[tuple[float, str, int | None, list]] = []
    arrived = asyncio.Event()

    @client.feature(T.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS)
    def _on_push(params: T.PublishDiagnosticsParams) -> None:
        pushes.append((time.perf_counter(), params.uri, params.version, params.diagnostics))
        arrived.set()

    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    await client.start_io(sys.executable, "-m", "khc", "lsp", env=env)
    await client.initialize_async(T.InitializeParams(capabilities=T.ClientCapabilities(),
                                                     root_uri=ROOT.as_uri()))
    client.initialized(T.InitializedParams())

    async def wait_push(uri: str, version: int, since: float, pred) -> float:
        while True:
            for t, u, v, diags in pushes:
                if u == uri and v == version and t >= since and pred(diags):
                    return t - since
            arrived.clear()
            await asyncio.wait_for(arrived.wait(), 120)

    async def pull(uri: str):
        return await client.text_document_diagnostic_async(T.DocumentDiagnosticParams(
            T.TextDocumentIdentifier(uri=uri)))

    results: dict[str, dict[str, list[float]]] = {}
    for label, path in files.items():
        uri = path.resolve().as_uri()
        good = path.read_text(encoding="utf-8")
        at = good.index("(C1, ") + 2  # the typo: an 'x' typed in "(C1, " makes "(Cx1, "
        line = good.count("\n", 0, at)
        pos = T.Position(line, at - (good.rfind("\n", 0, at) + 1))
        version = 1
        client.text_document_did_open(T.DidOpenTextDocumentParams(
            T.TextDocumentItem(uri=uri, language_id="kh", version=version, text=good)))
        report = await pull(uri)
        assert not report.items, [d.message for d in report.items]

        def edit(typo: bool) -> float:
            """One keystroke, as editors send it (an incremental change)."""
            nonlocal version
            version += 1
            end = T.Position(pos.line, pos.character + (0 if typo else 1))
            client.text_document_did_change(T.DidChangeTextDocumentParams(
                T.VersionedTextDocumentIdentifier(uri=uri, version=version),
                [T.TextDocumentContentChangePartial(range=T.Range(pos, end),
                                                    text="x" if typo else "")]))
            return time.perf_counter()

        r = results[label] = {"typo": [], "fix (first push)": [], "fix (full)": [],
                              "burst of 50 (full)": [], "hover after a burst": []}
        for _ in range(repeat):
            t0 = edit(True)
            r["typo"].append(await wait_push(uri, version, t0, lambda ds: len(ds) > 0))
            t0 = edit(False)
            report = await pull(uri)
            r["fix (full)"].append(time.perf_counter() - t0)
            assert not report.items
            r["fix (first push)"].append(await wait_push(uri, version, t0, lambda ds: True))
            for i in range(49):  # typo, fix, typo, ... back to back; the 50th is the fix
                edit(i % 2 == 0)
            t0 = edit(False)
            report = await pull(uri)
            r["burst of 50 (full)"].append(time.perf_counter() - t0)
            assert not report.items
            # another burst, and a hover at once: how soon the server answers a request while
            # it catches up (tests/lsp/test_edits.py checks that it answers, not how soon)
            for i in range(50):
                edit(i % 2 == 0)
            t0 = time.perf_counter()
            await client.text_document_hover_async(T.HoverParams(
                text_document=T.TextDocumentIdentifier(uri=uri), position=pos))
            r["hover after a burst"].append(time.perf_counter() - t0)
            assert not (await pull(uri)).items
        client.text_document_did_close(T.DidCloseTextDocumentParams(
            T.TextDocumentIdentifier(uri=uri)))
    await client.shutdown_async(None)
    client.exit(None)
    await client.stop()
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--config", default="10k", help="khc gen preset for the large world")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / f"world_{args.config}.kh"
        subprocess.run([sys.executable, "-m", "khc", "gen", "--config", args.config, "-o",
                        str(big)], check=True, cwd=ROOT,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
        paper = Path(tmp) / "paper12.kh"  # a copy: the benchmark never touches examples/
        paper.write_text((ROOT / "examples" / "paper12.kh").read_text(encoding="utf-8"))
        # the copy imports navigation from the stdlib, as the original does
        files = {"paper12": paper, f"gen {args.config}": big}
        results = asyncio.run(_bench(files, args.repeat))
        from khc.pipeline import lint_file

        for label, path in files.items():  # the baseline: lint_file itself, in this process
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                lint_file(path)
                times.append(time.perf_counter() - t0)
            results[label]["lint_file alone"] = times
    print(f"khc lsp latency, seconds from the last didChange (median of {args.repeat}; "
          f"min-max), on {os.cpu_count()} CPUs")
    width = max(len(k) for r in results.values() for k in r)
    for label, r in results.items():
        print(f"{label}:")
        for k, xs in r.items():
            print(f"  {k:<{width}}  {statistics.median(xs):7.3f}  "
                  f"({min(xs):.3f}-{max(xs):.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
