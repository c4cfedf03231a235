# hoi_pipeline: every target installs what it needs first (make install is idempotent).
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
HOI    := $(BIN)/hoi
PROFILE ?= demo
# Anny builds a cache on first construction (about a minute); keep it inside the project.
export ANNY_CACHE_DIR ?= $(CURDIR)/cache/anny

STAGES := dataset detector_frames placement_frames sdf train_pvqvae encode train_detector train_category detect train_human \
          human placement_detect placement_human train_placement train_decoder decode mesh score

.PHONY: install demo weights test test-fast stage-docs bench clean $(STAGES)

install: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[dev]'
	touch $@

# The whole pipeline on the demo test split with the weights shipped under models/: score and
# the stages it reads (not encode, which only training the transformer needs).
demo: install
	$(HOI) run score --profile demo --scheduler processes --workers 2
	$(HOI) export score out/demo --format html --profile demo --overwrite
	@cat out/demo/report.md
	@echo "report, results.json, figures and the results page (open out/demo/index.html: every frame in 3D): out/demo/"
	@echo "(hoi inspect <stage> --profile demo)"

# Ship what `hoi run --profile small` trained: models/<stage>.pt and <stage>.json (its lineage).
TRAINING_STAGES := train_pvqvae train_detector train_category train_human train_placement train_decoder
weights: install
	for s in $(TRAINING_STAGES); do $(HOI) export $$s models --format weights --profile small || exit 1; done

# pyflakes first: an unused import or an undefined name fails the build before the suite runs.
test: install
	$(BIN)/python -m pyflakes hoi_pipeline stages bench tests
	$(BIN)/python -m pytest -q

# The unit tests alone, for the edit-test loop: the `slow` ones (the stages run end to end on the
# tiny profile, runs in worker processes and clusters, a browser) are left out; `make test` runs
# them all, as CI does.
test-fast: install
	$(BIN)/python -m pyflakes hoi_pipeline stages bench tests
	$(BIN)/python -m pytest -q -m "not slow"

# The parameter tables of docs/stages.md, from each stage's Params (tests/engine/test_stage_docs.py
# fails while they are stale).
stage-docs: install
	$(HOI) stages --params --update docs/stages.md

# cache_verify last: it times the artifacts the others left in the cache and runs nothing itself.
bench: install
	for b in $(sort $(filter-out bench/cache_verify.py,$(wildcard bench/[!_]*.py))) bench/cache_verify.py; do \
		echo "== $$b"; $(BIN)/python $$b || exit 1; done

# One target per stage: `make sdf PROFILE=small` runs sdf and whatever stale stages it needs.
$(STAGES): install
	$(HOI) run $@ --profile $(PROFILE)

clean:
	$(HOI) clean --all --yes
