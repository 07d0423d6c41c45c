# vista-exp: `make help` lists the targets.
TORCH ?= torch==2.13.0
PYTHON ?= python3
EXTRAS ?= test,plot,sim,import
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell echo '$(TORCH) $(EXTRAS)' | md5sum | cut -c1-8)
DEMO_DATA ?= data/synthetic

.PHONY: help install test demo bench clean

help: ## show this help
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "} {printf "  %-10s %s\n", $$1, $$2}'
	@echo "  variables: TORCH=$(TORCH) (set e.g. TORCH=torch for a CUDA build), EXTRAS=$(EXTRAS)"

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install "$(TORCH)"
	$(BIN)/pip install -e ".[$(EXTRAS)]"
	touch $@

install: $(STAMP) ## create .venv (if missing) and install torch, then the package with its extras

test: $(STAMP) ## run the whole test suite (slow tests included)
	$(BIN)/python -m pytest

demo: $(STAMP) ## the main job: write the synthetic store, train Stage 0 on it (cpu profile)
	$(BIN)/vista-synthetic $(DEMO_DATA) --episodes 64
	$(BIN)/vista-train profile=cpu data.path=$(DEMO_DATA)

bench: $(STAMP) ## run every script in benchmarks/ and write benchmarks/results.md
	$(BIN)/python benchmarks/run_all.py

clean: ## remove run outputs (not .venv, not data)
	rm -rf outputs multirun benchmarks/out
