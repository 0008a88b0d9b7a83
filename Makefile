# Two entry points: `make demo` (the main job) and `make test` (the suite). Both build .venv themselves;
# torch is pinned to the CPU wheel and installed before transformers so no CUDA build is pulled in.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# What a robot's computer holds (the client's packages only), and a robot's Python over Debian's ROS 1.
CLIENT_VENV ?= .venv-client
ROBOT_VENV ?= .venv-robot
# Test processes (pytest-xdist): three on a 2-core machine, so that while one waits on a subprocess or
# a single-threaded stretch (simulation, planning, compiling) the other two keep both cores busy;
# `make test TEST_WORKERS=0` runs it in one.
TEST_WORKERS ?= 3

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

.PHONY: install install-hf install-dev install-ros demo test test-fast lint docs
install: $(BIN)/python
	$(BIN)/pip install -q -e .

# The demo's random-init encoder uses HF's tokenizer and image processor (transformers, no weights).
install-hf: $(BIN)/python
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[hf]'

install-dev: $(BIN)/python $(CLIENT_VENV)/bin/python $(ROBOT_VENV)/bin/python
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[hf,dev]'

# What a robot's computer holds to talk to `jaxnav serve`: the client's three packages and nothing else
# (tests/client checks that jaxnav.client runs there, without JAX).
$(CLIENT_VENV)/bin/python:
	$(PY) -m venv $(CLIENT_VENV)
	$(CLIENT_VENV)/bin/pip install -q numpy 'websockets>=13' 'msgpack>=1.0'

# A robot's Python for the live ROS test (tests/serve/test_ros_bridge.py): Debian's ROS 1 (a real master,
# rospy and the message packages, for the system Python) and a venv over it holding the client's packages.
ROS_PACKAGES := ros-core python3-rospy python3-std-msgs python3-sensor-msgs python3-geometry-msgs \
	python3-nav-msgs python3-move-base-msgs python3-venv
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
install-ros:
	@dpkg -s $(ROS_PACKAGES) >/dev/null 2>&1 || { $(SUDO) apt-get update -q && \
		DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -q $(ROS_PACKAGES); }

$(ROBOT_VENV)/bin/python:
	$(MAKE) install-ros
	/usr/bin/python3 -m venv --system-site-packages $(ROBOT_VENV)
	$(ROBOT_VENV)/bin/pip install -q numpy 'websockets>=13' 'msgpack>=1.0'

demo: install-hf
	$(BIN)/jaxnav demo

test: install-dev
	$(BIN)/ruff check jaxnav tests experiments tools
	$(MAKE) docs
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --durations=25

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
