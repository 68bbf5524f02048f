# ravencam — set-up, tests and benchmarks. `make demo` and `make test` are the quick start.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# torch/torchvision pinned to the builds this project is tested with; pyproject declares ranges.
TORCH_PINS ?= torch==2.14.1 torchvision==0.29.1

.PHONY: help venv demo lint test test-slow bench wheel firmware model model-poses model-data model-train-tip model-train model-eval model-ship clean

help:
	@echo "make demo       create .venv, install, run the closed loop on the simulated arm and scene"
	@echo "make test       ruff (lint + format check), then the whole test suite (excluding 'slow')"
	@echo "make test-slow  the slow tests only (long training, soak, full scenarios)"
	@echo "make bench      the benchmarks in bench/"
	@echo "make wheel      build sdist and wheel into dist/"
	@echo "make firmware   build the IBIS firmware for the Arduino Uno"
	@echo "make model      the default model's recipe: synthetic data, training (resumable), evaluation"
	@echo "make model-ship copy the model into the package and its figures into docs/model/"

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

LINT_PATHS := src tests bench recipes

lint: $(STAMP)
	$(VENV)/bin/ruff check $(LINT_PATHS)
	$(VENV)/bin/ruff format --check $(LINT_PATHS)

test: lint
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	@for b in bench/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

wheel: $(STAMP)
	$(PY) -m build --outdir dist .

firmware:
	$(MAKE) -C firmware/arduino

# The default model (docs/model-card.md). Every step resumes where a cut-off run stopped (synth skips written
# pairs, training continues from last.pt). It is fine-tuned from the first shipped model (v1, taken from git
# at MODEL_V1_COMMIT) with the jaw-tip keypoint branch added, on scenes widened to the closed loop's views
# (recipes/model/train-scenes.toml) mixed with 28 % on-policy scenes: fresh scenes composed for the camera
# poses of closed-loop runs (ravencam synth --poses) of the v1 model and of the renderer's truth.
MODEL_DIR   ?= build/model
RAVENCAM    := $(VENV)/bin/ravencam
MODEL_V1_COMMIT := 6519213
MODEL_INIT  := $(MODEL_DIR)/init-v1.pt
# Two phases: the fresh keypoint branch alone on v1's frozen weights (its first, large gradients would
# throw the trained heads off), then everything with the keypoint loss weighted 0.2 (its gradient through
# the shared layers is 4–5 times the other losses'; docs/model-card.md).
MODEL_COMMON := --arch mobilenet_v3_fpn --tip-keypoint --freeze-bn --channels-last --batch-size 2 \
	--patience 0 --val-images 20 --min-size 540 --max-size 960 --rois-per-image 128 --proposals 500 \
	--box-head-size 256 --clip-grad-norm 10 --seed 0
MODEL_TIP   := --init $(MODEL_INIT) --train-layers tip --epochs 4 --steps-per-epoch 50 --lr 0.01 \
	--warmup-steps 20 --lr-schedule constant
MODEL_TRAIN := --init $(MODEL_DIR)/run-tip/last.pt --train-layers all --epochs 8 --steps-per-epoch 100 \
	--lr 0.004 --warmup-steps 50 --lr-schedule cosine --keypoint-loss-weight 0.2
MODEL_DATA  := $(MODEL_DIR)/train $(MODEL_DIR)/onpolicy-model-transfer $(MODEL_DIR)/onpolicy-truth

MODEL_FILE  := src/ravencam/data/models/synthetic-mobilenet-v3.pt

# model-ship puts the exported model into the package and its figures beside the model card.
model: model-eval

model-ship: model-eval
	mkdir -p $(dir $(MODEL_FILE)) docs/model
	cp $(MODEL_DIR)/synthetic-mobilenet-v3.pt $(MODEL_FILE)
	$(PY) recipes/model/int8_ranges.py $(MODEL_FILE)
	cp $(MODEL_DIR)/run/metrics.csv docs/model/metrics.csv
	cp $(MODEL_DIR)/test-eval.json $(MODEL_DIR)/val-eval.json $(MODEL_DIR)/learning-curve.png docs/model/

$(MODEL_INIT):
	mkdir -p $(MODEL_DIR)
	git show $(MODEL_V1_COMMIT):$(MODEL_FILE) > $@.part && mv $@.part $@

# Closed-loop runs (the DAgger idea): the v1 model's own (31 steps of the demo's transfer), and the truth's
# (bench/loop_views.py: 60 steps of each scenario, seeds 0 and 1, their poses in the scene's frame); then
# fresh scenes composed for their camera poses.
model-poses: $(STAMP) $(MODEL_INIT)
	test -s $(MODEL_DIR)/runs/transfer-model/run.jsonl || $(RAVENCAM) demo --scenario transfer --steps 31 \
		--seed 0 --weights $(MODEL_INIT) --out $(MODEL_DIR)/runs/transfer-model > /dev/null
	test -s $(MODEL_DIR)/runs/truth-poses.jsonl || $(PY) bench/loop_views.py --steps 60 --seeds 0,1 \
		--poses-out $(MODEL_DIR)/runs/truth-poses.jsonl

model-data: $(STAMP) model-poses
	$(RAVENCAM) synth $(MODEL_DIR)/train --pairs 607 --seed 1 -c recipes/model/train-scenes.toml --no-progress
	$(RAVENCAM) synth $(MODEL_DIR)/onpolicy-model-transfer --pairs 120 --seed 4 -c recipes/model/train-scenes.toml \
		--poses $(MODEL_DIR)/runs/transfer-model/run.jsonl --run-scenario transfer --no-progress
	$(RAVENCAM) synth $(MODEL_DIR)/onpolicy-truth --pairs 120 --seed 5 -c recipes/model/train-scenes.toml \
		--poses $(MODEL_DIR)/runs/truth-poses.jsonl --run-scenario none --no-progress
	$(RAVENCAM) synth $(MODEL_DIR)/val --pairs 40 --seed 2 -c recipes/model/train-scenes.toml --no-progress
	$(RAVENCAM) synth $(MODEL_DIR)/test --pairs 120 --seed 3 -c recipes/model/test-scenes.toml --no-progress

model-train-tip: model-data
	$(RAVENCAM) train $(MODEL_DATA) --val $(MODEL_DIR)/val --out $(MODEL_DIR)/run-tip $(MODEL_COMMON) \
		$(MODEL_TIP) --no-progress $(if $(wildcard $(MODEL_DIR)/run-tip/last.pt),--resume)

model-train: model-train-tip
	$(RAVENCAM) train $(MODEL_DATA) --val $(MODEL_DIR)/val --out $(MODEL_DIR)/run $(MODEL_COMMON) \
		$(MODEL_TRAIN) --no-progress $(if $(wildcard $(MODEL_DIR)/run/last.pt),--resume)


model-eval: model-train
	$(RAVENCAM) export $(MODEL_DIR)/run/best.pt $(MODEL_DIR)/synthetic-mobilenet-v3.pt \
		--provenance recipes/model/provenance.json
	$(RAVENCAM) evaluate perception $(MODEL_DIR)/test --weights $(MODEL_DIR)/synthetic-mobilenet-v3.pt \
		--json --png $(MODEL_DIR)/test-predictions.png > $(MODEL_DIR)/test-eval.json
	$(RAVENCAM) evaluate perception $(MODEL_DIR)/val --weights $(MODEL_DIR)/synthetic-mobilenet-v3.pt \
		--json > $(MODEL_DIR)/val-eval.json
	$(PY) recipes/model/learning_curve.py $(MODEL_DIR)/run/metrics.csv $(MODEL_DIR)/learning-curve.png

clean:
	rm -rf build dist src/*.egg-info .pytest_cache
