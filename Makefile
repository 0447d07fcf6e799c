# Two entry points for a fresh machine: `make demo` and `make test`.
# Both bootstrap what they need and are idempotent.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export PYTHONUNBUFFERED := 1

.PHONY: demo test test-fast lint bench eval results clean-venv system-deps

system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  echo "installing libusb-1.0-0 (needed by open3d)"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi; \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq libusb-1.0-0; \
	fi

$(STAMP): requirements/ros.txt requirements/core.txt requirements/dev.txt setup.py | system-deps
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements/ros.txt -r requirements/core.txt -r requirements/dev.txt
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

venv: $(STAMP)

# The slowest tests are listed after each part: the whole suite must stay under 20 min.
# The unit and lock-step tests share no DDS and no wall clock, so they run two at a time;
# the nodes over DDS then run alone, one test at a time, as their timing needs.
test: system-deps $(STAMP)
	$(VENV)/bin/ruff check vineyard_nav test launch setup.py
	status=0; \
	$(PY) -m pytest -q -n 2 --durations=10 -m "unit or lockstep" test || status=$$?; \
	$(PY) -m pytest -q --durations=20 -m "not (unit or lockstep)" test || status=$$?; \
	exit $$status

# Unit tests only (test/unit): the pure core and tools, no DDS.
test-fast: system-deps $(STAMP)
	$(PY) -m pytest -q -m unit test/unit

demo: system-deps $(STAMP)
	$(VENV)/bin/vineyard-nav demo

bench: system-deps $(STAMP)
	$(VENV)/bin/vineyard-nav bench all

# Re-runs every benchmark and evaluation (about three hours on 2 cores, alone on the
# machine) and rewrites docs/results.md; `vineyard-nav report --only NAME` re-runs one.
results: system-deps $(STAMP)
	$(VENV)/bin/vineyard-nav report

lint: $(STAMP)
	$(VENV)/bin/ruff check vineyard_nav test launch setup.py

clean-venv:
	rm -rf $(VENV)
