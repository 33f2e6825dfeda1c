# ballistic_ros — developer entry points. `make demo` and `make test` work from a fresh clone.
#
# Layout: .venv/ holds the pinned Python dependencies (requirements.txt) plus an editable install of this
# package (so `.venv/bin/python -m ballistic_ros...` works from anywhere); `make build` runs colcon (from
# the venv, so the installed scripts' shebang is the venv's python) into install/ (merged layout,
# --symlink-install: source edits need no rebuild). Executables are then found like `ros2 run` finds them:
# AMENT_PREFIX_PATH -> share/ament_index/resource_index/packages/ballistic_ros -> <prefix>/lib/ballistic_ros.

SHELL := /bin/bash
.DEFAULT_GOAL := help

# DDS traffic stays on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

# The ROS 2 Jazzy wheels are built for CPython 3.11.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
COLCON := $(VENV)/bin/colcon
INSTALL := $(CURDIR)/install

# The package's own prefix first, then the venv (ROS message packages' ament index), then the caller's.
export AMENT_PREFIX_PATH := $(INSTALL):$(CURDIR)/$(VENV)$(if $(AMENT_PREFIX_PATH),:$(AMENT_PREFIX_PATH))

.PHONY: help venv build demo test bench clean distclean demo-bag

help:
	@echo 'make demo      set up .venv if needed, build, run the demo on bags/demo'
	@echo 'make test      set up .venv if needed, build, run the whole test suite'
	@echo 'make venv      create .venv with the pinned packages (requirements.txt)'
	@echo 'make build     colcon build into install/'
	@echo 'make bench     benchmarks (bench/)'
	@echo 'make demo-bag  regenerate bags/demo (fixed seed)'
	@echo 'make clean     remove build/ install/ log/ and caches (keeps .venv; distclean removes it too)'

venv: $(VENV)/.stamp

$(VENV)/.stamp: requirements.txt setup.py
	[ -x $(PY) ] || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	$(PY) -m pip install --disable-pip-version-check -q -e . --no-deps
	touch $(VENV)/COLCON_IGNORE $@

# colcon needs no AMENT_PREFIX_PATH (nothing of ours to overlay); unset, it does not warn about .venv.
build: $(VENV)/.stamp
	env -u AMENT_PREFIX_PATH $(COLCON) --log-base log build --paths . --build-base build --install-base install \
	    --merge-install --symlink-install --event-handlers console_stderr+ summary-

demo: build
	$(PY) -m ballistic_ros.demo bags/demo

test: build
	$(PY) -m pytest -q test

bench: build
	$(PY) bench/live_latency.py

demo-bag: $(VENV)/.stamp
	rm -rf bags/demo
	$(PY) -m ballistic_ros.tools.make_demo_bag bags/demo

clean:
	rm -rf build install log .pytest_cache .mypy_cache ballistic_ros.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
