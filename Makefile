# Two entry points for a new user: `make demo` (the whole pipeline on the built-in simulated benchmark)
# and `make test` (the test suite). Both set up a Python 3.12 virtual environment in .venv first.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
# lerobot 0.6 needs Python 3.12: the first of pyenv's 3.12, ~/.pyenv/versions/3.12*, python3.12 that runs.
PYTHON312 ?= $(shell for p in "$$(pyenv prefix 3.12.1 2>/dev/null)/bin/python" $(HOME)/.pyenv/versions/3.12*/bin/python "$$(command -v python3.12)"; do "$$p" -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null && { echo "$$p"; break; }; done)
DEMO_DIR ?= outputs/demo
# pytest-xdist workers of `make test` (tests are grouped by file; 0 runs the suite in this one process).
TEST_WORKERS ?= 2
# Free disk a new environment needs (GiB): torch with its CUDA wheels makes .venv about 7 GiB, and pip unpacks
# its downloads beside it. A full disk otherwise fails part way through pip with "No space left on device".
MIN_FREE_GB ?= 10

.PHONY: setup test demo lint bench clean-venv

$(VENV)/.installed: pyproject.toml
	@test -x $(PY) || { mkdir -p $(dir $(VENV)); free=$$(df -Pk $(dir $(VENV)) | awk 'NR == 2 {print int($$4 / 1048576)}'); \
	  test "$$free" -ge $(MIN_FREE_GB) || { echo "error: $(abspath $(dir $(VENV))) has $$free GiB free; a new $(VENV) needs about $(MIN_FREE_GB) GiB (torch with its CUDA wheels is about 7 GiB). Free some space, or set MIN_FREE_GB=<GiB> to try anyway."; exit 1; }; }
	@command -v ffmpeg >/dev/null || { echo "Installing system FFmpeg (video decoding)"; \
	  (apt-get update -qq && apt-get install -y -qq --no-install-recommends ffmpeg) >/dev/null || \
	  echo "warning: could not install ffmpeg; lerobot will fall back to PyAV"; }
	@test -n "$(PYTHON312)" || { echo "error: Python 3.12 not found (pyenv install 3.12 or set PYTHON312=/path/to/python3.12)"; exit 1; }
	@test -x $(PY) || $(PYTHON312) -m venv $(VENV)
	$(PY) -m pip install -q -U pip 'setuptools>=69.0.3,<82' wheel
	$(PY) -m pip install -q -e '.[sim,dev]'
	@touch $@

setup: $(VENV)/.installed

test: setup
	MUJOCO_GL=egl HF_HUB_OFFLINE=1 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

lint: setup
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .

demo: setup
	MUJOCO_GL=egl HF_HUB_OFFLINE=1 $(VENV)/bin/contactguard-demo --output_dir=$(DEMO_DIR)

bench: setup
	MUJOCO_GL=egl HF_HUB_OFFLINE=1 $(VENV)/bin/contactguard-bench

clean-venv:
	rm -rf $(VENV)
