# Set-up-and-go targets. Each one creates .venv first if needed (see README.md).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The CPU build of torch that lies on this machine's disk; an unpinned torch pulls a CUDA build.
TORCH ?= torch==2.13.0

.PHONY: setup demo test lint docs docs-serve bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH)"
	$(PY) -m pip install --quiet -e ".[dev,ray,video]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/ove6d demo

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check .

# The documentation site (mkdocs.yml, docs/) into site/; warnings (broken links, missing
# references) are errors.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet

docs-serve: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs serve

bench: $(STAMP)
	$(PY) -m ove6d.apps.render_throughput

clean:
	rm -rf $(VENV) outputs site .pytest_cache
