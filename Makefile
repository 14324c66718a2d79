# coevolve: the commands a researcher types. `make install` then `make test`.
VENV   ?= .venv
PY     := $(VENV)/bin/python
PYTHON ?= python3.11
SWEEPS ?=

.PHONY: install test lint bench demo paper plan figures study-decay study study-cheetah study-chain7 study-all results slurm-install slurm-up slurm-down clean

install: ## create .venv and install coevolve with its dev extra
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make install PYTHON=...)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip 'setuptools>=77'  # the build requirement, for builds without isolation too
	$(PY) -m pip install --quiet -e '.[dev]'

TEST_WORKERS ?= 2
test: ## the whole test suite on TEST_WORKERS processes (Slurm tests skip when no local cluster can be started)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

lint:
	$(VENV)/bin/ruff check .

bench: ## speed figures; writes bench.json
	$(PY) -m bench

# Local parallel sweeps by default (one run per core, evaluation.workers = the cores left to it);
# on a cluster: make paper LAUNCHER=hydra/launcher=slurm_paper
LAUNCHER ?= hydra/launcher=local
SEEDS    ?= range(20)

demo: ## walker: fixed and co-evolving, then pre-evolved; 2 seeds; demo budget; then the figures (~4 min on 2 cores)
	$(PY) -m coevolve -m robot=walker condition=fixed,coevolving seed=0,1 budget=demo $(LAUNCHER)
	$(PY) -m coevolve -m robot=walker condition=pre_evolved condition.source_sweep=multirun/demo \
		seed=0,1 budget=demo $(LAUNCHER)
	$(MAKE) figures SWEEPS=multirun/demo

# make paper's three sweeps, one after another (pre-evolved needs the co-evolving runs); make plan
# projects the same three
PAPER_1 = robot=walker,cheetah condition=fixed,coevolving seed='$(SEEDS)' budget=paper
PAPER_2 = robot=chain7,chain13 condition=coevolving seed='$(SEEDS)' budget=paper
PAPER_3 = robot=walker,cheetah,chain7,chain13 condition=pre_evolved \
	condition.source_sweep=multirun/paper seed='$(SEEDS)' budget=paper

paper: ## the whole campaign at paper budget (1e8 steps per run): 200 runs, days on one machine
	$(PY) -m coevolve -m $(PAPER_1) $(LAUNCHER)
	$(PY) -m coevolve -m $(PAPER_2) $(LAUNCHER)
	$(PY) -m coevolve -m $(PAPER_3) $(LAUNCHER)
	$(MAKE) figures SWEEPS=multirun/paper

# cores of the machine the campaign would run on (default: this one's); WORKERS: cores per run
CORES   ?= $(shell nproc)
WORKERS ?= 1

plan: ## what make paper will cost: runs, steps, core-hours, wall time on CORES cores
	$(PY) -m coevolve.plan $(PAPER_1) --then $(PAPER_2) --then $(PAPER_3) --cores $(CORES) \
		--workers $(WORKERS)

# The reproduction study (docs/results.md), committed under results/. Each target resumes where it
# stopped; run it at low priority: nice -n 19 make study-decay
RESULTS ?= results
DECAY_STEPS ?= 2000000

study-decay: ## study step 1: L1 vs L2 weight decay; walker fixed/co-evolving, seeds 0-4, 2e6 steps
	$(MAKE) -j2 study-decay-l1 study-decay-l2

# one sweep per decay, side by side, one run at a time each on one core (no worker messages)
study-decay-%:
	$(PY) -m coevolve -m robot=walker condition=fixed,coevolving seed='range(5)' budget=study \
		budget.steps=$(DECAY_STEPS) es.decay=$* evaluation.workers=1 \
		hydra.sweep.dir=$(RESULTS)/decay/$*

STUDY_STEPS ?= 5000000
# the paper's 20 seeds (seeds 0-9 were the first milestone; 10-19 join them, never more)
STUDY_SEEDS ?= range(20)
DECAY := $(shell $(PY) -c "from coevolve.evolution.es import ESSettings; print(ESSettings().decay)" 2>/dev/null)

study: ## study step 2: walker fixed/co-evolving/pre-evolved, seeds STUDY_SEEDS (0-19), to STUDY_STEPS (5e6), then results
	@test -d $(RESULTS)/decay/$(DECAY) || { echo "run make study-decay first"; exit 1; }
	@# seeds 0-4 of fixed/co-evolving are the decay ablation's runs of the default decay, continued
	@for c in fixed coevolving; do for s in 0 1 2 3 4; do d=$(RESULTS)/study/walker/$$c/seed_$$s; \
		test -e $$d || { mkdir -p $$(dirname $$d) && cp -r $(RESULTS)/decay/$(DECAY)/walker/$$c/seed_$$s $$d; }; \
		done; done
	$(PY) -m coevolve -m robot=walker condition=fixed,coevolving seed='$(STUDY_SEEDS)' budget=study \
		budget.steps=$(STUDY_STEPS) hydra.sweep.dir=$(RESULTS)/study $(LAUNCHER)
	@# pre-evolved bodies come from the co-evolving runs at the study's final budget only
	if [ $(STUDY_STEPS) -ge 5000000 ]; then $(PY) -m coevolve -m robot=walker condition=pre_evolved \
		condition.source_sweep=$(RESULTS)/study seed='$(STUDY_SEEDS)' budget=study \
		budget.steps=$(STUDY_STEPS) hydra.sweep.dir=$(RESULTS)/study $(LAUNCHER); fi
	$(MAKE) results

# before a stage, how its robot's episodes end (issue 16): fixed and co-evolving seed 0 at the
# study's settings for ~300 generations, their best individuals' re-test episodes and the rules
# that ended them. A robot that never falls, or falls at once, is a bug to find first.
CHECK_STEPS ?= 600000
study-check-%: ## before study stage 2 or 3: robot %, fixed and co-evolving seed 0 to CHECK_STEPS, and how their episodes end
	$(PY) -m coevolve -m robot=$* condition=fixed,coevolving seed=0 budget=study \
		budget.steps=$(CHECK_STEPS) hydra.sweep.dir=$(RESULTS)/checks $(LAUNCHER)
	$(PY) -m analysis.showcase $(RESULTS)/checks/$* --out docs/results/checks/$*

# stages 2 and 3 of the study (issue 16): HalfCheetah (fixed, co-evolving, then pre-evolved) and
# the 7-element chain (co-evolving, then pre-evolved: the paper runs no fixed chains), seeds 0-9
ROBOT_SEEDS ?= range(10)
study-cheetah: ## study stage 2: cheetah fixed/co-evolving then pre-evolved, seeds 0-9, to STUDY_STEPS, then results
	$(PY) -m coevolve -m robot=cheetah condition=fixed,coevolving seed='$(ROBOT_SEEDS)' \
		budget=study budget.steps=$(STUDY_STEPS) hydra.sweep.dir=$(RESULTS)/study $(LAUNCHER)
	$(MAKE) study-pre-evolved-cheetah

study-chain7: ## study stage 3: chain7 co-evolving then pre-evolved, seeds 0-9, to STUDY_STEPS, then results
	$(PY) -m coevolve -m robot=chain7 condition=coevolving seed='$(ROBOT_SEEDS)' \
		budget=study budget.steps=$(STUDY_STEPS) hydra.sweep.dir=$(RESULTS)/study $(LAUNCHER)
	$(MAKE) study-pre-evolved-chain7

# the whole study in its order, from wherever it stands: finished runs are kept, interrupted
# ones resume, and each stage's analysis is regenerated as it ends
study-all: ## the whole study in order (decay ablation, walker 20 seeds, cheetah, chain7), continued from wherever it stands
	$(MAKE) study-decay
	$(MAKE) study
	$(MAKE) study-cheetah
	$(MAKE) study-chain7

study-pre-evolved-%:
	$(PY) -m coevolve -m robot=$* condition=pre_evolved condition.source_sweep=$(RESULTS)/study \
		seed='$(ROBOT_SEEDS)' budget=study budget.steps=$(STUDY_STEPS) \
		hydra.sweep.dir=$(RESULTS)/study $(LAUNCHER)
	$(MAKE) results

# the milestone docs/results.md reports: every run as it stood when it finished MILESTONE steps
# and the seeds its statistics take: every seed (empty) since stage 1 of issue 16 ended on
# 2026-12-18 with all 20 runs of every walker condition finished; RESULT_SEEDS=0-9 gives the
# n = 10 milestone alone
RESULT_SEEDS ?=
MILESTONE ?= $(STUDY_STEPS)
# beside the analysis of every seed, the walker's first-seeds milestone (n = 10) in
# docs/results/n10: the walker only, the one robot whose seeds grew from 10 to 20
FIRST_SEEDS ?= 0-9
results: ## every figure and table of docs/results.md, from the committed runs under results/
	$(PY) -m analysis.ablation $(RESULTS)/decay --key es.decay --out docs/results/decay
	$(PY) -m analysis $(RESULTS)/study --budget $(MILESTONE) $(if $(RESULT_SEEDS),--seeds $(RESULT_SEEDS)) --out docs/results
	$(if $(RESULT_SEEDS),,$(PY) -m analysis $(RESULTS)/study/walker --budget $(MILESTONE) --seeds $(FIRST_SEEDS) --out docs/results/n10)
	$(PY) -m analysis.showcase $(RESULTS)/study --budget $(MILESTONE) $(if $(RESULT_SEEDS),--seeds $(RESULT_SEEDS)) --out docs/results/robots
	$(PY) -m analysis.embed docs/results.md

figures: ## statistics, figures and report.md from sweeps (SWEEPS="dir ..."; default multirun/paper if present, else multirun/demo)
	$(PY) -m analysis $(or $(SWEEPS),$(wildcard multirun/paper),multirun/demo) --out figures

slurm-install: ## Debian packages for the throw-away local Slurm cluster (root)
	scripts/slurm-local.sh install

slurm-up: ## start the local cluster; then export SLURM_CONF as printed
	scripts/slurm-local.sh up

slurm-down:
	scripts/slurm-local.sh down

clean:
	rm -rf .pytest_cache build *.egg-info
