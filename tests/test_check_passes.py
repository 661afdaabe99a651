"""The checker's pass list: one module per pass under khc/check/passes/, each exporting the
function its module is named after, each listed once in checker.PASSES or GROUNDED_PASSES."""

from __future__ import annotations

import importlib
import pkgutil

import khc.check.passes
from khc.check import checker


def test_every_pass_module_is_listed_once() -> None:
    modules = sorted(m.name for m in pkgutil.iter_modules(khc.check.passes.__path__))
    listed = [f.__module__.rsplit(".", 1)[1] for f in (*checker.PASSES, *checker.GROUNDED_PASSES)]
    assert sorted(listed) == modules
    for name in modules:
        module = importlib.import_module(f"khc.check.passes.{name}")
        fn = getattr(module, name)
        assert fn.__module__ == module.__name__ and fn.__doc__, name
        assert module.__doc__ and "Reads:" in module.__doc__ and "Writes:" in module.__doc__, name


def test_cascades_run_last() -> None:
    """Dropping what a syntax error may have caused needs every other pass's diagnostics."""
    assert checker.PASSES[-1].__name__ == "cascades"
    assert checker.PASSES[0].__name__ == "declarations"
