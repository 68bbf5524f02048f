# ravencam — set-up, tests and benchmarks. `make demo` and `make test` are the quick start.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# torch/torchvision pinned to the builds this project is tested with; pyproject declares ranges.
TORCH_PINS ?= torch==2.14.1 torchvision==0.29.1

.PHONY: help venv demo test test-slow bench wheel firmware clean

help:
	@echo "make demo       create .venv, install, run the closed loop on the simulated arm and scene"
	@echo "make test       the whole test suite (excluding 'slow')"
	@echo "make test-slow  the slow tests only (long training, soak, full scenarios)"
	@echo "make bench      the benchmarks in bench/"
	@echo "make wheel      build sdist and wheel into dist/"
	@echo "make firmware   build the IBIS firmware for the Arduino Uno"

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(TORCH_PINS)
	$(PY) -m pip install -q -e '.[perception,dev]'
	touch $(STAMP)

venv: $(STAMP)

# The main job on the built-in simulated arm and scene: the closed loop, figures, frames and a video.
demo: $(STAMP)
	$(VENV)/bin/ravencam demo --out demo-out

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	@for b in bench/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

wheel: $(STAMP)
	$(PY) -m build --outdir dist .

firmware:
	$(MAKE) -C firmware/arduino

clean:
	rm -rf build dist src/*.egg-info .pytest_cache
