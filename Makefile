# Two commands on a fresh machine:
#   make glide   set up .venv and run the main job (15 s LQR glide of the 3-link chain)
#   make test    set up .venv and run the test suite (what .ci/run calls)
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.setup-stamp
# Keep everything local and quiet: DDS on localhost, logs in the project, no analytics.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_LOG_DIR := $(CURDIR)/build/ros_log
export RERUN_ANALYTICS := 0
export PIP_DISABLE_PIP_VERSION_CHECK := 1

.PHONY: setup glide test bench clean

setup: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps -e .
	touch $(STAMP)

glide: setup
	$(PY) -m snake_glider_sim.glide_offline

test: setup
	$(PY) -m pytest -q test

bench: setup
	$(PY) benchmarks/bench_model.py

clean:
	rm -rf build $(VENV) *.egg-info
