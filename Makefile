# The two commands of the README: `make demo` and `make test`. Both set up .venv first.
# `make ros-deps` adds the ROS 1 environment the ROS nodes and their test run in (.venv-ros).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# The one place torch is pinned. This pair runs on the CPU here and is what timm's
# torchvision needs; pip takes both from the local wheel cache on these machines.
TORCH_PINS := torch==2.14.1 torchvision==0.29.1
# Headless rendering for the embedded simulator (MiniWorld through EGL with Mesa).
DEBIAN_PACKAGES := libegl1 libegl-mesa0 libgl1 libglu1-mesa libgl1-mesa-dri libfontconfig1 libfreetype6
STAMP := $(VENV)/.lwmnav-installed
# The ROS 1 nodes (docs/guides/ros.md): Debian bookworm's ROS 1 packages, for its own python3, and
# .venv-ros, a venv of that python3 that sees them (--system-site-packages) and holds lwmnav
# without its dependencies, the deploy extra's three packages, and the simulator's packages that
# the closed-loop test's bridge needs (miniworld, scipy; never torch).
ROS_PYTHON := /usr/bin/python3
ROS_VENV := .venv-ros
ROS_DEBIAN_PACKAGES := python3-rospy python3-rosmaster python3-roslaunch python3-sensor-msgs python3-geometry-msgs \
	python3-nav-msgs python3-std-msgs python3-venv
ROS_PIP_PACKAGES := "onnxruntime>=1.17" "numpy>=1.24" "pillow>=10.0" "pyyaml>=6.0" "scipy>=1.10" "miniworld==2.1.0"
ROS_STAMP := $(ROS_VENV)/.lwmnav-installed
DEMO_DIR ?= runs/demo

.PHONY: setup test demo system-deps ros-deps clean

$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet $(TORCH_PINS)
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

system-deps:
	@dpkg -s $(DEBIAN_PACKAGES) >/dev/null 2>&1 || { \
	  echo "installing $(DEBIAN_PACKAGES)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(DEBIAN_PACKAGES); }

$(ROS_STAMP): pyproject.toml Makefile
	@dpkg -s $(ROS_DEBIAN_PACKAGES) >/dev/null 2>&1 || { \
	  echo "installing $(ROS_DEBIAN_PACKAGES)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(ROS_DEBIAN_PACKAGES); }
	test -x $(ROS_VENV)/bin/python || $(ROS_PYTHON) -m venv --system-site-packages $(ROS_VENV)
	$(ROS_VENV)/bin/pip install --quiet --upgrade pip
	$(ROS_VENV)/bin/pip install --quiet $(ROS_PIP_PACKAGES)
	$(ROS_VENV)/bin/pip install --quiet --no-deps -e .
	touch $(ROS_STAMP)

ros-deps: $(ROS_STAMP)

test: setup
	$(BIN)/python -m pytest -q

demo: setup
	$(BIN)/lwmnav demo --out $(DEMO_DIR)

clean:
	rm -rf $(VENV) $(ROS_VENV) runs .pytest_cache
