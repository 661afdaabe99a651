"""``khc --version`` and ``khc --help`` start without importing any subcommand's module (and so
without numpy or scipy), and ``--help`` still lists every subcommand with the help its module
gives it."""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from khc.cli.main import SUBCOMMANDS, build_parser

ROOT = Path(__file__).resolve().parent.parent

HEAVY = ("numpy", "scipy", "numba", "lark", "clingo")


@pytest.mark.parametrize("flag", ["--version", "--help"])
def test_version_and_help_import_no_subcommand(flag) -> None:
    code = (
        "import json, sys\n"
        "from khc.cli.main import main\n"
        "try:\n"
        f"    main([{flag!r}])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(json.dumps(sorted(m for m in sys.modules\n"
        "                        if m.split('.')[0] in " + repr(HEAVY) + "\n"
        "                        or m.startswith('khc.cli.') and m != 'khc.cli.main')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=300).stdout
    lines = out.strip().splitlines()
    assert json.loads(lines[-1]) == []
    if flag == "--version":
        assert lines[0].startswith("khc ")


def test_help_lists_every_subcommand_with_its_modules_help(capsys) -> None:
    with pytest.raises(SystemExit):
        build_parser(["--help"]).parse_args(["--help"])
    text = capsys.readouterr().out
    for name, module, help_text in SUBCOMMANDS:
        # the placeholder's help is the one the module registers
        sub = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(module).register(sub)
        registered = {a.dest: a.help for a in sub._choices_actions}
        assert registered[name] == help_text, name
        assert f"    {name:<10}{help_text}" in text


def test_a_named_subcommand_is_registered_in_full() -> None:
    args = build_parser(["lint", "x.kh"]).parse_args(["lint", "x.kh"])
    assert callable(args.run)
