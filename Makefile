# The two commands of the README: `make demo` and `make test`. Both set up .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# The one place torch is pinned. This pair runs on the CPU here and is what timm's
# torchvision needs; pip takes both from the local wheel cache on these machines.
TORCH_PINS := torch==2.14.1 torchvision==0.29.1
# Headless rendering for the embedded simulator (MiniWorld through EGL with Mesa).
DEBIAN_PACKAGES := libegl1 libegl-mesa0 libgl1 libglu1-mesa libgl1-mesa-dri libfontconfig1 libfreetype6
STAMP := $(VENV)/.lwmnav-installed
DEMO_DIR ?= runs/demo

.PHONY: setup test demo system-deps clean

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

test: setup
	$(BIN)/python -m pytest -q

demo: setup
	$(BIN)/lwmnav demo --out $(DEMO_DIR)

clean:
	rm -rf $(VENV) runs .pytest_cache
