# bila: every target that needs the environment creates it (.venv) itself.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

# Offscreen rendering through EGL (Mesa llvmpipe on CPU machines); one rasterizer
# thread per process, since parallel jobs run one process per core.
export MUJOCO_GL ?= egl
export LP_NUM_THREADS ?= 1

SEED ?= 0
WORKERS ?= $(shell nproc 2>/dev/null || echo 2)

# `make dataset` makes the default preset: 8000 episode attempts, of which the first
# 5317 collision episodes form the captioning splits (BILA-caption 2.0's size) and
# every episode, safe or colliding, the collision model's. `make dataset N=200`
# makes a smaller one (all its collision episodes captioned) in data/n200.
ifeq ($(N),)
DATA ?= data/default
DATASET_ARGS := --episodes 8000 --config default
else
DATA ?= data/n$(N)
DATASET_ARGS := --episodes $(N)
endif

.PHONY: setup demo test lint assets preview dataset card base-rates train cam-report early-stopping closed-loop table \
	clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev,ja,model,faiss,ray,hf,lerobot,rerun]'
	touch $(STAMP)

setup: $(STAMP)

# One pytest worker per core; each test file stays on one worker (tests/conftest.py).
test: $(STAMP)
	$(BIN)/pytest -q -n $(WORKERS) --dist loadgroup

# Style (ruff) and the layering contracts (import-linter, [tool.importlinter] in pyproject.toml).
lint: $(STAMP)
	$(BIN)/ruff check bila_sim bila_model tests benchmarks tools
	$(BIN)/lint-imports

assets: $(STAMP)
	$(BIN)/bila-sim assets

preview: $(STAMP)
	mkdir -p out
	$(BIN)/bila-sim preview --seed $(SEED) --out out/preview.png

# The main job on a small embedded default: 64 episodes and their futures, checked, one shown, a card.
demo: $(STAMP)
	mkdir -p data out
	$(BIN)/bila-sim generate --out data/demo --episodes 64 --workers $(WORKERS) --seed $(SEED)
	$(BIN)/bila-sim futures data/demo --workers $(WORKERS)
	$(BIN)/bila-sim validate data/demo --independent
	$(BIN)/bila-sim show data/demo --episode 0 --out out/demo-episode-0.png
	$(BIN)/bila-sim card data/demo --out out/demo-card.md

# Each episode's futures under the execution noise follow (the configuration's `futures`: 8 noisy
# rollouts for cam's val and test parts, docs/futures.md); `bila-sim futures $(DATA) --rollouts K` adds more.
dataset: $(STAMP)
	mkdir -p data
	$(BIN)/bila-sim generate --out $(DATA) $(DATASET_ARGS) --workers $(WORKERS) --seed $(SEED)
	$(BIN)/bila-sim futures $(DATA) --workers $(WORKERS)
	for split in cam/test cam_unseen_room/test cam_unseen_objects/test; do \
		$(BIN)/bila-sim foresee $(DATA) --pairs $$split || exit 1; done
	$(BIN)/bila-sim validate $(DATA) --independent

# The data card; its caption baselines' scores are those `make base-rates` wrote for the same
# dataset (the card refuses a missing file, or one made from another dataset, and says how to make it).
RATES ?= results/base-rates-caption-test.json
card: $(STAMP)
	mkdir -p data_cards
	$(BIN)/bila-sim card $(DATA) --out data_cards/$(notdir $(DATA)).md --base-rates $(RATES)

# What captions that learn nothing score (grammar oracle, templates, a geometric rule), beside
# which every model's numbers are read: caption/test (collisions only) and caption_mixed/test
# (with safe episodes, where stating a collision is a question), into results/.
base-rates: $(STAMP)
	$(BIN)/bila-model base-rates --data $(DATA) --pipeline caption --split test --out results
	$(BIN)/bila-model base-rates --data $(DATA) --pipeline caption_mixed --split test --out results
	$(BIN)/bila-model base-rates --data $(DATA) --pipeline unseen_room --split test --out results
	$(BIN)/bila-model base-rates --data $(DATA) --pipeline unseen_objects --split test --out results

# Train the CAM on every episode (supervised by what is touched), NNFCM on the captioning split
# with the frozen CAM, build the datastore, evaluate on test and print the metric table.
RUNS ?= runs
train: $(STAMP)
	$(BIN)/bila-model train cam --data $(DATA) --out $(RUNS)/cam-seed$(SEED) --seed $(SEED)
	$(BIN)/bila-model train captioner --data $(DATA) --cam $(RUNS)/cam-seed$(SEED) --out $(RUNS)/nnfcm-seed$(SEED) \
		--seed $(SEED)
	$(BIN)/bila-model evaluate --run $(RUNS)/nnfcm-seed$(SEED) --split test

# The CAM in both modes on cam/test, beside the rules that learn nothing (placement mode, the
# placement map as a map, the overlap rule): results/cam-report-cam-test.md. Trains the paper-mode
# CAM beside make train's supervised one.
cam-report: train
	$(BIN)/bila-model train cam --data $(DATA) --out $(RUNS)/cam-paper-seed$(SEED) --seed $(SEED) --mode paper
	$(BIN)/bila-model cam-report --data $(DATA) --cam $(RUNS)/cam-seed$(SEED) $(RUNS)/cam-paper-seed$(SEED) \
		--out results

# Early stopping on the training objective (the paper's, make train's) or on the CE alone: NNFCM
# seed SEED trained with the other criterion too, both scored on val: results/early-stopping.md.
early-stopping: train
	$(BIN)/bila-model train captioner --data $(DATA) --cam $(RUNS)/cam-seed$(SEED) --out $(RUNS)/nnfcm-stop-ce-seed$(SEED) \
		--seed $(SEED) --stop-on ce
	$(BIN)/bila-model evaluate --run $(RUNS)/nnfcm-seed$(SEED) --split val
	$(BIN)/bila-model evaluate --run $(RUNS)/nnfcm-stop-ce-seed$(SEED) --split val
	$(BIN)/bila-model stopping --runs $(RUNS)/nnfcm-seed$(SEED) $(RUNS)/nnfcm-stop-ce-seed$(SEED) --out results

# The geometric, CAM-guided (make train's CAM) and foresee policies on the same 200 scenes, judged by
# their nominal executions and noisy rollouts: results/closed-loop.md (docs/foresee.md).
closed-loop: train
	$(BIN)/python benchmarks/closed_loop.py --cam $(RUNS)/cam-seed$(SEED) --scenes 200 --workers $(WORKERS) \
		--out results/closed-loop.md

# The paper's Table 1 on our data: 5 methods x 5 seeds (SEEDS="0 1 2" for fewer), each seed training its
# own CAM, the paper's unsupervised CAM, the base rates, the unseen-room / unseen-object and collision rows;
# the NNCM's and the decoding's options chosen on val, paired tests on test; writes results/. Resumable:
# re-run it. SEEDS and JOBS default to bila-model table's own defaults (TableSpec).
table: $(STAMP)
	$(BIN)/bila-model table --data $(DATA) --runs $(RUNS) --out results \
		$(if $(SEEDS),--seeds $(SEEDS)) $(if $(JOBS),--jobs $(JOBS))

clean:
	rm -rf $(VENV) out .pytest_cache
