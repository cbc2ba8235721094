# perimeter: two commands after cloning: `make demo` and `make test`.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export AMENT_PREFIX_PATH := $(abspath $(VENV))

.PHONY: install demo test test-all bench clean

install: $(STAMP)

$(STAMP): requirements.txt src/perimeter_nodes/setup.py
	@command -v $(PYTHON) >/dev/null || { echo "need $(PYTHON) (Python 3.11)"; exit 1; }
	@$(PYTHON) -c 'import ensurepip' 2>/dev/null || { apt-get update -qq && apt-get install -y -qq python3.11-venv; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -r requirements.txt
	$(BIN)/pip install -q --no-deps -e src/perimeter_nodes
	touch $(STAMP)

demo: install
	$(BIN)/perimeter replay bags/demo_room.mcap --out out/demo --force

test: install
	$(BIN)/python -m pytest -q tests

test-all: install
	$(BIN)/python -m pytest -q -m "slow or not slow" tests

bench: install
	$(BIN)/python benchmarks/replay_bench.py
	$(BIN)/python benchmarks/perimeter_bench.py

clean:
	rm -rf out ros2_ws/build ros2_ws/install ros2_ws/log
