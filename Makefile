# Two entry points: `make demo` (the main job) and `make test` (the suite). Both build .venv themselves;
# torch is pinned to the CPU wheel and installed before transformers so no CUDA build is pulled in.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# Test processes (pytest-xdist): two keep both cores of a 2-core machine busy through the suite's many
# single-threaded stretches (simulation, planning, compiling); `make test TEST_WORKERS=0` runs it in one.
TEST_WORKERS ?= 2

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

.PHONY: install install-hf install-dev demo test test-fast lint docs
install: $(BIN)/python
	$(BIN)/pip install -q -e .

# The demo's random-init encoder uses HF's tokenizer and image processor (transformers, no weights).
install-hf: $(BIN)/python
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[hf]'

install-dev: $(BIN)/python $(CLIENT_VENV)/bin/python
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[hf,dev]'

# What a robot's computer holds to talk to `jaxnav serve`: the client's three packages and nothing else
# (tests/client checks that jaxnav.client runs there, without JAX).
CLIENT_VENV ?= .venv-client
$(CLIENT_VENV)/bin/python:
	$(PY) -m venv $(CLIENT_VENV)
	$(CLIENT_VENV)/bin/pip install -q numpy 'websockets>=13' 'msgpack>=1.0'

demo: install-hf
	$(BIN)/jaxnav demo

test: install-dev
	$(BIN)/ruff check jaxnav tests experiments tools
	$(MAKE) docs
	$(BIN)/python -m pytest -n $(TEST_WORKERS)

# The docs site in build/site: the results pages generated from experiments/results/, then mkdocs with
# warnings as errors (a broken link or API reference fails it).
docs: install-dev
	$(BIN)/python tools/docs_pages.py
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

# The fast lane while developing: the suite without the tests marked slow.
test-fast: install-dev
	$(BIN)/ruff check jaxnav tests experiments tools
	$(BIN)/python -m pytest -n $(TEST_WORKERS) -m "not slow"

lint: install-dev
	$(BIN)/ruff check jaxnav tests experiments tools
