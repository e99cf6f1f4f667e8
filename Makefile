# valve_torchrl: `make help` lists the targets. Every target bootstraps .venv when it is missing.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export WANDB_MODE ?= offline
export OMP_NUM_THREADS ?= 2

.DEFAULT_GOAL := help
.PHONY: help venv test test-all lint bench clean train curriculum sweeps tune tune-accept \
        reproduce reproduce-quick reproduce-seeds reproduce-train reproduce-eval reproduce-stability \
        reproduce-frontier reproduce-report reproduce-seeds-frontier

# The reproduce pipeline: each step is its own target and writes under $(REPRO); a finished step
# is not run again (make's own file targets), and no step overwrites another run's results.
# A step killed at any point continues when make runs again: training, evaluation and stability pass
# resume=true (training from its last checkpoint; evaluation and stability skip finished jobs), the
# frontier step skips experiments with a frontier.json, and the report is rebuilt whole.
REPRO ?= runs/reproduce
SCALE ?= 1.0
SEED ?= 0
SEEDS ?= 0,1,2,3,4
SEEDS_DIR ?= runs/reproduce-seeds
EXPERIMENTS := expt1_constant,expt1_doe,expt2_benchmark,expt3a_noise_reference,expt3b_noise_plant_input,expt3c_noise_plant_output,expt4_vibration,expt5_arbitrary,expt6_perturbation
QUIET := train.progress=false
TRAIN_ARGS ?=
BUDGET ?= 1.0
LAUNCHER ?= joblib
TRIALS ?= 24
# A sweep resumes in its own directory: make sweep-X again continues it (finished jobs are skipped).
SWEEP_DIR = runs/multirun/sweep-$*_b$(BUDGET)
TIMED = $(BIN)/python -m valve_torchrl.reporting.timed --dir $(REPRO) --step

help: ## List the targets
	@grep -hE '^[a-zA-Z0-9_%-]+:.*?## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*?## "}; {printf "  \033[36m%-18s\033[0m %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip
	# torch first, pinned: its CPU wheel lies on disk; a bare `torch` would pull a CUDA build.
	$(BIN)/python -m pip install torch==2.13.0
	$(BIN)/python -m pip install -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP) ## Create .venv and install the package (torch 2.13.0 first)

# The fast suite runs on TEST_WORKERS pytest-xdist workers (CI's machine has 2 cores), each test
# file on one worker (its module fixtures built once), one OpenMP thread per worker (two threads
# per worker on 2 cores spin-wait against each other). TEST_WORKERS=0: one process, as before.
TEST_WORKERS ?= 2
test: $(STAMP) ## Fast test suite (what CI runs)
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile)

test-all: $(STAMP) ## Fast and slow (end-to-end) tests
	$(BIN)/python -m pytest -q -m "slow or not slow"

lint: $(STAMP) ## ruff
	$(BIN)/ruff check valve_torchrl tests benchmarks

bench: $(STAMP) ## All benchmarks (print figures, write benchmarks/results/*.json)
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done

train: $(STAMP) ## One stage: make train ARGS="grade=I_1 agent=ddpg_paper seed=0"
	$(BIN)/python -m valve_torchrl.train $(ARGS)

curriculum: $(STAMP) ## The graded curriculum for one seed: make curriculum ARGS="seed=1"
	$(BIN)/python -m valve_torchrl.train curriculum=graded $(ARGS)

sweeps: ## List the sensitivity sweeps of conf/sweep/ (run one with make sweep-<name>)
	@for f in conf/sweep/*.yaml; do printf "  sweep-%-16s %s\n" $$(basename $$f .yaml) "$$(sed -n 2p $$f | cut -c3-)"; done

sweep-%: $(STAMP) ## One sweep of conf/sweep/ and its table: make sweep-reward_scale [BUDGET=0.2] [LAUNCHER=submitit_slurm]
	status=0; $(BIN)/python -m valve_torchrl.train -m sweep=$* curriculum.budget_scale=$(BUDGET) hydra/launcher=$(LAUNCHER) \
	  resume=true $(QUIET) $(ARGS) hydra.sweep.dir=$(SWEEP_DIR) || status=$$?; \
	$(BIN)/python -m valve_torchrl.report reproduce_dir=null sweep_dir=$(SWEEP_DIR) && exit $$status

tune: $(STAMP) ## Optuna search at grade I, best trial -> <search dir>/tuned.yaml: make tune [TRIALS=24] [BUDGET=1.0]
	dir=runs/multirun/tune_b$(BUDGET)_$$(date +%Y-%m-%d_%H-%M-%S); \
	$(BIN)/python -m valve_torchrl.train hparams_search=grade1_optuna hydra.sweeper.n_trials=$(TRIALS) \
	  curriculum.budget_scale=$(BUDGET) $(QUIET) $(ARGS) hydra.sweep.dir=$$dir && \
	echo "best trial: $$dir/tuned.yaml; make tune-accept SEARCH=$$dir makes it agent=tuned"

# The search writes its best trial into its own directory (library code never writes conf/);
# this step, run by hand after looking at the result, makes it the committed agent=tuned.
TUNED ?= conf/agent/tuned.yaml
tune-accept: ## Copy a search's best trial to conf/agent/tuned.yaml: make tune-accept SEARCH=runs/multirun/tune_...
	@test -n "$(SEARCH)" || { echo "usage: make tune-accept SEARCH=<the search's directory>"; exit 2; }
	@test -f "$(SEARCH)/tuned.yaml" || { echo "$(SEARCH)/tuned.yaml: no such file (did the search finish?)"; exit 1; }
	cp "$(SEARCH)/tuned.yaml" "$(TUNED)"

reproduce: $(STAMP) ## The paper end to end: train, every experiment, stability, report (runs/reproduce)
	$(MAKE) reproduce-report REPRO=runs/reproduce SCALE=1.0

reproduce-quick: $(STAMP) ## The same pipeline at curriculum.budget_scale=0.05 (runs/reproduce-quick)
	$(MAKE) reproduce-report REPRO=runs/reproduce-quick SCALE=0.05

reproduce-train: $(REPRO)/train/policy.pt ## Pipeline step 1: the graded curriculum
$(REPRO)/train/policy.pt: | $(STAMP)
	$(TIMED) train -- $(BIN)/python -m valve_torchrl.train curriculum=graded curriculum.budget_scale=$(SCALE) seed=$(SEED) \
	  resume=true $(QUIET) $(TRAIN_ARGS) hydra.run.dir=$(REPRO)/train

reproduce-eval: $(REPRO)/eval/.done ## Pipeline step 2: every experiment with ddpg, pid and capaci
$(REPRO)/eval/.done: $(REPRO)/train/policy.pt
	$(TIMED) evaluate -- $(BIN)/python -m valve_torchrl.evaluate -m experiment=$(EXPERIMENTS) controllers=[pid,ddpg,capaci] \
	  policy=$(REPRO)/train/policy.pt resume=true hydra.sweep.dir=$(REPRO)/eval 'hydra.sweep.subdir=$${experiment}'
	touch $@

reproduce-stability: $(REPRO)/stability/.done ## Pipeline step 3: stability of the policy and the PID
$(REPRO)/stability/.done: $(REPRO)/train/policy.pt
	$(TIMED) stability_ddpg -- $(BIN)/python -m valve_torchrl.stability policy=$(REPRO)/train/policy.pt \
	  resume=true hydra.run.dir=$(REPRO)/stability/ddpg
	$(TIMED) stability_pid -- $(BIN)/python -m valve_torchrl.stability controller=pid resume=true \
	  hydra.run.dir=$(REPRO)/stability/pid
	touch $@

# The tracking-wear front (issue 13) of the experiments the report's headline reads, with the trained
# policy overlaid: one frontier multirun into $(REPRO)/frontier/<experiment>/. An experiment that has
# its frontier.json is skipped; one whose frontier.json predates the policy (a retrained policy) is
# refused, as the evaluation step refuses one, and left as it is. FRONTIER_ARGS: frontier overrides.
FRONTIER_EXPERIMENTS := expt1_constant,expt2_benchmark,expt5_arbitrary
# A frontier run without frontier.json (written last) was killed: its other files are partial, and
# the app refuses a directory that holds them, so they are cleared before it runs again.
frontier_clear = rm -f $(1)/frontier.csv $(1)/frontier.png $(1)/.frontier.partial.json
FRONTIER_ARGS ?=
reproduce-frontier: $(REPRO)/frontier/.done ## Pipeline step 4: the tracking-wear front of Expt-1, 2 and 5, policy overlaid
$(REPRO)/frontier/.done: $(REPRO)/train/policy.pt
	todo=; for e in $(subst $(comma), ,$(FRONTIER_EXPERIMENTS)); do f=$(REPRO)/frontier/$$e/frontier.json; \
	  if test ! -f $$f; then todo=$$todo$$e,; $(call frontier_clear,$(REPRO)/frontier/$$e); elif test $< -nt $$f; then \
	    echo "$$f predates $< (a retrained policy?): move $(REPRO)/frontier/$$e away to redo it" >&2; exit 1; fi; \
	done; \
	test -z "$$todo" || $(TIMED) frontier -- $(BIN)/python -m valve_torchrl.frontier -m experiment=$${todo%,} \
	  'policies=[$<]' $(FRONTIER_ARGS) hydra.sweep.dir=$(REPRO)/frontier 'hydra.sweep.subdir=$${experiment}'
	touch $@

reproduce-report: $(REPRO)/eval/.done $(REPRO)/stability/.done $(REPRO)/frontier/.done ## Pipeline step 5: report.md and report.html
	$(TIMED) report -- $(BIN)/python -m valve_torchrl.report reproduce_dir=$(REPRO)

# The seeds study: train both arms over SEEDS, then one evaluate multirun over SEEDS_EXPERIMENTS per
# final policy (and one for the PID) into $(SEEDS_DIR)/eval/<arm>_s<seed>/<experiment>/, the
# stability of each policy, every policy on the tracking-wear front (reproduce-seeds-frontier), and
# the aggregate, which reads those results from disk. Every step skips what is already there, so
# running it again continues a killed study.
SEEDS_EXPERIMENTS ?= expt1_constant,expt2_benchmark,expt5_arbitrary
SEEDS_EVAL_ARGS ?=
comma := ,
# $(call seeds_eval,<name>,<evaluate overrides>): the experiments <name> lacks, as one multirun.
define seeds_eval
todo=$$(for e in $(subst $(comma), ,$(SEEDS_EXPERIMENTS)); do test -f $(SEEDS_DIR)/eval/$(1)/$$e/metrics.json || printf '%s,' $$e; done); \
test -z "$$todo" || $(BIN)/python -m valve_torchrl.evaluate -m experiment=$${todo%,} $(2) figures=false \
  $(SEEDS_EVAL_ARGS) hydra.sweep.dir=$(SEEDS_DIR)/eval/$(1) 'hydra.sweep.subdir=$${experiment}'
endef

# Training: one process per arm, the two side by side, each training its SEEDS (consecutive) as
# that many agents at once (train.agents; each agent's run in <arm job>/<i>_seed:<s>/).
SEEDS_WORDS = $(subst $(comma), ,$(SEEDS))
reproduce-seeds: $(STAMP) ## Both arms x 5 seeds: train, evaluate, stability, then the aggregate table (runs/reproduce-seeds)
	@test "$(SEEDS)" = "$$(seq -s, $(firstword $(SEEDS_WORDS)) $(lastword $(SEEDS_WORDS)))" || \
	  { echo "SEEDS=$(SEEDS): give consecutive seeds (they train as agents of one process)"; exit 2; }
	$(BIN)/python -m valve_torchrl.reporting.timed --dir $(SEEDS_DIR) --step train -- \
	  $(BIN)/python -m valve_torchrl.train -m curriculum=graded,direct seed=$(firstword $(SEEDS_WORDS)) \
	  train.agents=$(words $(SEEDS_WORDS)) resume=true hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1 \
	  $(QUIET) $(TRAIN_ARGS) hydra.sweep.dir=$(SEEDS_DIR)/train
	$(call seeds_eval,pid,controllers=[pid])
	set -o pipefail; $(BIN)/python -m valve_torchrl.reporting.results training-runs $(SEEDS_DIR)/train | \
	while IFS=$$'\t' read -r name dir; do \
	  { $(call seeds_eval,$$name,controllers=[ddpg] policy=$$dir/policy.pt); } </dev/null || exit 1; \
	  test -f $(SEEDS_DIR)/stability/$$name/stability.json || $(BIN)/python -m valve_torchrl.stability \
	    policy=$$dir/policy.pt hydra.run.dir=$(SEEDS_DIR)/stability/$$name </dev/null || exit 1; \
	done
	$(MAKE) reproduce-seeds-frontier
	$(BIN)/python -m valve_torchrl.report seeds_dir=$(SEEDS_DIR) reproduce_dir=null

# Every seed's policy on the tracking-wear front of SEEDS_EXPERIMENTS (one marker per arm; the
# aggregate's distance to the front reads the fronts): one frontier multirun into
# $(SEEDS_DIR)/frontier/<experiment>/, with the evaluations' SEEDS_EVAL_ARGS (the front must simulate
# what the evaluations did) and FRONTIER_ARGS. An experiment that has its frontier.json is skipped;
# one older than a policy (a seed added or retrained) is refused: move it away to redraw it.
reproduce-seeds-frontier: $(STAMP) ## Seeds study step: every seed's policy on one frontier plot per experiment
	set -o pipefail; policies=$$($(BIN)/python -m valve_torchrl.reporting.results training-runs $(SEEDS_DIR)/train | \
	  while IFS=$$'\t' read -r name dir; do printf '%s/policy.pt,' "$$dir"; done); \
	test -n "$$policies" || { echo "no finished training run under $(SEEDS_DIR)/train" >&2; exit 1; }; \
	todo=; for e in $(subst $(comma), ,$(SEEDS_EXPERIMENTS)); do f=$(SEEDS_DIR)/frontier/$$e/frontier.json; \
	  if test ! -f $$f; then todo=$$todo$$e,; $(call frontier_clear,$(SEEDS_DIR)/frontier/$$e); continue; fi; \
	  for p in $${policies//,/ }; do if test $$p -nt $$f; then \
	    echo "$$f predates $$p (a seed added or retrained): move $(SEEDS_DIR)/frontier/$$e away to redraw it" >&2; \
	    exit 1; fi; done; \
	done; \
	test -z "$$todo" || $(BIN)/python -m valve_torchrl.frontier -m experiment=$${todo%,} "policies=[$${policies%,}]" \
	  $(SEEDS_EVAL_ARGS) $(FRONTIER_ARGS) hydra.sweep.dir=$(SEEDS_DIR)/frontier 'hydra.sweep.subdir=$${experiment}'

clean: ## Remove caches (keeps .venv and runs/)
	rm -rf .pytest_cache .ruff_cache build *.egg-info
	find . -name __pycache__ -prune -exec rm -rf {} +
