# sabench: `make help` lists the targets. Every target that runs code creates .venv first.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# The default sweep of `make run`: the game-theoretic controller with the GRU live (the defaults of
# conf/config.yaml) over three radii on a small grid.
RUN_ARGS ?= -m radius=0,3,7
# The horizon study of `make horizon` (every estimator on the same held-out trajectories).
HORIZON_ARGS ?= task=horizon -m estimator=gru,goal,kalman,last_action,stationary,oracle
# The controllers' evidence sweep (shortest path, game-theoretic, DQN; paired episodes; the GRU
# estimate live, the default).
CONTROLLER_ARGS ?= -m controller=dijkstra,game,dqn radius=0,3,7 episodes=500
# How `make paper` and `make baseline` launch a preset's jobs: one per core, on this machine.
LAUNCHER ?= hydra/launcher=joblib
# The paper's figures (conf/experiment/) and where `make paper` puts them (and their report, in
# outputs/paper/report/; `make report` makes reports/ from the committed runs in baselines/).
PAPER    := paper_fig4 paper_fig5 paper_fig6
PAPER_OUT = $(foreach e,$(PAPER),outputs/paper/$(e))
# What `make frontier` and `make baseline` add to each frontier preset (one sweep per quoted
# group, same sizes and episodes): fixed r = 0, the blind baseline (every other policy at r = 0
# plays the same episodes, so none is run). The preset and its extras run on seed 0, the
# selection; `python -m sabench.report.confirm` then lists the settings the selection chose
# (per size the widest fixed radius, r* and each family's cheapest setting as safe as the
# widest), and each runs again on FRONTIER_CONFIRM_SEED, other worlds: the confirmation.
FRONTIER_EXTRA := "sensing=fixed radius=0 size=15,30,60"
FRONTIER_CONFIRM_SEED := 1
# The confirmation of `make awareness`: the two regimes its checks read, the two budgets, on a
# second seed (a choice made on seed 0 is confirmed on fresh episodes).
AWARENESS_CONFIRM := seed=1 regime=fixed_r3,periodic_k2 controller.max_risk=0.05,0.01
AWARENESS_CONFIRM_REGION := $(AWARENESS_CONFIRM) size=15
# The end-to-end LSTM policy in the value of awareness: the two regimes its checks read, sizes 15
# and 30, on seed 0 and on seed 1 (paired with the game controller on the same episodes).
AWARENESS_RPPO := controller=recurrent_ppo estimator=none regime=fixed_r3,periodic_k2 size=15,30
# The passes of `make team` and `make baseline` into one folder, one quoted group each: the
# preset (the flow's controllers with the GRU); the DQN trained as one of 8 o-agents among the
# preset's 4 x-agents, its loops broken at decision time (controller.revisit_cost); the
# end-to-end learned policies, which use no estimator.
TEAM_PASSES := "" \
  "controller=dqn controller.env.n_xagents=4 controller.env.n_oagents=8 controller.revisit_cost=1" \
  "controller=ppo_team estimator=none" "controller=recurrent_ppo estimator=none"
# Where `make baseline-check` re-runs the smoke presets (a new folder each time).
ifndef CHECK_DIR
CHECK_DIR := outputs/baseline-check/$(shell date +%Y-%m-%d_%H-%M-%S)
endif

.DEFAULT_GOAL := help
.PHONY: help install run horizon paper trust awareness frontier team team-share bench-pogema train test test-slow test-cluster lint \
	format bench \
	report baseline baseline-check clean

help: ## List the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | grep -v '## MAINTAINERS' | \
	  awk -F':.*## ' '{printf "  make %-16s %s\n", $$1, $$2}'
	@echo "For maintainers (they overwrite committed files in baselines/ and reports/):"
	@grep -E '^[a-zA-Z_-]+:.*## MAINTAINERS' $(MAKEFILE_LIST) | \
	  awk -F':.*## MAINTAINERS: ' '{printf "  make %-16s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "$(PYTHON) not found: set PYTHON=/path/to/python3.11"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	# torch first, pinned to the CPU build (an unpinned torch pulls a CUDA build of several GB)
	$(PY) -m pip install --quiet -c constraints.txt torch==2.13.0
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev,tune]'
	@touch $(STAMP)

install: $(STAMP) ## Create .venv and install sabench with its pinned dependencies

run: $(STAMP) ## Run the default sweep (radius 0, 3, 7 on a small grid), then its report into the sweep's report/
	$(PY) -m sabench.run $(RUN_ARGS)
	$(PY) -m sabench.report

horizon: $(STAMP) ## Run the estimator horizon study (GRU, Kalman, references), then its report into the sweep's report/
	$(PY) -m sabench.run $(HORIZON_ARGS)
	$(PY) -m sabench.report

paper: $(STAMP) ## Run the paper's Figs. 4-6 (resumes if interrupted), then their report into outputs/paper/report/
	@# A failed job never stops the others: the report shows its cell as failed, then make fails.
	status=0; for e in $(PAPER); do \
	  $(PY) -m sabench.run experiment=$$e $(LAUNCHER) progress=false \
	    hydra.sweep.dir=outputs/paper/$$e || status=1; done; \
	$(PY) -m sabench.report $(PAPER_OUT) --out outputs/paper/report || status=1; exit $$status

trust: $(STAMP) ## Run the trust-in-the-loop evidence (trust horizon x belief x estimator, alpha sweep), then its report
	$(PY) -m sabench.run experiment=trust $(LAUNCHER) progress=false hydra.sweep.dir=outputs/trust/trust
	$(PY) -m sabench.run -m estimator=none size=15,30 radius=3 episodes=500 $(LAUNCHER) \
	  progress=false hydra.sweep.dir=outputs/trust/trust
	$(PY) -m sabench.run experiment=trust_alpha $(LAUNCHER) progress=false \
	  hydra.sweep.dir=outputs/trust/alpha
	$(PY) -m sabench.run -m estimator=none size=15,30 radius=3 episodes=500 $(LAUNCHER) \
	  progress=false hydra.sweep.dir=outputs/trust/alpha
	$(PY) -m sabench.report outputs/trust/trust outputs/trust/alpha --out outputs/trust/report
awareness: $(STAMP) ## Run the value of awareness (5 sensing regimes, sizes 15 and 30, every estimator against none, risk budgets, both beliefs; 2,000 paired episodes each), then its report
	$(PY) -m sabench.run experiment=awareness $(LAUNCHER) progress=false hydra.sweep.dir=outputs/awareness
	$(PY) -m sabench.run experiment=awareness_region $(LAUNCHER) progress=false \
	  hydra.sweep.dir=outputs/awareness
	$(PY) -m sabench.run experiment=awareness $(AWARENESS_CONFIRM) $(LAUNCHER) progress=false \
	  hydra.sweep.dir=outputs/awareness
	$(PY) -m sabench.run experiment=awareness_region $(AWARENESS_CONFIRM_REGION) $(LAUNCHER) \
	  progress=false hydra.sweep.dir=outputs/awareness
	for s in "" seed=1; do \
	  $(PY) -m sabench.run -m $(AWARENESS_RPPO) episodes=2000 $$s $(LAUNCHER) progress=false \
	    hydra.sweep.dir=outputs/awareness || exit 1; done
	$(PY) -m sabench.report outputs/awareness --out outputs/awareness/report
frontier: $(STAMP) ## Run the safety-versus-sensing frontier, noiseless and noisy (sizes 15-60; selection on seed 0, then its choices confirmed on seed 1), then its report
	for e in frontier frontier_noise; do \
	  $(PY) -m sabench.run experiment=$$e seed=0 $(LAUNCHER) progress=false \
	    hydra.sweep.dir=outputs/frontier/$$e || exit 1; \
	  for extra in $(FRONTIER_EXTRA); do \
	    $(PY) -m sabench.run experiment=$$e seed=0 -m $$extra $(LAUNCHER) progress=false \
	      hydra.sweep.dir=outputs/frontier/$$e || exit 1; done; \
	  $(PY) -m sabench.report.confirm outputs/frontier/$$e > outputs/frontier/$$e.confirm || exit 1; \
	  while read -r line; do \
	    $(PY) -m sabench.run experiment=$$e seed=$(FRONTIER_CONFIRM_SEED) $$line progress=false \
	      hydra.sweep.dir=outputs/frontier/$$e < /dev/null || exit 1; \
	  done < outputs/frontier/$$e.confirm; done
	$(PY) -m sabench.report outputs/frontier/frontier outputs/frontier/frontier_noise \
	  --out outputs/frontier/report
team: $(STAMP) ## Run many o-agents (m = 1, 2, 4, 8, each perception setting, every controller), then its report
	for args in $(TEAM_PASSES); do \
	  $(PY) -m sabench.run experiment=team $$args $(LAUNCHER) progress=false \
	    hydra.sweep.dir=outputs/team || exit 1; done
	$(PY) -m sabench.report outputs/team --out outputs/team/report
team-share: $(STAMP) ## Run the paired effect of sharing (radius 1-2, 30% obstacles, m = 4 and 8, independent against detections and tracks sent within 8 cells; 2,000 episodes), then its report
	$(PY) -m sabench.run experiment=team_share $(LAUNCHER) progress=false \
	  hydra.sweep.dir=outputs/team_share
	$(PY) -m sabench.run experiment=team_share perception=shared perception.range=8 \
	  perception.share=detections,tracks $(LAUNCHER) progress=false hydra.sweep.dir=outputs/team_share
	$(PY) -m sabench.report outputs/team_share --out outputs/team_share/report

train: $(STAMP) ## MAINTAINERS: retrain the models into baselines/models, replacing the committed ones (--force)
	$(PY) -m sabench.train estimator=gru --out baselines/models --force
	@# The DQN trains inside the flow it decides in: the GRU live, trust_horizon 7 (the defaults).
	$(PY) -m sabench.train controller=dqn estimator=gru -m radius=0,1,2,3,4,5,6,7 \
	  --out baselines/models --force
	@# The team preset's DQN: one of 8 o-agents among 4 x-agents, teammates on the same network.
	$(PY) -m sabench.train controller=dqn estimator=gru controller.env.n_xagents=4 \
	  controller.env.n_oagents=8 --out baselines/models --force
	@# The team policy shared by every o-agent (PPO through SuperSuit, m = 8 among 4 x-agents).
	$(PY) -m sabench.train controller=ppo_team estimator=none --out baselines/models --force
	@# The end-to-end LSTM policy: one model per sensing regime it runs in (about 5.5 min each).
	$(PY) -m sabench.train controller=recurrent_ppo estimator=none -m regime=fixed_r3,periodic_k2 \
	  --out baselines/models --force
	@# Each estimator's calibration of prediction regions at the Fig. 6 and smoke sizes.
	$(PY) -m sabench.train -m estimator=gru,goal,kalman,last_action,stationary,oracle size=10,15 \
	  --out baselines/models

test: $(STAMP) ## Run the fast test suite (what CI runs)
	$(PY) -m pytest -m "not slow" -q

test-slow: $(STAMP) ## Run the slow tests too
	$(PY) -m pytest -q

test-cluster: $(STAMP) ## Run the Slurm tests on a one-node cluster started here (installs Slurm if missing)
	SABENCH_SLURM_INSTALL=1 $(PY) -m pytest tests/test_cluster.py -q

lint: $(STAMP) ## ruff lint and format check
	$(VENV)/bin/ruff check sabench tests
	$(VENV)/bin/ruff format --check sabench tests

format: $(STAMP) ## Apply ruff's formatting and safe fixes
	$(VENV)/bin/ruff check --fix sabench tests
	$(VENV)/bin/ruff format sabench tests

bench: $(STAMP) ## Measure speed: env, runner, the paper presets, training (tables; about 25 min)
	$(PY) -m sabench.bench $(BENCH_ARGS)

bench-pogema: $(STAMP) ## Measure sabench.parallel_env against POGEMA 1.4.0, alternating in one run (m = 8-128; creates .venv-pogema; about 1.5 min)
	@.venv-pogema/bin/python -c 'import pogema' 2>/dev/null || { $(PYTHON) -m venv .venv-pogema && \
	  .venv-pogema/bin/python -m pip install --quiet pogema==1.4.0; }
	$(PY) -m sabench.bench.pogema --pogema-python .venv-pogema/bin/python $(BENCH_POGEMA_ARGS)

report: $(STAMP) ## Regenerate reports/ from the reference runs in baselines/ (no simulation)
	$(PY) -m sabench.report $(foreach e,$(PAPER),baselines/$(e)) baselines/trust/trust \
	  baselines/trust/alpha baselines/frontier baselines/frontier_noise --out reports \
	  --then baselines/controllers --out reports/controllers \
	  --then baselines/team --out reports/team \
	  --then baselines/team_share --out reports/team_share \
	  --then baselines/awareness --out reports/awareness

baseline: $(STAMP) ## MAINTAINERS: delete and re-run the committed reference runs in baselines/, then reports/
	rm -rf $(foreach e,$(PAPER),baselines/$(e)) baselines/smoke baselines/controllers \
	  baselines/trust baselines/frontier baselines/frontier_noise baselines/team \
	  baselines/team_share baselines/awareness
	status=0; for e in $(PAPER); do \
	  $(PY) -m sabench.run experiment=$$e $(LAUNCHER) compress=true progress=false \
	    hydra.sweep.dir=baselines/$$e || status=1; done; exit $$status
	for e in smoke smoke_horizon; do \
	  $(PY) -m sabench.run experiment=$$e compress=true progress=false \
	    hydra.sweep.dir=baselines/smoke/$$e || exit 1; done
	$(PY) -m sabench.run $(CONTROLLER_ARGS) compress=true progress=false \
	  hydra.sweep.dir=baselines/controllers
	@# Trust in the loop: trust horizon x belief x estimator, and the alpha sweep, each with
	@# estimator=none on the same episodes.
	for e in trust trust_alpha; do d=$${e#trust_}; \
	  $(PY) -m sabench.run experiment=$$e $(LAUNCHER) compress=true progress=false \
	    hydra.sweep.dir=baselines/trust/$$d || exit 1; \
	  $(PY) -m sabench.run -m estimator=none size=15,30 radius=3 episodes=500 $(LAUNCHER) \
	    compress=true progress=false hydra.sweep.dir=baselines/trust/$$d || exit 1; done
	@# The safety-versus-sensing frontier, noiseless and noisy, with the extras, selection and
	@# confirmation of `make frontier`.
	for e in frontier frontier_noise; do \
	  $(PY) -m sabench.run experiment=$$e seed=0 $(LAUNCHER) compress=true progress=false \
	    hydra.sweep.dir=baselines/$$e || exit 1; \
	  for extra in $(FRONTIER_EXTRA); do \
	    $(PY) -m sabench.run experiment=$$e seed=0 -m $$extra $(LAUNCHER) compress=true \
	      progress=false hydra.sweep.dir=baselines/$$e || exit 1; done; \
	  $(PY) -m sabench.report.confirm baselines/$$e > baselines/$$e.confirm || exit 1; \
	  while read -r line; do \
	    $(PY) -m sabench.run experiment=$$e seed=$(FRONTIER_CONFIRM_SEED) $$line compress=true \
	      progress=false hydra.sweep.dir=baselines/$$e < /dev/null || exit 1; \
	  done < baselines/$$e.confirm; rm baselines/$$e.confirm; done
	@# Many o-agents.
	for args in $(TEAM_PASSES); do \
	  $(PY) -m sabench.run experiment=team $$args $(LAUNCHER) compress=true progress=false \
	    hydra.sweep.dir=baselines/team || exit 1; done
	@# The paired effect of sharing: independent, then both things shared, same episodes.
	for args in "" "perception=shared perception.range=8 perception.share=detections,tracks"; do \
	  $(PY) -m sabench.run experiment=team_share $$args $(LAUNCHER) compress=true progress=false \
	    hydra.sweep.dir=baselines/team_share || exit 1; done
	@# The value of awareness, with its confirmation on a second seed.
	for args in "experiment=awareness" "experiment=awareness_region" \
	  "experiment=awareness $(AWARENESS_CONFIRM)" \
	  "experiment=awareness_region $(AWARENESS_CONFIRM_REGION)" \
	  "-m $(AWARENESS_RPPO) episodes=2000" "-m $(AWARENESS_RPPO) episodes=2000 seed=1"; do \
	  $(PY) -m sabench.run $$args $(LAUNCHER) compress=true progress=false \
	    hydra.sweep.dir=baselines/awareness || exit 1; done
	@# GIFs of episodes chosen by rule from the controllers' sweep (make report keeps them).
	$(PY) -m sabench.watch.gallery baselines/controllers --out reports/watch
	# Hydra's own record of its settings and the empty logs are not needed to report.
	find baselines -name run.log -delete -o -name hydra.yaml -path '*/.hydra/*' -delete
	$(MAKE) report

baseline-check: $(STAMP) ## Re-run the smoke presets and compare their outcomes with baselines/smoke
	$(PY) -m sabench.run experiment=smoke progress=false hydra.sweep.dir=$(CHECK_DIR)/smoke
	$(PY) -m sabench.run experiment=smoke_horizon progress=false \
	  hydra.sweep.dir=$(CHECK_DIR)/smoke_horizon
	$(PY) -m sabench.compare --check baselines/smoke $(CHECK_DIR)

clean: ## Remove outputs/ and caches (keeps .venv)
	rm -rf outputs .pytest_cache .ruff_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
