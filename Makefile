# pneu_ros: the two commands are `make demo` and `make test`. Each installs whatever is
# missing (Debian packages, the .venv, pinned Python packages, msg_defs, the firmware) and
# reinstalls nothing when nothing changed.
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV    := .venv
PY      := $(VENV)/bin/python
STAMPS  := $(VENV)/.stamps
PYTHON3 ?= python3

APT_PACKAGES := cmake libsuitesparse-dev libopenblas0-pthread gcc-avr avr-libc arduino-core-avr \
                simavr libsimavr-dev libsimavrparts1
MSG_SOURCES  := $(shell find msg_defs -type f 2>/dev/null)

.PHONY: help setup demo test lint bench constraints clean apt firmware

help:
	@echo "make demo   design a scene, write printable files, drive the ROS graph and the simulated valve array"
	@echo "make test   run the whole test suite (installs everything first)"
	@echo "make bench  run the benchmarks in benchmarks/ and print their tables"

# Debian packages: asked of dpkg every time (fast), installed only when one is missing.
apt:
	@missing=$$(for p in $(APT_PACKAGES); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q '^install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:" $$missing; \
	  sudo=$$([ "$$(id -u)" -eq 0 ] || echo sudo); \
	  $$sudo apt-get update -qq && $$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	fi

$(STAMPS)/venv:
	$(PYTHON3) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip==26.3 setuptools==84.2.1 wheel==0.48.0
	@mkdir -p $(STAMPS) && touch $@

# scikit-sparse 0.4.16 compiles against Debian's SuiteSparse (from `apt`).
$(STAMPS)/requirements: requirements.txt constraints.txt $(STAMPS)/venv | apt
	$(PY) -m pip install -q -c constraints.txt -r requirements.txt
	@touch $@

$(STAMPS)/msgs: $(MSG_SOURCES) scripts/build_msgs.sh $(STAMPS)/requirements
	scripts/build_msgs.sh $(VENV)
	@touch $@

$(STAMPS)/package: setup.py setup.cfg $(STAMPS)/requirements
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	@touch $@

setup: apt $(STAMPS)/requirements $(STAMPS)/msgs $(STAMPS)/package
	@if [ -f firmware/Makefile ]; then $(MAKE) -s -C firmware; fi

# One pytest worker per core (pytest-xdist), whole test files to a worker so that module fixtures
# are built once; one BLAS thread per worker, or two workers' BLAS threads fight over the cores.
test: setup lint
	OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -q -n auto --dist loadfile

# ruff (ruff.toml) and mypy (setup.cfg [mypy]) over the code: a new finding fails `make test`.
lint: setup
	$(VENV)/bin/ruff check --quiet .
	$(VENV)/bin/mypy

demo: setup
	$(VENV)/bin/pneu demo

bench: setup
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# Re-pin everything after a change to requirements.txt.
constraints: $(STAMPS)/requirements
	$(PY) -m pip freeze --exclude-editable | $(PY) scripts/filter_constraints.py > constraints.txt

clean:
	rm -rf $(VENV) build *.egg-info
