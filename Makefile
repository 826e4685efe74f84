# Everything a fresh machine needs: `make run` (the demo) and `make test` (the suite).
# The environment is the lock: requirements/dev.lock pins every package (dev and bench
# included) for Python 3.11 on Linux x86_64; `make lock` regenerates it (requirements/README.md).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements/dev.lock

.PHONY: run test lint install bench results results-ablations results-beyond results-minatar results-walker lock clean

$(STAMP): pyproject.toml $(LOCK)
	@$(PY) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || \
		{ echo "make: requirements/*.lock are for Python 3.11; $(PY) is $$($(PY) -V 2>&1) (make PY=python3.11 ...)"; exit 2; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q -r $(LOCK)
	$(BIN)/python -m pip install -q --no-deps -e .
	@$(BIN)/python requirements/verify.py $(LOCK) --exact || \
		{ echo "make: $(VENV) is not the lock (above); make clean install rebuilds it"; exit 1; }
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check emcluster_dist tests
	$(BIN)/lint-imports --no-cache

run: $(STAMP)
	$(BIN)/emcluster train configs/corner_grid.yaml $(ARGS)

# The house rules held by tools first (README "Held by tools"): ruff, then the import contracts of
# pyproject.toml ([tool.importlinter]); either failing fails the suite. pytest runs on TEST_JOBS
# worker processes (pytest-xdist, work stealing): one per core, at most 4 (each worker starts its
# own local Ray instance for the tests that share one); `make test TEST_JOBS=1` runs it serially.
TEST_JOBS ?= $(shell n=$$(nproc 2>/dev/null || echo 1); echo $$(( n < 4 ? n : 4 )))
test: $(STAMP)
	$(BIN)/ruff check emcluster_dist tests
	$(BIN)/lint-imports --no-cache
	$(BIN)/python -m pytest $(if $(filter 1,$(TEST_JOBS)),,-n $(TEST_JOBS) --dist worksteal)

bench: $(STAMP)
	$(BIN)/emcluster bench estep
	$(BIN)/emcluster bench learner
	$(BIN)/emcluster bench atari --set runtime.evaluators=1
	$(BIN)/emcluster bench envs --repeats 5 --steps 3000

# docs/results.md's sweeps and pictures: about 2.5 hours on 2 cores. Finished runs are kept in
# runs/results, so a stopped `make results` continues where it was.
R := runs/results
SWEEP := $(BIN)/emcluster sweep
ALL := --strategies em,single,per_task,random_fixed
# configs/pendulum_reduced.yaml's budget for the multi-head and PCGrad configs (their headers)
PENDULUM_REDUCED := --set em.steps_per_m_step=5000 --set em.iterations=10 --set algorithm.warmup_steps=2000 \
	--set algorithm.buffer_capacity=200000 --set em.eval_episodes=5
results: $(STAMP)
	$(SWEEP) configs/chain.yaml --seeds 10 $(ALL) --out $(R)/chain
	$(SWEEP) configs/corner_grid.yaml --seeds 10 $(ALL) --out $(R)/grid
	$(SWEEP) configs/corner_grid.yaml --seeds 5 --strategies em,random_fixed --vary em.n_policies=1,2,3,4,5,6 \
		--out $(R)/grid_n
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em --set algorithm.bootstrap_truncated=true \
		--out $(R)/grid_bootstrap
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em,single,per_task --out $(R)/pendulum
	$(SWEEP) configs/pendulum_multihead.yaml --seeds 3 --strategies single $(PENDULUM_REDUCED) --out $(R)/pendulum_multihead
	$(SWEEP) configs/pendulum_pcgrad.yaml --seeds 3 --strategies single $(PENDULUM_REDUCED) --out $(R)/pendulum_pcgrad
	$(BIN)/emcluster analyse grid-ties $(R)/grid/em-seed* --last 100 > $(R)/grid_ties.txt
	$(BIN)/emcluster analyse seeds $(R)/chain/*-seed* --last 100 > $(R)/chain_seeds.txt
	$(BIN)/emcluster analyse seeds $(R)/grid/*-seed* --last 100 > $(R)/grid_seeds.txt
	$(BIN)/emcluster analyse seeds $(R)/grid_bootstrap/*-seed* > $(R)/grid_bootstrap_seeds.txt
	$(BIN)/emcluster analyse seeds $(R)/pendulum/*-seed* > $(R)/pendulum_seeds.txt
	$(BIN)/emcluster analyse curves $(R)/pendulum/*-seed* > $(R)/pendulum_curves.txt
	$(BIN)/emcluster plot $(R)/chain --out docs/figures/chain --assignments em-seed0
	$(BIN)/emcluster plot $(R)/grid --out docs/figures/grid --assignments em-seed0
	$(BIN)/emcluster plot $(R)/grid_n --out docs/figures/grid_n --assignments none
	$(BIN)/emcluster plot $(R)/pendulum --out docs/figures/pendulum --assignments em-seed0
	$(BIN)/emcluster plot $(R)/pendulum_multihead --out docs/figures/pendulum_multihead --assignments none
	$(BIN)/emcluster plot $(R)/pendulum_pcgrad --out docs/figures/pendulum_pcgrad --assignments none

# docs/results.md's pendulum halves of Figures 7 and 8: EM and fixed random assignment with n = 1, 2,
# 4, 6 policies at the reduced budget, 3 seeds (about 4 hours on 2 cores, EM's half 1.9 of them;
# finished runs are kept and a stopped one resumes from its checkpoint, with an empty replay: the
# config does not persist replays, so a stopped run is a different run from there).
results-ablations: $(STAMP)
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em,random_fixed --vary em.n_policies=1,2,4,6 \
		--out $(R)/pendulum_n
	$(BIN)/emcluster analyse seeds $(R)/pendulum_n/*-seed* > $(R)/pendulum_n_seeds.txt
	$(BIN)/emcluster analyse curves $(R)/pendulum_n/*-seed* > $(R)/pendulum_n_curves.txt
	$(BIN)/emcluster plot $(R)/pendulum_n --out docs/figures/pendulum_n --assignments none

# docs/results.md's "Beyond the paper": racing E-step, automatic n, soft assignments (about 3 hours
# on 2 cores; finished runs are kept in runs/results/beyond).
B := $(R)/beyond
results-beyond: $(STAMP)
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em --vary em.e_step=full,racing \
		--set em.eval_episodes=20 --out $(B)/grid_race20
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em --vary em.e_step=full,racing \
		--set em.racing_confidence=0.75 --out $(B)/grid_race3
	$(SWEEP) configs/atari_smoke.yaml --seeds 1 --strategies em --vary em.e_step=full,racing \
		--set em.eval_steps=1000 --out $(B)/atari_race1000
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em --vary em.e_step=full,racing \
		--set em.eval_episodes=20 --out $(B)/pendulum_race20
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em --vary em.assignment=hard,soft --out $(B)/grid_soft
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em --set em.n_policies=auto --out $(B)/grid_auto
	$(SWEEP) configs/chain.yaml --seeds 10 --strategies em --set em.n_policies=auto --set em.max_policies=6 \
		--out $(B)/chain_auto
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em --vary em.assignment=hard,soft \
		--out $(B)/pendulum_soft
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em --set em.n_policies=auto --out $(B)/pendulum_auto
	$(BIN)/emcluster analyse racing $(B)/pendulum_race20/em-e_stepfull-seed* > $(B)/racing_replay_pendulum.txt
	$(BIN)/emcluster analyse racing $(B)/grid_race20/em-e_stepfull-seed* --every 20 > $(B)/racing_replay_grid.txt
	$(BIN)/emcluster plot $(B)/grid_race20 --out docs/figures/beyond/grid_race20 --assignments none
	$(BIN)/emcluster plot $(B)/grid_auto --out docs/figures/beyond/grid_auto --assignments none

# docs/results.md's MinAtar runs: 4 games, 1M frames per game (4M in all) for each of EM (n = 2),
# PPT and SP (one policy, a head per game), 2 seeds; T_M = 50,000, so EM runs 40 iterations, PPT 20
# and SP 80 to the same total frames. Many hours on 2 cores (docs/results.md says how many): a
# session's processes end when it stops, so run it again to continue; every run checkpoints each
# iteration and a finished one is kept. Seed 0 of every strategy comes first, so that one whole
# comparison is in as early as it can be: PPT (4 learners) and EM (2) each have the 2 cores to
# themselves, SP (1 learner) runs its two seeds side by side; then seed 1 of PPT and EM.
M := $(R)/minatar
MINATAR := configs/minatar.yaml --set 'tasks.games=[asterix,breakout,freeway,space_invaders]'
MINATAR_PPT := --strategies per_task --set em.iterations=20 --out $(M)/per_task
MINATAR_EM := --strategies em --set em.iterations=40 --out $(M)/em
results-minatar: $(STAMP)
	$(SWEEP) $(MINATAR) --seeds 1 $(MINATAR_PPT)
	$(SWEEP) $(MINATAR) --seeds 1 $(MINATAR_EM)
	$(SWEEP) $(MINATAR) --seeds 2 --strategies single --set em.iterations=80 --out $(M)/single
	$(SWEEP) $(MINATAR) --seeds 2 $(MINATAR_PPT)
	$(SWEEP) $(MINATAR) --seeds 2 $(MINATAR_EM)
	$(BIN)/emcluster plot $(M)/per_task $(M)/em $(M)/single --out docs/figures/minatar --assignments em-seed0

# docs/results.md's walker comparison: this system's TD3 (learner and replay actors on Ray) against
# Stable-Baselines3's with the RL Zoo's settings on stock BipedalWalker-v3, 300,000 env steps each,
# started together, seeds 0 and 1; both checkpoint at every evaluation, so run it again to continue. Then the
# reduced leg-set EM run (configs/bipedal_legs_reduced.yaml, about 3 hours on 2 cores).
results-walker: $(STAMP)
	$(BIN)/emcluster bench walker walker_stock --steps 300000 --out $(R)/walker
	mkdir -p docs/figures/walker && cp $(R)/walker/walker.png docs/figures/walker/
	$(BIN)/emcluster bench walker walker_stock --steps 300000 --set seed=1 --out $(R)/walker_seed1
	cp $(R)/walker_seed1/walker.png docs/figures/walker/walker_seed1.png
	$(SWEEP) configs/bipedal_legs_reduced.yaml --seeds 1 --strategies em --out $(R)/legs
	$(BIN)/emcluster plot $(R)/legs --out docs/figures/legs --assignments em-seed0

# Regenerate the locks from pyproject.toml and requirements/pins.in with pip-tools (its own venv).
# Pins already in a lock are kept; `make lock UPGRADE=--upgrade` moves every package to its newest
# release that fits. base.lock (the image's runtime packages) takes its versions from dev.lock.
LOCK_TOOL := .venv-lock
PIP_TOOLS := pip-tools==7.6.2
COMPILE = CUSTOM_COMPILE_COMMAND="make lock" $(LOCK_TOOL)/bin/pip-compile --quiet --allow-unsafe \
	--strip-extras --no-emit-index-url --no-emit-find-links
lock:
	test -x $(LOCK_TOOL)/bin/pip-compile || { $(PY) -m venv $(LOCK_TOOL) && $(LOCK_TOOL)/bin/pip install -q $(PIP_TOOLS); }
	$(COMPILE) $(UPGRADE) --extra dev --extra bench --extra minatar --extra wandb -c requirements/pins.in -o requirements/dev.lock pyproject.toml
	rm -f requirements/base.lock
	$(COMPILE) --extra wandb --generate-hashes -c requirements/dev.lock -o requirements/base.lock pyproject.toml

clean:
	rm -rf $(VENV) $(LOCK_TOOL) runs .pytest_cache
