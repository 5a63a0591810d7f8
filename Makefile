# The two quick-start commands: `make demo` and `make test`. Both set up .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: demo test bench clips clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

demo: $(VENV)/.installed  ## run the pipeline on the default sample clip
	$(BIN)/reenact run sample_videos/intersection --out outputs/intersection

test: $(VENV)/.installed  ## run the test suite
	$(BIN)/python -m pytest

bench: $(VENV)/.installed  ## benchmark every stage on the sample clips
	$(BIN)/reenact bench

clips: $(VENV)/.installed  ## regenerate the sample clips (deterministic from their seeds)
	$(BIN)/python sample_videos/generate.py

clean:
	rm -rf $(VENV) outputs/*/ outputs/bench
