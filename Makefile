# hoi_pipeline: every target installs what it needs first (make install is idempotent).
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
HOI    := $(BIN)/hoi
PROFILE ?= demo
# Anny builds a cache on first construction (about a minute); keep it inside the project.
export ANNY_CACHE_DIR ?= $(CURDIR)/cache/anny

STAGES := dataset sdf train_pvqvae encode train_detector detect train_human human \
          train_decoder decode mesh score

.PHONY: install demo test bench clean $(STAGES)

install: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[dev]'
	touch $@

# The stages that exist so far; grows to the whole pipeline (then: plain `hoi run`).
DEMO_STAGES := dataset

demo: install
	$(HOI) run $(DEMO_STAGES) --profile demo --scheduler processes --workers 2

test: install
	$(BIN)/python -m pytest -q

bench: install
	for b in bench/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# One target per stage: `make sdf PROFILE=small` runs sdf and whatever stale stages it needs.
$(STAGES): install
	$(HOI) run $@ --profile $(PROFILE)

clean:
	$(HOI) clean --all --yes
