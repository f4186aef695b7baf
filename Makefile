# Two commands on a fresh machine:
#   make glide   set up .venv and run the main job: sim + lqr + recorder as ROS 2 processes,
#                a 15 s glide of the 3-link chain, recorded to bags/ (MCAP and Rerun .rrd)
#   make test    set up .venv and run the test suite (what .ci/run calls)
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.setup-stamp
# Keep everything local and quiet: DDS on localhost, logs in the project. (Rerun's analytics:
# every rerun CLI we start gets XDG dirs where they are disabled, nodes/rerun_env.py.)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export FASTDDS_DEFAULT_PROFILES_FILE := $(CURDIR)/snake_glider_sim/data/fastdds_localhost.xml
export ROS_LOG_DIR := $(CURDIR)/build/ros_log
export PIP_DISABLE_PIP_VERSION_CHECK := 1

.PHONY: setup glide test bench reproduce studies example-bag clean

setup: $(STAMP)

MSG_FILES := $(wildcard msg_defs/msg/*.msg msg_defs/srv/*.srv msg_defs/tf2_msgs/msg/*.msg) \
  msg_defs/CMakeLists.txt msg_defs/package.xml msg_defs/wheel_python_fix.cmake \
  msg_defs/tf2_msgs/CMakeLists.txt msg_defs/tf2_msgs/package.xml
MSG_STAMP := $(VENV)/.msgs-stamp

$(STAMP): requirements.txt setup.py setup.cfg package.xml snake_glider_control/package.xml snake_glider_sim/ament_layout.py $(MSG_STAMP) $(wildcard snake_glider_sim/model/kernels/*.py) snake_glider_sim/model/plant.py
	$(PY) -m pip install -q --no-deps -e .
	$(PY) -m snake_glider_sim.ament_layout $(CURDIR)/$(VENV)
	# Compile the model's kernels once into Numba's on-disk cache, so that nodes and test
	# processes started together do not each compile them.
	$(PY) -m snake_glider_sim.model.kernels
	touch $(STAMP)

$(VENV)/.reqs-stamp: requirements.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.txt
	touch $@

# The interface packages, built with CMake and installed into the venv prefix (README,
# "ROS 2 quickstart"), so the wheels' bootstrapper finds them: tf2_msgs (part of every ROS 2
# distribution, but not among the PyPI wheels; a colcon workspace uses the underlay's) and
# snake_glider_msgs.
$(MSG_STAMP): $(VENV)/.reqs-stamp $(MSG_FILES)
	rm -rf build/msgs && set -e; for pkg in tf2_msgs:msg_defs/tf2_msgs snake_glider_msgs:msg_defs; do \
	  mkdir -p build/msgs/$${pkg%%:*} && cd build/msgs/$${pkg%%:*} \
	  && AMENT_PREFIX_PATH=$(CURDIR)/$(VENV) CMAKE_PREFIX_PATH=$(CURDIR)/$(VENV) \
	  cmake $(CURDIR)/$${pkg#*:} -DCMAKE_INSTALL_PREFIX=$(CURDIR)/$(VENV) \
	  -DPython3_EXECUTABLE=$(CURDIR)/$(PY) -DBUILD_TESTING=OFF > cmake.log \
	  && $(MAKE) --no-print-directory -j2 install > make.log \
	  || { tail -30 cmake.log make.log 2>/dev/null; exit 1; }; cd $(CURDIR); done
	touch $@

glide: setup
	$(VENV)/bin/ros2 run snake_glider_sim glide

# The parsers Foxglove uses (@foxglove/rosmsg, rosmsg2-serialization), pinned by
# test/foxglove/package-lock.json, for the test that decodes our recordings with them.
FOXGLOVE_STAMP := test/foxglove/node_modules/.stamp
$(FOXGLOVE_STAMP): test/foxglove/package.json test/foxglove/package-lock.json
	npm ci --prefix test/foxglove --no-audit --no-fund --loglevel=error
	touch $@

test: setup $(FOXGLOVE_STAMP)
	$(PY) -m pytest -q test

BENCH_STAMP := $(VENV)/.bench-stamp
$(BENCH_STAMP): requirements-bench.txt $(STAMP)
	$(PY) -m pip install -q -r requirements-bench.txt
	touch $@

bench: $(BENCH_STAMP)
	$(PY) benchmarks/bench_model.py
	$(PY) benchmarks/bench_stack.py

# The paper's six studies at full size into docs/reproduction (REPRODUCTION.md; ~9 minutes on
# 2 cores, resumable).
STUDIES := fixed-point response basin amplitude frequency passive
reproduce: setup
	for s in $(STUDIES); do $(PY) -m snake_glider_sim.analysis $$s --output docs/reproduction || exit 1; done

# The studies beyond the paper (issue 13) at full size into docs/studies (STUDIES.md;
# resumable). Wall times on 2 cores are in STUDIES.md.
STUDIES_13 := yaw-rate heading gust
studies: setup
	for s in $(STUDIES_13); do $(PY) -m snake_glider_sim.analysis $$s --output docs/studies || exit 1; done

# Regenerate the small committed example recording (bags/example/).
example-bag: setup
	rm -rf bags/example && $(VENV)/bin/ros2 run snake_glider_sim glide --duration 3 \
	  --output bags/example/lqr_n3_3s --no-rrd && rm -rf bags/example/lqr_n3_3s_logs

# Pictures of the replay of the committed example for the README (docs/screenshots/*.png):
# the Rerun web viewer in headless Chromium; needs `apt-get install -y chromium` and
# `$(PY) -m pip install -r requirements-screenshots.txt` (Playwright, no browser download).
.PHONY: screenshots
screenshots: setup
	$(PY) tools/screenshots.py --bag bags/example/lqr_n3_3s --out docs/screenshots

clean:
	rm -rf build $(VENV) *.egg-info
