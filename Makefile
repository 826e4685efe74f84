# Everything a fresh machine needs: `make run` (the demo) and `make test` (the suite).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test install bench clean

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

clean:
	rm -rf $(VENV) runs .pytest_cache
