# Set-up and checks.  Every target that needs the environment depends on
# `install`, so a fresh clone needs nothing but `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
EXTRAS ?= mpich,plot,dev
PYTEST := $(BIN)/python -m pytest

.PHONY: install test test-all lint bench demo clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS)]"
	touch $(STAMP)

test: install
	$(PYTEST) -q -m "not slow"

test-all: install
	$(PYTEST) -q

lint: install
	$(BIN)/ruff check sphstudy tests

bench: install
	$(BIN)/sphstudy bench --json bench.json
	$(BIN)/sphstudy bench --scaling --n 96 --ranks 1,2 --json bench_scaling.json

# A small study on 2 MPI ranks: cubic vs Wendland C4, standard vs corrected,
# perfect and disordered lattices, two resolutions -> a Markdown table.
demo: install
	$(BIN)/mpiexec -n 2 $(BIN)/sphstudy case --kernels cubic,wendland_c4 \
		--estimators standard,corrected --dx-over-h 0.7 --h-over-lambda 0.1,0.05 \
		--sigma-over-dx 0,0.1 --ranks-per-case 1

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
