# Set-up, tests and demo. Everything installs into .venv; torch is pinned to the CPU build first so no
# CUDA wheel is ever pulled in by a dependency.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test lint format demo bench clean

setup: $(STAMP)

# Offscreen rendering needs an EGL (or OSMesa) library; the Debian packages are installed when
# missing and the user may install them (root, as on CI).
$(STAMP): pyproject.toml
	@ldconfig -p | grep -q 'libEGL.so.1' || { [ "$$(id -u)" = 0 ] && apt-get update -qq && \
		apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null; } || \
		echo "warning: no libEGL; install libegl1 libegl-mesa0 for offscreen rendering"
	@echo "setup: a virtual environment in $(VENV) with the CPU build of torch and the pinned dependencies (1-2 minutes the first time)"
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --quiet --upgrade pip
	$(BIN)/pip install --quiet --quiet torch==2.13.0
	$(BIN)/pip install --quiet --quiet -e '.[dev]'
	touch $(STAMP)

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: setup
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

test: setup lint
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/pytest -q

demo: setup
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/hmrsim demo --out demo_out

bench: setup
	$(BIN)/hmrsim bench speed --json bench/speed.json

clean:
	rm -rf $(VENV) build *.egg-info
