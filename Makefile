# Everything a fresh machine needs: `make run` (the demo) and `make test` (the suite).
# The environment is the lock: requirements/dev.lock pins every package (dev and bench
# included) for Python 3.11 on Linux x86_64; `make lock` regenerates it (requirements/README.md).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements/dev.lock

.PHONY: run test test-rest test-full test-durations lint install bench results results-ablations results-beyond results-grow results-em-multitask results-minatar results-minatar-matched results-walker results-atari lock clean

# pip installs without compiling bytecode, then compileall writes the same .pyc files on every core
# (pip compiles one file at a time: about half of the install). Its exit status is not the install's:
# a few files of the packages are not Python 3.11 (torch's py312 test helpers) and stay uncompiled,
# as pip leaves them. The .pyc files matter: where PYTHONDONTWRITEBYTECODE is set, every process
# (each Ray worker too) would otherwise compile torch's imports again.
$(STAMP): pyproject.toml $(LOCK)
	@$(PY) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || \
		{ echo "make: requirements/*.lock are for Python 3.11; $(PY) is $$($(PY) -V 2>&1) (make PY=python3.11 ...)"; exit 2; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --no-compile -r $(LOCK)
	$(BIN)/python -m pip install -q --no-compile --no-deps -e .
	$(BIN)/python -m compileall -q -q -j 0 $$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])') >/dev/null || true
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
# pyproject.toml ([tool.importlinter]); either failing fails the suite. The tests come in tiers, by
# folder (README "Tests", tests/conftest.py TIERS): `make test`, the gate, runs tests/unit (in-process),
# tests/ray (on a shared local Ray per worker) and tests/system (one end-to-end CLI run per promise);
# `make test-full` runs the gate, then tests/full, then the chaos soak on its own. pytest runs on
# TEST_JOBS worker processes (pytest-xdist; a module's shared fixtures stay on one worker: loadgroup),
# one per core, at most 4; `make test TEST_JOBS=1` runs it serially. PYTEST_ARGS is passed on
# (e.g. PYTEST_ARGS=--record-durations keeps each test's seconds in tests/durations.json).
TEST_JOBS ?= $(shell n=$$(nproc 2>/dev/null || echo 1); echo $$(( n < 4 ? n : 4 )))
PYTEST = $(BIN)/python -m pytest $(if $(filter 1,$(TEST_JOBS)),,-n $(TEST_JOBS) --dist loadgroup) $(PYTEST_ARGS)
GATE := tests/unit tests/ray tests/system
SOAK := tests/full/test_chaos_soak.py
test: $(STAMP)
	$(BIN)/ruff check emcluster_dist tests
	$(BIN)/lint-imports --no-cache
	$(PYTEST) $(GATE)

# the tests outside the gate (.ci/run runs them after `make test`): the chaos soak alone, on both cores
test-rest: $(STAMP)
	$(PYTEST) tests/full --ignore=$(SOAK)
	$(BIN)/python -m pytest $(SOAK) $(PYTEST_ARGS)

test-full: test test-rest

# each tier's seconds and its slowest tests, from tests/durations.json
test-durations:
	$(PY) tests/tools/durations.py --jobs $(TEST_JOBS)

bench: $(STAMP)
	$(BIN)/emcluster bench estep
	$(BIN)/emcluster bench learner
	$(BIN)/emcluster bench atari --set runtime.evaluators=1
	$(BIN)/emcluster bench envs --repeats 5 --steps 3000

# docs/results.md's sweeps and pictures: about 2.5 hours on 2 cores. Finished runs are kept in
# runs/results, so a stopped `make results` continues where it was. A session's processes end when it
# stops, and runs/ may not outlive it, so every results sweep also keeps each run's record (config,
# summary, metrics: what the tables and pictures are printed from) in docs/records as the run
# finishes, and restores the records kept there first: commit docs/records, and a later session's
# `make results-*` goes on with the runs not finished yet (a run stopped part-way starts again).
R := runs/results
KEPT := docs/records
SWEEP := $(BIN)/emcluster sweep
OUT = --out $(R)/$(1) --records $(KEPT)/$(1)
ALL := --strategies em,single,per_task,random_fixed
# configs/pendulum_reduced.yaml's budget for the multi-head and PCGrad configs (their headers)
PENDULUM_REDUCED := --set em.steps_per_m_step=5000 --set em.iterations=10 --set algorithm.warmup_steps=2000 \
	--set algorithm.buffer_capacity=200000 --set em.eval_episodes=5
results: $(STAMP)
	$(SWEEP) configs/chain.yaml --seeds 10 $(ALL) $(call OUT,chain)
	$(SWEEP) configs/corner_grid.yaml --seeds 10 $(ALL) $(call OUT,grid)
	$(SWEEP) configs/corner_grid.yaml --seeds 5 --strategies em,random_fixed --vary em.n_policies=1,2,3,4,5,6 \
		$(call OUT,grid_n)
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em --set algorithm.bootstrap_truncated=true \
		$(call OUT,grid_bootstrap)
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em,single,per_task $(call OUT,pendulum)
	$(SWEEP) configs/pendulum_multihead.yaml --seeds 3 --strategies single $(PENDULUM_REDUCED) $(call OUT,pendulum_multihead)
	$(SWEEP) configs/pendulum_pcgrad.yaml --seeds 3 --strategies single $(PENDULUM_REDUCED) $(call OUT,pendulum_pcgrad)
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
# finished runs are kept and a stopped one resumes from its checkpoint and its persisted replays).
results-ablations: $(STAMP)
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em,random_fixed --vary em.n_policies=1,2,4,6 \
		$(call OUT,pendulum_n)
	$(BIN)/emcluster analyse seeds $(R)/pendulum_n/*-seed* > $(R)/pendulum_n_seeds.txt
	$(BIN)/emcluster analyse curves $(R)/pendulum_n/*-seed* > $(R)/pendulum_n_curves.txt
	$(BIN)/emcluster plot $(R)/pendulum_n --out docs/figures/pendulum_n --assignments none

# docs/results.md's "Beyond the paper": racing E-step, automatic n, soft assignments (about 3 hours
# on 2 cores; finished runs are kept in runs/results/beyond and their records in docs/records/beyond).
# The racing replays re-score the full E-step runs' checkpoints, which records do not keep, so each
# runs right after its sweep and its output is kept in docs/records/beyond; a kept one is not redone.
B := $(R)/beyond
RACING = test -f $(KEPT)/beyond/$(1).txt || { $(BIN)/emcluster analyse racing $(2) > $(B)/$(1).txt \
	&& cp $(B)/$(1).txt $(KEPT)/beyond/$(1).txt; }
results-beyond: $(STAMP)
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em --vary em.e_step=full,racing \
		--set em.eval_episodes=20 $(call OUT,beyond/grid_race20)
	$(call RACING,racing_replay_grid,$(B)/grid_race20/em-e_stepfull-seed* --every 20)
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em --vary em.e_step=full,racing \
		--set em.racing_confidence=0.75 $(call OUT,beyond/grid_race3)
	$(SWEEP) configs/atari_smoke.yaml --seeds 1 --strategies em --vary em.e_step=full,racing \
		--set em.eval_steps=1000 $(call OUT,beyond/atari_race1000)
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em --vary em.e_step=full,racing \
		--set em.eval_episodes=20 $(call OUT,beyond/pendulum_race20)
	$(call RACING,racing_replay_pendulum,$(B)/pendulum_race20/em-e_stepfull-seed*)
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em --vary em.assignment=hard,soft $(call OUT,beyond/grid_soft)
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em --set em.n_policies=auto $(call OUT,beyond/grid_auto)
	$(SWEEP) configs/chain.yaml --seeds 10 --strategies em --set em.n_policies=auto --set em.max_policies=6 \
		$(call OUT,beyond/chain_auto)
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em --vary em.assignment=hard,soft \
		$(call OUT,beyond/pendulum_soft)
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em --set em.n_policies=auto $(call OUT,beyond/pendulum_auto)
	$(BIN)/emcluster plot $(B)/grid_race20 --out docs/figures/beyond/grid_race20 --assignments none
	$(BIN)/emcluster plot $(B)/grid_auto --out docs/figures/beyond/grid_auto --assignments none

# docs/results.md's "A tree of clusters" (em.n_policies grow, beyond the paper): runs grown from one
# policy against EM with the true n, 10 seeds each, on the corner grid (4 corners; grown up to 4 and
# up to 8), the chain (2) and a 9x9 grid with 3 corner clusters; each seed's tree in a picture; and the
# reduced pendulum grown up to 4 (TD3: a child copies its parent's replay), 3 seeds, against
# results-ablations' EM n = 4 and results-beyond's automatic n (3 to 6 minutes a seed on 2 cores).
GROW := --strategies em --set em.n_policies=grow
results-grow: $(STAMP)
	$(SWEEP) configs/corner_grid.yaml --seeds 10 $(GROW) --set em.max_policies=4 $(call OUT,beyond/grid_grow)
	$(SWEEP) configs/corner_grid.yaml --seeds 10 --strategies em $(call OUT,beyond/grid_n4)
	$(SWEEP) configs/corner_grid.yaml --seeds 10 $(GROW) --set em.max_policies=8 $(call OUT,beyond/grid_grow8)
	$(SWEEP) configs/chain.yaml --seeds 10 $(GROW) --set em.max_policies=2 $(call OUT,beyond/chain_grow)
	$(SWEEP) configs/chain.yaml --seeds 10 --strategies em $(call OUT,beyond/chain_n2)
	$(SWEEP) configs/corner_grid9.yaml --seeds 10 $(GROW) --set em.max_policies=3 $(call OUT,beyond/grid9_grow)
	$(SWEEP) configs/corner_grid9.yaml --seeds 10 --strategies em $(call OUT,beyond/grid9_n3)
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 $(GROW) --set em.max_policies=4 $(call OUT,beyond/pendulum_grow)
	for d in grid_grow grid_n4 grid_grow8 chain_grow chain_n2 grid9_grow grid9_n3 pendulum_grow; do \
		$(BIN)/emcluster analyse seeds $(B)/$$d/*-seed* > $(B)/$$d.txt; done
	$(BIN)/emcluster plot $(B)/grid_grow --out docs/figures/beyond/grid_grow --assignments em-seed0
	$(BIN)/emcluster plot $(B)/grid9_grow --out docs/figures/beyond/grid9_grow --assignments em-seed0
	$(BIN)/emcluster plot $(B)/pendulum_grow --out docs/figures/beyond/pendulum_grow --assignments em-seed0

# docs/results.md's "EM with a multi-task learner inside each cluster": EM with n = 4 on the reduced
# pendulum, each policy a multi-head TD3, then a PCGrad TD3, of one plain policy's size, 3 seeds each
# (against results-ablations' plain EM n = 4 runs; about 40 minutes a seed on one core; the PCGrad
# seeds two at a time)
results-em-multitask: $(STAMP)
	$(SWEEP) configs/pendulum_reduced_em_multihead.yaml --seeds 3 --strategies em --parallel 1 \
		$(call OUT,beyond/pendulum_em_multihead)
	$(BIN)/emcluster analyse seeds $(B)/pendulum_em_multihead/*-seed* > $(B)/pendulum_em_multihead.txt
	$(SWEEP) configs/pendulum_reduced_em_pcgrad.yaml --seeds 3 --strategies em --parallel 2 \
		$(call OUT,beyond/pendulum_em_pcgrad)
	$(BIN)/emcluster analyse seeds $(B)/pendulum_em_pcgrad/*-seed* $(KEPT)/pendulum_n/em-n_policies4-seed* \
		> $(B)/pendulum_em_pcgrad.txt

# docs/results.md's MinAtar runs, 4 games, in runs that each fit a session (records above):
# 1. PPT at 1M frames per game: one run per game, two at a time (each PPT policy trains on its own game
#    only, so a 4-game PPT run is these 4 runs but for their seeds); 85 to 90 minutes a pair (3.7 to
#    5 minutes an iteration, measured 2026-12-22).
# 2. Figure 6 at the same total frames, 1M over the 4 games (250k per game; T_M = 50,000): EM with
#    n = 2 (10 iterations), SP (one policy, a head per game: 20) and PPT (4 policies: 5), 2 seeds each;
#    EM and PPT a seed at a time on the 2 cores, SP's two seeds side by side (one learner each); EM took
#    43 and 51 minutes a seed, PPT 43 and 44, SP 88 and 93 side by side (measured 2026-12-23 and 24).
# Each run checkpoints every iteration and persists its frame replays, so where runs/ survives a
# stopped run continues as it would have gone on.
M := minatar
MINATAR := configs/minatar.yaml --set 'tasks.games=[asterix,breakout,freeway,space_invaders]'
results-minatar: $(STAMP)
	$(SWEEP) configs/minatar.yaml --seeds 1 --strategies per_task --set em.iterations=20 --parallel 2 \
		--vary 'tasks.games=[asterix],[breakout],[freeway],[space_invaders]' $(call OUT,$(M)/ppt_by_game)
	$(SWEEP) $(MINATAR) --seeds 2 --strategies em --set em.iterations=10 --parallel 1 $(call OUT,$(M)/em)
	$(SWEEP) $(MINATAR) --seeds 2 --strategies single --set em.iterations=20 --parallel 2 $(call OUT,$(M)/single)
	$(SWEEP) $(MINATAR) --seeds 2 --strategies per_task --set em.iterations=5 --parallel 1 $(call OUT,$(M)/per_task)
	$(BIN)/emcluster analyse scores $(R)/$(M)/ppt_by_game/*-seed* > $(R)/$(M)/ppt_by_game_scores.txt
	$(BIN)/emcluster analyse curves $(R)/$(M)/ppt_by_game/*-seed* > $(R)/$(M)/ppt_by_game_curves.txt
	$(BIN)/emcluster analyse scores $(R)/$(M)/per_task/*-seed* $(R)/$(M)/em/*-seed* $(R)/$(M)/single/*-seed* \
		> $(R)/$(M)/same_frames_scores.txt
	$(BIN)/emcluster analyse curves $(R)/$(M)/per_task/*-seed* $(R)/$(M)/em/*-seed* $(R)/$(M)/single/*-seed* \
		> $(R)/$(M)/same_frames_curves.txt
	$(BIN)/emcluster plot $(R)/$(M)/ppt_by_game --out docs/figures/minatar_ppt --assignments none
	$(BIN)/emcluster plot $(R)/$(M)/per_task $(R)/$(M)/em $(R)/$(M)/single --out docs/figures/minatar \
		--assignments em-seed0,em-seed1

# Figure 6 on MinAtar at equal trainable parameters (paper A.4; the runs of step 2 above compared
# 797,071 for PPT, 401,438 for EM and 200,719 for SP): configs/minatar4*.yaml, the same four games
# and 1M frames per strategy, held out over at least 10 episodes a game; 2 seeds each, EM and PPT a
# run at a time, SP's two side by side, as above (about 4.5 hours of the 2 cores in all).
MM := $(M)/matched
results-minatar-matched: $(STAMP)
	$(SWEEP) configs/minatar4.yaml --seeds 2 --strategies em --parallel 1 $(call OUT,$(MM)/em)
	$(SWEEP) configs/minatar4_sp.yaml --seeds 2 --strategies single --parallel 2 $(call OUT,$(MM)/single)
	$(SWEEP) configs/minatar4_ppt.yaml --seeds 2 --strategies per_task --parallel 1 $(call OUT,$(MM)/per_task)
	$(BIN)/emcluster analyse scores $(R)/$(MM)/per_task/*-seed* $(R)/$(MM)/em/*-seed* $(R)/$(MM)/single/*-seed* \
		> $(R)/$(MM)/scores.txt
	$(BIN)/emcluster analyse curves $(R)/$(MM)/per_task/*-seed* $(R)/$(MM)/em/*-seed* $(R)/$(MM)/single/*-seed* \
		> $(R)/$(MM)/curves.txt
	$(BIN)/emcluster plot $(R)/$(MM)/per_task $(R)/$(MM)/em $(R)/$(MM)/single --out docs/figures/minatar_matched \
		--assignments em-seed0,em-seed1

# docs/results.md's walker comparison: this system's TD3 (learner and replay actors on Ray) against
# Stable-Baselines3's with the RL Zoo's settings on stock BipedalWalker-v3, 300,000 env steps each,
# seeds 0, 1 and 2, paired. A seed's two sides started together take about 2.5 hours on 2 cores;
# WALKER_SIDE=emcluster or sb3 runs one side only, so that each part fits what is left of a session.
# Each side checkpoints at every evaluation and keeps its record in docs/records/walker/seed<S> as it
# finishes (runs/ does not outlive a session): a side kept there is not run again, and a seed with both
# sides kept prints its table and draws its picture (docs/figures/walker/seed<S>.png); each side is also
# scored on the same 50 fixed start states at 100k, 200k and 300k steps (paired, float32). Then the
# reduced leg-set EM run (configs/bipedal_legs_reduced.yaml, sized for one session: 82 minutes on 2
# cores, measured 2026-12-24), then the seeds joined (`emcluster analyse walker`: the paired scores over
# seeds, both curves with 95% bands in docs/figures/walker/walker.png; it says which seed is not
# finished yet, and make goes on).
WALKER_FIGURES := docs/figures/walker
WALKER_SIDE ?= both
WALKER_SEEDS ?= 0 1 2
WALKER = $(BIN)/emcluster bench walker walker_stock --steps 300000 --set seed=$(1) --side $(WALKER_SIDE) \
	--out $(R)/walker_seed$(1) --records $(KEPT)/walker/seed$(1) && { test ! -f $(R)/walker_seed$(1)/walker.png || \
	{ mkdir -p $(WALKER_FIGURES) && cp $(R)/walker_seed$(1)/walker.png $(WALKER_FIGURES)/seed$(1).png; }; }
results-walker: $(STAMP)
	$(foreach s,$(WALKER_SEEDS),$(call WALKER,$(s)) && ) true
	$(SWEEP) configs/bipedal_legs_reduced.yaml --seeds 1 --strategies em $(call OUT,legs)
	$(BIN)/emcluster analyse seeds $(R)/legs/*-seed* > $(R)/legs_seeds.txt
	$(BIN)/emcluster analyse curves $(R)/legs/*-seed* --by-task > $(R)/legs_tasks.txt
	$(BIN)/emcluster plot $(R)/legs --out docs/figures/legs --assignments em-seed0
	-$(BIN)/emcluster analyse walker $(foreach s,$(WALKER_SEEDS),$(KEPT)/walker/seed$(s)) --out $(WALKER_FIGURES) \
		| tee $(R)/walker_seeds.txt

# docs/results.md's Atari game: IQN on Road Runner through the whole Atari path, 600k frames, one
# policy (configs/atari_one.yaml, sized for one session: about 2 hours on 2 cores), seeds one at a
# time (ATARI_SEEDS=N); random play measured here first (bench random, 100 episodes) and kept with
# the records. The run checkpoints every iteration with its frame replay on disk, so a stopped
# `make results-atari` resumes it exactly where runs/ survives; its record is kept in
# docs/records/atari_one as it finishes (a run stopped with its session starts again).
ATARI_SEEDS ?= 1
results-atari: $(STAMP)
	mkdir -p $(KEPT)/atari_one
	test -f $(KEPT)/atari_one/random.txt || $(BIN)/emcluster bench random atari_one --repeats 10 > $(KEPT)/atari_one/random.txt
	$(SWEEP) configs/atari_one.yaml --seeds $(ATARI_SEEDS) --strategies em --parallel 1 $(call OUT,atari_one)
	$(BIN)/emcluster analyse scores $(R)/atari_one/*-seed* > $(R)/atari_one_scores.txt
	$(BIN)/emcluster analyse curves $(R)/atari_one/*-seed* > $(R)/atari_one_curves.txt
	$(BIN)/emcluster plot $(R)/atari_one --out docs/figures/atari_one --assignments none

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
