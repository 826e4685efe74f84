# Everything a fresh machine needs: `make run` (the demo) and `make test` (the suite).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test install bench results clean

$(STAMP): pyproject.toml constraints-dev.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q -c constraints-dev.txt -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/emcluster train configs/corner_grid.yaml

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m pip install -q -c constraints-dev.txt -e '.[bench]'
	$(BIN)/emcluster bench estep
	$(BIN)/emcluster bench learner
	$(BIN)/emcluster bench atari --set runtime.evaluators=1 --repeats 3 --steps 2000
	$(BIN)/emcluster bench envs --repeats 5 --steps 3000

# docs/results.md's sweeps and pictures: about 1.5 hours on 2 cores. Finished runs are kept in
# runs/results, so a stopped `make results` continues where it was.
R := runs/results
SWEEP := $(BIN)/emcluster sweep
ALL := --strategies em,single,per_task,random_fixed
results: $(STAMP)
	$(SWEEP) configs/chain.yaml --seeds 10 $(ALL) --out $(R)/chain
	$(SWEEP) configs/corner_grid.yaml --seeds 10 $(ALL) --out $(R)/grid
	$(SWEEP) configs/corner_grid.yaml --seeds 5 --strategies em,random_fixed --vary em.n_policies=1,2,3,4,5,6 \
		--out $(R)/grid_n
	$(SWEEP) configs/pendulum_reduced.yaml --seeds 3 --strategies em,single,per_task --out $(R)/pendulum
	$(BIN)/emcluster plot $(R)/chain --out docs/figures/chain --assignments em-seed0
	$(BIN)/emcluster plot $(R)/grid --out docs/figures/grid --assignments em-seed0
	$(BIN)/emcluster plot $(R)/grid_n --out docs/figures/grid_n --assignments none
	$(BIN)/emcluster plot $(R)/pendulum --out docs/figures/pendulum --assignments em-seed0

clean:
	rm -rf $(VENV) runs .pytest_cache
