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
        reproduce-frontier reproduce-report reproduce-seeds-frontier reproduce-seeds-policy studies study-eval-one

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
	  tr '\t' ' ' | xargs -r -P $(SEEDS_POST_JOBS) -L 1 sh -c \
	  '$(MAKE) --no-print-directory reproduce-seeds-policy SEEDS_RUN_NAME="$$1" SEEDS_RUN_DIR="$$2"' _
	$(MAKE) reproduce-seeds-frontier
	$(BIN)/python -m valve_torchrl.report seeds_dir=$(SEEDS_DIR) reproduce_dir=null

# One training run's evaluations and stability (SEEDS_RUN_NAME, SEEDS_RUN_DIR), what is missing of
# them; reproduce-seeds runs SEEDS_POST_JOBS of these side by side (each is one process at a time,
# mostly its start-up: about 18 s a policy here).
SEEDS_POST_JOBS ?= 2
reproduce-seeds-policy: $(STAMP)
	$(call seeds_eval,$(SEEDS_RUN_NAME),controllers=[ddpg] policy=$(SEEDS_RUN_DIR)/policy.pt)
	test -f $(SEEDS_DIR)/stability/$(SEEDS_RUN_NAME)/stability.json || $(BIN)/python -m valve_torchrl.stability \
	  policy=$(SEEDS_RUN_DIR)/policy.pt hydra.run.dir=$(SEEDS_DIR)/stability/$(SEEDS_RUN_NAME)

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

# The studies (issues 14 and 15, README "Studies"): a study is a list of sweep files of conf/sweep/,
# each trained into $(STUDY_DIR)/train/<sweep>/ (one Hydra multirun; STUDY_JOBS joblib workers, one
# torch thread each), then every finished policy evaluated on STUDY_EXPERIMENTS under its own valve
# model and, for the author's unclipped valve, also clipped (study-eval-X), the PI front once per
# valve model (study-frontier-X), and the aggregate, its tables and figures (study-report-X). Arms
# are the jobs' overrides minus the seed. Every step skips what is already there: run it again to
# continue a killed study.
# The sweeps' budget (curriculum.budget_scale) is the study's STUDY_BUDGET_X, the budget the README
# reports them at, unless BUDGET is given (make study-wear BUDGET=1.0). A sweep at another budget
# trains into train/<sweep>_b<BUDGET>/, beside the reported one: never into it (a raised budget
# would extend its finished runs in place); the listed runs (STUDY_RUNS_X) with a budget of their
# own are then not trained (the study's full-budget runs: hours). BUDGET is compared as written
# (0.2, not 0.20). `make -n study-X` still runs the lines that name $(MAKE) (as GNU make does),
# their sub-makes dry too; reporting.timed records no step time under -n.
STUDY_SWEEPS_wear := wear_obs wear_action wear_reward wear_combo wear_algo wear_caps wear_history wear_history_reward wear_confirm wear_confirm_residual wear_travel_budget wear_deadband wear_residual_algo wear_deadband_price
STUDY_SWEEPS_reading := reading_author reading_ablation
STUDY_BUDGET_wear := 0.2
STUDY_BUDGET_reading := 0.2
# Runs of a study outside its sweeps, after them: one line each, <directory under train/>
# <curriculum.budget_scale, or - for the sweeps' budget> <train overrides>, the seeds as agents of
# one process (train.agents: each agent its seed's separate run, bit for bit, with the default
# per_agent matmul; batched rounds differently and is named in the arm). With these lines,
# `make study-wear` and `make study-reading` train every run the README reports (README "Studies").
# The wear study: the confirmations at the full budget (5 seeds of its leading arms) and three arms
# of its screen that no sweep file spans.
define STUDY_RUNS_wear
wear_confirm_full 1.0 sweep=wear_obs obs=history,valve_position seed=0 train.agents=5
wear_residual_full 1.0 sweep=wear_confirm_residual seed=0 train.agents=5
wear_history_reward_full 1.0 sweep=wear_history_reward reward.travel_weight=0.01 seed=0 train.agents=5
wear_travel_budget_full 1.0 sweep=wear_travel_budget reward.travel_budget=0.135 seed=0 train.agents=5
wear_deadband_full 1.0 sweep=wear_deadband reward.deadband=1 reward.travel_weight=0.01 seed=0 train.agents=5
wear_deadband_price_full 1.0 sweep=wear_deadband_price reward.deadband=0.5 reward.travel_weight=0.03 seed=0 train.agents=5
wear_deadband_budget 0.2 sweep=wear_deadband_price reward.deadband=0.5 reward.travel_weight=0.03 reward.travel_budget=0.135 seed=0 train.agents=3
wear_travel_budget_lr 0.2 sweep=wear_travel_budget reward.travel_dual_lr=0.01,0.003 reward.travel_budget=0.135,0.27 seed=0 train.agents=3
wear_travel_budget_residual 0.2 sweep=wear_travel_budget action=residual_pi reward.travel_budget=0.135,0.27 seed=0 train.agents=3
endef
export STUDY_RUNS_wear
# The reading study: item 8 alone (the author's schedule, one env and one update a step: about
# 1.4 h of a core a seed at the full budget) at 0.2 and at the full budget (seed 0 alone, seeds 1-2
# as one process, as it ran), the author's MDP (author_code_rounds) and the ablation's items 1-7 at
# the full budget, and the whole author_code reading (all eight items, the schedule included),
# graded and direct, 5 seeds as one batched process each (the schedule's one-sample updates are
# the cost), at the full budget and at the sweeps' 0.2: about 20 h of the 2 cores in all, the
# full-budget direct arm about 4.4 h of them. reading_author_full ran without sweep=, as its arm's
# name in the tables says; the others with their sweep file.
define STUDY_RUNS_reading
reading_ablation_schedule_02 0.2 sweep=reading_ablation reading=author_schedule seed=0 train.agents=3
reading_author_full 1.0 curriculum=graded reading=author_code_rounds seed=0 train.agents=5
reading_author_direct_full 1.0 sweep=reading_author curriculum=direct seed=0 train.agents=5
reading_ablation_full 1.0 sweep=reading_ablation reading=author_head,author_obs_norm,author_valve,author_keep,author_reset,author_exploration,author_stop seed=0 train.agents=3
reading_ablation_schedule_full 1.0 sweep=reading_ablation reading=author_schedule seed=0
reading_ablation_schedule_full_s12 1.0 sweep=reading_ablation reading=author_schedule seed=1 train.agents=2
reading_author_code_full 1.0 reading=author_code curriculum=graded seed=0 train.agents=5 train.agents_matmul=batched
reading_author_code_direct_full 1.0 reading=author_code curriculum=direct seed=0 train.agents=5 train.agents_matmul=batched
reading_author_code_02 0.2 reading=author_code curriculum=graded seed=0 train.agents=5 train.agents_matmul=batched
reading_author_code_direct_02 0.2 reading=author_code curriculum=direct seed=0 train.agents=5 train.agents_matmul=batched
endef
export STUDY_RUNS_reading
STUDY_ROOT ?= runs
STUDY_DIR = $(STUDY_ROOT)/study-$*
STUDY_JOBS ?= 2
# The aggregate reads these three (analysis.study.EXPERIMENTS): not a make variable to override.
override STUDY_EXPERIMENTS := expt1_constant,expt2_benchmark,expt5_arbitrary
STUDY_EVAL_ARGS ?=
# The seeds study's fronts are the clipped valve's at the default settings: the frontier step copies
# one instead of recomputing it when its PID equals the study's PID evaluation (the same experiment).
FRONT_FROM ?= $(SEEDS_DIR)/frontier
FRONT_FROM_VALVE := clipped
# The author's unclipped valve bounds no command, so a PI above the loop's ultimate gain (Kp about 26
# on the nominal FOPTD) diverges (NaN) instead of limit-cycling between the end stops: that valve's
# front is the stable part of the default grid, Kp up to 20 (32 log-spaced gains, Ki as the default).
FRONT_ARGS_unclipped := frontier.grid.Kp=$${geomspace:0.02,20,32}
STUDY_RESULTS = $(BIN)/python -m valve_torchrl.reporting.results
STUDY_TIMED = $(BIN)/python -m valve_torchrl.reporting.timed --dir $(STUDY_DIR) --step
# How a study trains (its sweeps and its listed runs alike): a resumable multirun, after the run's own overrides
# The sweeps' budget: BUDGET when given (command line or environment), else the study's reported
# one; and the suffix of their directories when it is not the reported one.
STUDY_BUDGET = $(or $(if $(filter command line environment,$(origin BUDGET)),$(strip $(BUDGET))),$(STUDY_BUDGET_$*))
STUDY_SUFFIX = $(if $(filter $(STUDY_BUDGET_$*),$(STUDY_BUDGET)),,_b$(STUDY_BUDGET))
STUDY_TRAIN_OPTS = resume=true hydra/launcher=joblib hydra.launcher.n_jobs=$(STUDY_JOBS) threads=1 $(QUIET) $(TRAIN_ARGS)

studies: ## List the studies and their sweeps (run one with make study-<name>)
	@$(foreach s,wear reading,printf "  study-%-10s %s\n" $(s) "$(STUDY_SWEEPS_$(s))";)

study-%: $(STAMP) ## A study (study-wear: issue 15; study-reading: issue 14): train, evaluate, fronts, aggregate [BUDGET=the study's]
	@test -n "$(STUDY_SWEEPS_$*)" || { echo "study-$*: no such study (make studies lists them)"; exit 2; }
	for s in $(STUDY_SWEEPS_$*); do \
	  $(STUDY_TIMED) train_$${s}$(STUDY_SUFFIX) -- $(BIN)/python -m valve_torchrl.train -m sweep=$$s curriculum.budget_scale=$(STUDY_BUDGET) \
	    $(STUDY_TRAIN_OPTS) hydra.sweep.dir=$(STUDY_DIR)/train/$${s}$(STUDY_SUFFIX) || exit 1; \
	done
	printf '%s\n' "$$STUDY_RUNS_$*" | while read -r name budget over; do \
	  test -n "$$name" || continue; \
	  if test "$$budget" = -; then budget=$(STUDY_BUDGET); name=$${name}$(STUDY_SUFFIX); \
	  elif test -n "$(STUDY_SUFFIX)"; then \
	    echo "study-$*: $$name not trained: it runs at its own budget ($$budget), as reported; BUDGET=$(STUDY_BUDGET) trains the sweeps" >&2; \
	    continue; fi; \
	  $(STUDY_TIMED) train_$$name -- $(BIN)/python -m valve_torchrl.train -m $$over curriculum.budget_scale=$$budget \
	    $(STUDY_TRAIN_OPTS) hydra.sweep.dir=$(STUDY_DIR)/train/$$name </dev/null || exit 1; \
	done
	$(STUDY_TIMED) evaluate -- $(MAKE) --no-print-directory study-eval-$*
	$(STUDY_TIMED) frontier -- $(MAKE) --no-print-directory study-frontier-$*
	$(STUDY_TIMED) aggregate -- $(MAKE) --no-print-directory study-report-$*

study-eval-%: $(STAMP) ## Study step 2: every finished policy (and the PID) on STUDY_EXPERIMENTS, per valve model
	set -o pipefail; $(STUDY_RESULTS) study-evaluations $(STUDY_DIR) | tr '\t' '\n' | \
	  xargs -r -d '\n' -n 2 -P $(STUDY_JOBS) sh -c \
	  'STUDY_EVAL_DIR="$$1" STUDY_EVAL_OVERRIDES="$$2" $(MAKE) --no-print-directory study-eval-one' _

# One evaluation a study lacks (environment STUDY_EVAL_DIR, STUDY_EVAL_OVERRIDES: a line of
# study-evaluations); study-eval-X runs STUDY_JOBS of them side by side (each one process: about 8 s
# on a quiet machine, mostly start-up; 25-30 s beside two trainings). The overrides are the shell's variable, split into words as the line was
# written (set -f: no globbing of [ddpg]), never expanded by make or reparsed by the shell.
export STUDY_EVAL_DIR STUDY_EVAL_OVERRIDES
study-eval-one: $(STAMP)
	set -f; $(BIN)/python -m valve_torchrl.evaluate -m experiment=$(STUDY_EXPERIMENTS) $$STUDY_EVAL_OVERRIDES \
	  figures=false resume=true $(STUDY_EVAL_ARGS) hydra.sweep.dir="$$STUDY_EVAL_DIR" 'hydra.sweep.subdir=$${experiment}'

study-frontier-%: $(STAMP) ## Study step 3 (after study-eval-X): the PI front of each experiment once per valve model (reused from FRONT_FROM where equal)
	set -o pipefail; set -f; $(STUDY_RESULTS) study-valves $(STUDY_DIR) | \
	while IFS=$$'\t' read -r valve keys; do \
	  case $$valve in unclipped) extra='$(FRONT_ARGS_unclipped)';; *) extra=;; esac; \
	  todo=; for e in $(subst $(comma), ,$(STUDY_EXPERIMENTS)); do d=$(STUDY_DIR)/frontier/$$valve/$$e; \
	    test -f $$d/frontier.json && continue; \
	    if test $$valve = $(FRONT_FROM_VALVE) && test -f $(FRONT_FROM)/$$e/frontier.json && \
	      $(STUDY_RESULTS) front-matches $(FRONT_FROM)/$$e/frontier.json $(STUDY_DIR)/eval/pid/$$valve/$$e/metrics.json; then \
	      mkdir -p $$d && cp $(FRONT_FROM)/$$e/frontier.csv $$d/ && cp $(FRONT_FROM)/$$e/frontier.json $$d/frontier.json.part && \
	      mv $$d/frontier.json.part $$d/frontier.json || exit 1; \
	      echo "$$d: the front of $(FRONT_FROM)/$$e (its PID is the study's PID evaluation)"; \
	    else todo=$$todo$$e,; $(call frontier_clear,$$d); fi; \
	  done; \
	  test -z "$$todo" || $(BIN)/python -m valve_torchrl.frontier -m experiment=$${todo%,} reading=paper_text $$keys $$extra \
	    $(STUDY_EVAL_ARGS) $(FRONTIER_ARGS) hydra.sweep.dir=$(STUDY_DIR)/frontier/$$valve 'hydra.sweep.subdir=$${experiment}' \
	    </dev/null || exit 1; \
	done

study-report-%: $(STAMP) ## Study step 4 (after study-frontier-X): the aggregate (aggregate.{json,md}, the front figures) from disk
	$(BIN)/python -m valve_torchrl.report study_dir=$(STUDY_DIR) reproduce_dir=null

clean: ## Remove caches (keeps .venv and runs/)
	rm -rf .pytest_cache .ruff_cache build *.egg-info
	find . -name __pycache__ -prune -exec rm -rf {} +
