"""The Neovim set-ups of docs/editors.md, run as written in a headless Neovim.

Each Lua block marked ``<!-- nvim-setup: X.Y -->`` in the doc is taken from the doc itself (so
the doc and this test cannot drift) and run as ``nvim --headless -u init.lua world.kh`` where
the installed Neovim (``nvim`` on the PATH, or ``$KHC_TEST_NVIM``) is at least X.Y. The one
change made to the block is the documented absolute-path fallback: ``cmd = { "khc", "lsp" }``
becomes this interpreter running ``-m khc lsp`` (with this checkout on PYTHONPATH). Appended
after it, a few lines of Lua that are not part of the set-up wait for the buffer's diagnostics
(``vim.diagnostic.get``), write them with the buffer's filetype and attached clients to a JSON
file and quit. The world has one error (an unknown value in a pair); what arrives must be
exactly what ``lint_file`` reports: same lines, columns and codes, from source ``khc``.

Neovim's own config, data and state folders point into the test's temporary folder, so no
user configuration or plugin takes part. The waits are generous (the machines that run this
are loaded) and nothing is asserted about time.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from khc.pipeline import lint_file

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "editors.md"
_BLOCK = re.compile(r"<!-- nvim-setup: (\d+)\.(\d+)\b[^>]*-->\n```lua\n(.*?)```", re.S)
_COMMAND = '{ "khc", "lsp" }'
#: how long Neovim waits for the diagnostics before it reports none (milliseconds)
WAIT_MS = 120_000

# Not part of any set-up: report what the buffer got, then quit (Lua that runs on 0.7 and later).
_REPORT = r"""
local file, out = vim.env.KHC_TEST_FILE, vim.env.KHC_TEST_OUT
local deadline = vim.loop.now() + tonumber(vim.env.KHC_TEST_WAIT_MS)
local function clients_of(buf)
  local names = {}
  local found = vim.lsp.get_clients and vim.lsp.get_clients({ bufnr = buf })
    or vim.lsp.buf_get_clients(buf)
  for _, c in pairs(found) do table.insert(names, c.name) end
  return names
end
local function report(reason)
  local buf = vim.fn.bufnr(file)
  local items = {}
  for _, d in ipairs(vim.diagnostic.get(buf)) do
    local lsp = d.user_data and d.user_data.lsp or {}
    table.insert(items, { lnum = d.lnum, col = d.col, message = d.message,
      source = d.source or vim.NIL, code = d.code or lsp.code or vim.NIL })
  end
  local f = assert(io.open(out, "w"))
  f:write(vim.fn.json_encode({ reason = reason, filetype = vim.bo[buf].filetype,
    clients = clients_of(buf), diagnostics = items }))
  f:close()
  vim.cmd("qa!")
end
local timer = vim.loop.new_timer()
timer:start(200, 200, vim.schedule_wrap(function()
  if #vim.diagnostic.get(vim.fn.bufnr(file)) > 0 then
    timer:stop()
    report("diagnostics")
  elseif vim.loop.now() > deadline then
    timer:stop()
    report("timeout")
  end
end))
"""


def setups() -> dict[tuple[int, int], str]:
    """The doc's marked set-ups: minimum Neovim (major, minor) → the Lua block."""
    found = {(int(a), int(b)): code for a, b, code in _BLOCK.findall(DOC.read_text())}
    assert found, f"no <!-- nvim-setup: X.Y --> Lua block in {DOC}"
    return found


def _nvim() -> tuple[str | None, tuple[int, ...]]:
    nvim = shutil.which(os.environ.get("KHC_TEST_NVIM", "nvim"))
    if nvim is None:
        return None, ()
    try:
        head = subprocess.run([nvim, "--version"], capture_output=True, text=True,
                              timeout=60).stdout.splitlines()[0]
    except (OSError, subprocess.SubprocessError, IndexError):
        return None, ()
    m = re.search(r"v(\d+)\.(\d+)\.(\d+)", head)
    return (nvim, tuple(int(x) for x in m.groups())) if m else (None, ())


NVIM, VERSION = _nvim()


def _lua_list(items: list[str]) -> str:
    return "{ " + ", ".join(json.dumps(x) for x in items) + " }"  # JSON strings are Lua's


def run_setup(block: str, tmp_path: Path, world: Path, wait_ms: int = WAIT_MS) -> dict:
    """Run ``block`` (with the absolute command) in a headless Neovim on ``world``."""
    assert block.count(_COMMAND) == 1, f"the set-up names its command {_COMMAND} once"
    init = tmp_path / "init.lua"
    init.write_text(block.replace(_COMMAND, _lua_list([sys.executable, "-m", "khc", "lsp"]))
                    + _REPORT)
    out = tmp_path / "report.json"
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    for var in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_STATE_HOME"):
        env[var] = str(tmp_path / var.lower())
    env.update(KHC_TEST_FILE=str(world), KHC_TEST_OUT=str(out), KHC_TEST_WAIT_MS=str(wait_ms))
    proc = subprocess.run([NVIM, "--headless", "-i", "NONE", "-u", str(init), str(world)],
                          cwd=world.parent, env=env, stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=wait_ms / 1000 + 120)
    assert out.exists(), f"Neovim wrote no report (exit {proc.returncode}):\n" \
        f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    return json.loads(out.read_text())


@pytest.fixture
def world(tmp_path) -> Path:
    text = (ROOT / "examples" / "paper12.kh").read_text()
    assert "(C12, C11)" in text
    path = tmp_path / "world" / "typo.kh"
    path.parent.mkdir()
    path.write_text(text.replace("(C12, C11)", "(C12, C13)"))  # C13: no such value
    return path


def _skip_unless(need: tuple[int, int]) -> None:
    if NVIM is None:
        pytest.skip("Neovim is not installed (no nvim on the PATH, nor $KHC_TEST_NVIM)")
    if VERSION[:2] < need:
        pytest.skip(f"this set-up needs Neovim {need[0]}.{need[1]} or later; "
                    f"{NVIM} is {'.'.join(map(str, VERSION))}")


@pytest.mark.parametrize("need", sorted(setups()), ids=lambda v: f"nvim-{v[0]}.{v[1]}")
def test_the_documented_setup_gets_khcs_diagnostics(need, tmp_path, world):
    _skip_unless(need)
    got = run_setup(setups()[need], tmp_path, world)
    assert got["filetype"] == "kh"
    assert got["clients"] == ["khc"], got
    assert got["reason"] == "diagnostics", got
    expected = sorted((d.span.line - 1, d.span.column - 1, d.code) for d in lint_file(world))
    assert [code for *_, code in expected] == ["KH105"]
    arrived = sorted((d["lnum"], d["col"], d["code"]) for d in got["diagnostics"])
    assert arrived == expected
    assert {d["source"] for d in got["diagnostics"]} == {"khc"}
    assert "'C13' is not a value of any sort" in got["diagnostics"][0]["message"]


def test_the_filetype_autocommand_instead_of_vim_filetype_add(tmp_path, world):
    """The doc's version-independent alternative to ``do_filetype_lua`` + ``vim.filetype.add``,
    put in their place in the 0.7 set-up."""
    _skip_unless((0, 7))
    autocmd = re.search(r"<!-- nvim-filetype -->\n```lua\n(.*?)```", DOC.read_text(), re.S)
    assert autocmd, f"no <!-- nvim-filetype --> Lua block in {DOC}"
    lines = setups()[(0, 7)].splitlines(keepends=True)
    replaced = [x for x in lines if x.startswith(("vim.g.do_filetype_lua", "vim.filetype.add"))]
    assert len(replaced) == 2
    block = autocmd.group(1) + "".join(x for x in lines if x not in replaced)
    got = run_setup(block, tmp_path, world)
    assert (got["filetype"], got["clients"], got["reason"]) == ("kh", ["khc"], "diagnostics")
    assert [d["code"] for d in got["diagnostics"]] == ["KH105"]


def test_on_07_vim_filetype_add_alone_starts_nothing(tmp_path, world):
    """Why the 0.7 set-up sets ``vim.g.do_filetype_lua``: without it ``vim.filetype.add`` is
    ignored there, the buffer gets no filetype and no server starts (and nothing says so)."""
    if NVIM is None or VERSION[:2] != (0, 7):
        pytest.skip("shows a Neovim 0.7 behaviour; "
                    + ("no Neovim is installed" if NVIM is None
                       else f"{NVIM} is {'.'.join(map(str, VERSION))}"))
    block = setups()[(0, 7)]
    line = next(x for x in block.splitlines() if x.startswith("vim.g.do_filetype_lua = 1"))
    got = run_setup(block.replace(line + "\n", ""), tmp_path, world, wait_ms=3000)
    assert got == {"reason": "timeout", "filetype": "", "clients": [], "diagnostics": []}
