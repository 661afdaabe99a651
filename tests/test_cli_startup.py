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


def test_inspect_reads_an_artefact_without_scipy(tmp_path) -> None:
    """``khc inspect`` opens the artefact and checks its manifest (its options against
    :class:`khc.hierarchy.options.Options`) without importing the builder or scipy: what
    keeps it at a fraction of a second whatever the world's size."""
    import khc
    from khc.hierarchy import artefact

    art = tmp_path / "p12.hpomdp"
    world = ROOT / "examples" / "paper12.kh"
    artefact.write(khc.compile_file(world, cache_dir=False, simulations=10), art, [str(world)])
    code = (
        "import json, sys\n"
        "from khc.cli.main import main\n"
        f"assert main(['inspect', {str(art)!r}]) == 0\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'\n"
        "                        or m == 'khc.hierarchy.build')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=300).stdout
    assert json.loads(out.strip().splitlines()[-1]) == []
