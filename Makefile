# Set-up and checks.  Every target that needs the environment depends on
# `install`, so a fresh clone needs nothing but `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
EXTRAS ?= mpich,plot,dev,snapshots,pandas
PYTEST := $(BIN)/python -m pytest

.PHONY: install test test-slurm test-all lint bench demo report report-quick mutants clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS)]"
	touch $(STAMP)

test: install
	$(PYTEST) -q -m "not slow and not slurm"

# slurm/ and `sphstudy submit` on a real single-node Slurm started for the test (as root
# it installs Debian's slurm-wlm when absent); about two minutes on 2 cores.
test-slurm: install
	$(PYTEST) -q -m slurm

test-all: install
	$(PYTEST) -q

lint: install
	$(BIN)/ruff check sphstudy tests tools

bench: install
	$(BIN)/sphstudy bench --n 96 --json bench.json
	$(BIN)/sphstudy bench --vs-c --n 96 --json bench_vs_c.json
	$(BIN)/sphstudy bench --whole-run --n 128 --json bench_whole.json
	$(BIN)/sphstudy bench --scaling --n 128 --ranks 1,2 --json bench_scaling.json
	$(BIN)/sphstudy bench --campaign-scaling --ranks 1,2 --json bench_campaign.json

# The default campaign on 2 MPI ranks: results/demo.h5, its convergence tables
# (the reducer's Markdown) and its figures in figures/.
demo: install
	$(BIN)/mpiexec -n 2 $(BIN)/sphstudy run campaigns/demo.toml -o results/demo.h5
	$(BIN)/sphstudy plot results/demo.h5 --by kernel,estimator --panels sigma_over_dx -o figures

# The seed's studies (campaigns/seed*.toml) and report/REPORT.md with computed verdicts;
# about 20 minutes on 2 cores from nothing (the dynamics sections 10 of them); a rerun reuses
# results and glasses (~6 minutes). report-quick: reduced grids, ~6 minutes, not committed.
report: install
	$(BIN)/mpiexec -n 2 $(BIN)/sphstudy report -o report --results results/report

report-quick: install
	$(BIN)/mpiexec -n 2 $(BIN)/sphstudy report --quick -o results/report-quick/report \
		--results results/report-quick

# Mutation testing of kernels, operators, metrics, lattice, theory and reduce with
# cosmic-ray over each module's fast tests: a fixed-seed sample of mutants, about 30
# minutes on 2 cores; writes mutants/REPORT.md (scores, survivors' diffs).  Not part of
# `make test` or CI.  MUTANTS_ARGS="--modules metrics --sample 10" for a quick look.
MUTANTS_STAMP := $(VENV)/.mutants-installed

$(MUTANTS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS),mutants]"
	touch $(MUTANTS_STAMP)

mutants: $(MUTANTS_STAMP)
	nice -n 10 $(BIN)/python tools/mutants.py $(MUTANTS_ARGS)

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
