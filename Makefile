# `make test` and `make demo` each set up .venv on first use; nothing else is needed.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
WORKSPACE ?= data

.PHONY: test demo paper lint bench clean-data

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[dev]"
	touch $(STAMP)

# two pytest processes, each test file on one of them (its module-scoped worlds built once)
test: $(STAMP)
	$(BIN)/ruff check flowdrive_pipeline tests benchmarks
	$(BIN)/python -m pytest -n 2 --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff check flowdrive_pipeline tests benchmarks

demo: $(STAMP)
	bash scripts/demo.sh $(WORKSPACE)

# FlowDrive Tables 1-3 + scenario breakdown at CPU scale, 2 seeds (docs/experiments.md);
# resumable: rerun after an interruption and finished steps are skipped.
paper: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/flowdrive run -w $(WORKSPACE) manifests/experiments/paper-cpu.toml --workers 2

# the benchmarks that need no workspace (the others take one: docs/benchmarks.md)
SELF_CONTAINED_BENCHMARKS = synth synth_scenarios synth_followups render fields evaluate reactive_traffic
bench: $(STAMP)
	for b in $(SELF_CONTAINED_BENCHMARKS); do OMP_NUM_THREADS=1 $(BIN)/python benchmarks/$$b.py || exit 1; done

clean-data:
	rm -rf $(WORKSPACE)/raw $(WORKSPACE)/cache $(WORKSPACE)/maps $(WORKSPACE)/anchors \
		$(WORKSPACE)/fields $(WORKSPACE)/runs $(WORKSPACE)/reports $(WORKSPACE)/experiments \
		$(WORKSPACE)/sweeps
