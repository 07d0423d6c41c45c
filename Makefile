# vista-exp: `make help` lists the targets.
TORCH ?= torch==2.13.0
PYTHON ?= python3
EXTRAS ?= test,plot,sim,import,cluster,docs
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell echo '$(TORCH) $(EXTRAS)' | md5sum | cut -c1-8)
# quick: seed 0 of the study from the shipped prior, on its two tasks (about 20 min on 2 cores); scratch: the same
# from random weights; full: four MT10 tasks from scratch at the cpu profile's steps
DEMO ?= quick
DEMO_DIR ?= outputs/demo$(if $(filter-out quick,$(DEMO)),-$(DEMO))
LIBERO_DIR ?= outputs/libero_spatial
PRIOR_DIR ?= outputs/prior
# the study's starting point: from scratch (default), from the prior (PRIOR=1), or from scratch on MODEL; the prior
# is the repository's copy (experiments/metaworld_prior/prior, which make pretrain publishes) or make pretrain's own
PRIOR ?=
MODEL ?=
PRIOR_SNAPSHOT ?= $(if $(wildcard experiments/metaworld_prior/prior/config.json),experiments/metaworld_prior/prior,$(PRIOR_DIR)/prior)
STUDY_START := $(if $(PRIOR),--prior $(PRIOR_SNAPSHOT),$(if $(MODEL),--model $(MODEL)))
STUDY_DIR ?= outputs/study$(if $(PRIOR),-prior,$(if $(MODEL),-$(MODEL)))
# the CPU profile's size, chosen to finish in about 90 minutes on 2 cores (docs/running.md): 10 demonstrations
# and 4 evaluation episodes per task, 5 simulators (two rounds of 5 tasks: a LIBERO simulator holds about
# 2.3 GiB, so 10 do not fit 24 GiB); with a GPU, 20 demonstrations and the suite's 50 episodes
LIBERO_DEMOS ?= $(if $(filter cpu,$(PROFILE)),10,20)
LIBERO_EPISODES ?= $(if $(filter cpu,$(PROFILE)),4,50)
# with CUDA the single-GPU profile, without it the CPU profile; PROFILE=paper applies the appendix's settings
PROFILE ?= $(shell $(BIN)/python -c "import torch; print('gpu' if torch.cuda.is_available() else 'cpu')" 2>/dev/null || echo cpu)
export MUJOCO_GL ?= egl
RUN_ARGS ?=

TABLE_DIR ?= outputs/libero_table
TABLE_DEMOS ?= 50
# the paper's data is rendered at 256 px (PROFILE=paper); the CPU profile's stores at 128
LIBERO_RENDER ?= $(if $(filter paper,$(PROFILE)),256,128)
LIBERO_SUITES ?= libero_spatial libero_object libero_goal libero_10

.PHONY: help install lint docs test test-slurm coverage demo study pretrain libero-spatial libero-table bench faults mutants clean

help: ## show this help
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "} {printf "  %-16s %s\n", $$1, $$2}'
	@echo "  variables: TORCH=$(TORCH) (set e.g. TORCH=torch for a CUDA build), EXTRAS=$(EXTRAS)"

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install "$(TORCH)"
	$(BIN)/pip install -e ".[$(EXTRAS)]"
	touch $@

install: $(STAMP) ## create .venv (if missing) and install torch, then the package with its extras

lint: $(STAMP) ## ruff: the lint rules and the formatting of pyproject.toml's [tool.ruff] (CI runs it before the tests)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

docs: $(STAMP) ## the documentation site from docs/ into site/ (mkdocs.yml; --strict: a broken link or a page left out of the nav fails)
	$(BIN)/mkdocs build --strict

# two pytest-xdist workers, one core and one torch thread each (tests/conftest.py), a test file per worker at a time
# (its module fixtures are built once), the longest files first (tests/file_seconds.json): 1.41x the serial suite on
# 2 cores (docs/tests.md)
test: $(STAMP) ## run the whole test suite (slow tests included) on 2 workers; the 15 slowest are listed at the end
	$(BIN)/python -m pytest -n 2 --dist loadfile --no-loadscope-reorder --durations=15

test-slurm: $(STAMP) ## the real-SLURM tests alone, after starting a one-node SLURM here (scripts/slurm_local.sh: root, apt, about a minute)
	bash scripts/slurm_local.sh start
	$(BIN)/python -m pytest tests/test_slurm.py tests/test_scale_out.py -k "slurm" --durations=5

# the report comes even when a test fails (coverage's own tracebacks and signal handling fail a few); the exit code is the tests'
coverage: $(STAMP) ## line coverage of src/ over the whole suite, subprocesses included (pyproject's [tool.coverage]); slower than make test
	rm -rf .coverage-data && mkdir -p .coverage-data
	export VISTA_COVERAGE_DIR=$(CURDIR)/.coverage-data; \
	$(BIN)/python -m coverage run -m pytest -q; status=$$?; \
	$(BIN)/python -m coverage combine -q; \
	$(BIN)/python -m coverage report --format=total | sed 's/^/line coverage of src\/vista_exp (%): /'; \
	$(BIN)/python -m coverage report --skip-covered --sort=cover | tail -25; \
	exit $$status

demo: $(STAMP) ## Meta-World (2 tasks): demonstrations -> tracks -> Stages 0-2 -> VISTA and OpenVLA-8step (+ blind) at RHC 8-4 and 8-8 -> report -> README table (CPU, ~20 min, Stage 0 from the shipped prior; DEMO=scratch: from random weights; DEMO=full: 4 tasks, ~40 min); resumable
	$(BIN)/python experiments/metaworld_demo/run_demo.py --design $(DEMO) --out $(DEMO_DIR) $(if $(filter quick,$(DEMO)),--publish) $(if $(RUN_ARGS),-- $(RUN_ARGS))

study: $(STAMP) ## the multi-seed Meta-World study (experiments/metaworld_study): 3 seeds x 4 methods x RHC 8-4/8-8, ablations, verdicts; resumable; PRIOR=1: Stage 0 from make pretrain's prior; MODEL=prismatic_cpu: from scratch on the prior's architecture
	$(BIN)/python experiments/metaworld_study/run_study.py $(STUDY_START) --out $(STUDY_DIR) --publish

pretrain: $(STAMP) ## the prior (experiments/metaworld_prior): MT50 demonstrations -> multi-task Stage 0 from a random snapshot -> held-out check -> snapshot in OpenVLA's layout; resumable
	$(BIN)/python experiments/metaworld_prior/run_pretrain.py --out $(PRIOR_DIR) --publish

libero-spatial: $(STAMP) ## LIBERO-Spatial: demonstrations -> tracks -> VISTA and OpenVLA-8step at 8-4 and 8-8 -> report
	@echo "profile: $(PROFILE) ($(if $(filter command line,$(origin PROFILE)),set on the command line,$(if $(filter gpu,$(PROFILE)),CUDA is available,no CUDA device: the CPU profile; PROFILE=paper for the appendix's settings)))"
	$(BIN)/vista-demos data=libero_spatial demos.per_task=$(LIBERO_DEMOS) data.path=$(LIBERO_DIR)/store
	$(BIN)/vista-run -m experiment=vista,openvla_8step data=libero_spatial eval=libero data.path=$(LIBERO_DIR)/store \
		pipeline.artifacts=$(LIBERO_DIR)/artifacts trainer=$(if $(filter cpu,$(PROFILE)),cpu,gpu) profile=$(PROFILE) logger=csv \
		eval.execute_horizon=4,8 eval.record_vc=true eval.episodes_per_task=$(LIBERO_EPISODES) eval.num_envs=5 \
		hydra.sweep.dir=$(LIBERO_DIR)/runs $(RUN_ARGS)
	$(BIN)/vista-report $(LIBERO_DIR)/runs

libero-table: $(STAMP) ## the paper's LIBERO table: demonstrations of the four suites, then VISTA / OpenVLA-8step / OpenVLA-1step on each at 8-4 -> report
	for suite in $(LIBERO_SUITES); do $(BIN)/vista-demos data=$$suite data.render_size=$(LIBERO_RENDER) demos.per_task=$(TABLE_DEMOS) || exit 1; done
	$(BIN)/vista-run -m experiment=vista,openvla_8step,openvla_1step data=$(shell echo $(LIBERO_SUITES) | tr ' ' ',') eval=libero \
		data.render_size=$(LIBERO_RENDER) eval.execute_horizon=4 pipeline.artifacts=$(TABLE_DIR)/artifacts \
		trainer=$(if $(filter cpu,$(PROFILE)),cpu,gpu) profile=$(PROFILE) logger=csv hydra.sweep.dir=$(TABLE_DIR)/runs $(RUN_ARGS)
	$(BIN)/vista-report $(TABLE_DIR)/runs

bench: $(STAMP) ## run every script in benchmarks/ and write benchmarks/results.md
	$(BIN)/python benchmarks/run_all.py

faults: $(STAMP) ## the fault suite: seeded SIGKILL/SIGTERM trials, and every bad input (validation, planted checkpoint, hostile inputs), as tables in benchmarks/results.md
	$(BIN)/python benchmarks/run_all.py faults bad_inputs

mutants: $(STAMP) ## the mutation check: deliberate one-line bugs, each against its fast tests (section in benchmarks/results.md)
	$(BIN)/python benchmarks/run_all.py mutants

clean: ## remove run outputs (not .venv, not data)
	rm -rf outputs multirun benchmarks/out
