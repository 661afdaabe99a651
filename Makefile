# The two commands of README: `make run` (the main job) and `make test` (the tests). Each first
# sets up .venv as README's "Set up" says, where it is missing or older than the sources
# (pyproject.toml, khc/, grammar/, stdlib/): a fresh clone needs nothing else typed.

PYTHON ?= python3
VENV := .venv
# pytest's options for `make test` (.ci/run passes -q)
PYTEST_ARGS ?=
SOURCES := pyproject.toml $(shell find khc grammar stdlib -type f ! -name '*.py[co]' \
	! -path '*/__pycache__/*' 2>/dev/null)

.PHONY: run test

run: $(VENV)/.installed
	$(VENV)/bin/khc compile examples/paper12.kh -o paper12.hpomdp
	$(VENV)/bin/khc run paper12.hpomdp --goal C12 --start C1

test: $(VENV)/.installed
	$(VENV)/bin/python -m pytest $(PYTEST_ARGS)

$(VENV)/.installed: $(SOURCES)
	@test -x $(VENV)/bin/python || { echo "setting up $(VENV) (python3 -m venv, pip install '.[test]')"; \
		$(PYTHON) -m venv $(VENV); }
	$(VENV)/bin/pip install '.[test]'
	@touch $@
