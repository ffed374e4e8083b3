# Set-up and checks.  Every target that needs the environment depends on
# `install`, so a fresh clone needs nothing but `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
EXTRAS ?= mpich,plot,dev,snapshots,pandas
PYTEST := $(BIN)/python -m pytest

.PHONY: install test test-slurm test-all lint bench demo report report-quick crosscheck mutants clean

install: $(STAMP)

# Every process writes the bytecode of what it imports (into .venv, the checkout's ignored
# __pycache__ directories and the pass cache), even where the environment says not to
# (PYTHONDONTWRITEBYTECODE, set on this machine): else each one compiles every module it
# imports again, 0.3 s of each rank's and test process's start-up for sphstudy's own
# modules alone.  So pip need not byte-compile on one core (17 of the install's 27 s), nor
# compileall every module of the environment (21 s on 2 cores, most of them never imported).
export PYTHONDONTWRITEBYTECODE :=

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e ".[$(EXTRAS)]"
	touch $(STAMP)

# The suite runs on every core (pytest-xdist; the tests that launch mpiexec all go to one
# worker: tests/conftest.py) and prints its 15 slowest tests, so growth is seen when it happens.
JOBS   ?= $(shell nproc 2>/dev/null || echo 2)
XDIST  := -n $(JOBS) --dist loadgroup --durations=15

test: install
	$(PYTEST) -q $(XDIST) -m "not slow and not slurm"

# slurm/ and `sphstudy submit` on a real single-node Slurm started for the test (as root
# it installs Debian's slurm-wlm when absent); about three minutes on 2 cores.
test-slurm: install
	$(PYTEST) -q -m slurm

# The fast suite, then the slow scientific checks (marked slow: the quick seed report, the
# benches, the full products of the parametrised numerics), then the round-off-level tests
# (marked numerics) again with numba compiling for two other CPUs, each with caches of its
# own: Haswell (AVX2 and FMA: 4 doubles a vector) and the x86-64 baseline (SSE2, no FMA: 2
# doubles a vector, every multiply-add rounded twice).  NUMBA_CPU_NAME alone keeps the host's
# features (AVX-512 on such a host), hence NUMBA_CPU_FEATURES; numpy's loops stay the host's.
# Slurm is apart (test-slurm: CI runs it after this).
OTHER_CPUS := haswell:+avx2 x86-64:+sse2

test-all: test
	$(PYTEST) -q $(XDIST) -m "slow and not slurm"
	@set -e; for target in $(OTHER_CPUS); do \
		cpu=$${target%%:*}; echo "== numerics compiled for $$cpu ($${target#*:})"; \
		NUMBA_CPU_NAME=$$cpu NUMBA_CPU_FEATURES=$${target#*:} \
		NUMBA_CACHE_DIR=$(CURDIR)/.cache/$$cpu/numba SPHSTUDY_PASS_CACHE=$(CURDIR)/.cache/$$cpu/passes \
		$(PYTEST) -q $(XDIST) -m "numerics and not slow and not slurm"; done

# ruff for style; import-linter for the architecture (pyproject.toml [tool.importlinter]:
# the layers of docs/architecture.md, no import cycles, no MPI or HDF5 in core)
lint: install
	$(BIN)/ruff check sphstudy tests tools
	$(BIN)/lint-imports --no-cache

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
# 12 min 46 s on 2 otherwise idle cores from nothing (measured 2026-12-15: 549 s of campaigns,
# the tension runs shared over both ranks); a rerun reuses results and glasses (a few
# minutes: the tension runs and timings are redone). report-quick: reduced grids, not committed.
report: install
	$(BIN)/mpiexec -n 2 $(BIN)/sphstudy report -o report --results results/report

report-quick: install
	$(BIN)/mpiexec -n 2 $(BIN)/sphstudy report --quick -o results/report-quick/report \
		--results results/report-quick

# sphstudy's standard, difference, shepard and corrected gradients against PySPH's own
# equations on a jittered periodic 16³ set, particle by particle (tools/crosscheck/;
# report/crosscheck.json), and two control runs that must disagree.  PySPH gets its own
# environment: it builds from its sdist (PyPI has no wheel) against build dependencies
# pinned in the file below and installed first (--no-build-isolation), not whatever is
# newest that day, one compiler per core (setuptools reads build_ext's options from
# DIST_EXTRA_CONFIG).  Not part of `make test`: the PySPH build costs minutes.
XVENV  := .crosscheck-venv
XSTAMP := $(XVENV)/.installed
XREQ   := tools/crosscheck/requirements
XOUT   := results/crosscheck

$(XSTAMP): $(XREQ)-build.txt $(XREQ)-pysph.txt
	$(PYTHON) -m venv $(XVENV)
	$(XVENV)/bin/python -m pip install --quiet --upgrade pip
	$(XVENV)/bin/python -m pip install --quiet -r $(XREQ)-build.txt
	printf '[build_ext]\nparallel = %s\n' "$$(nproc)" > $(XVENV)/build_ext.cfg
	DIST_EXTRA_CONFIG=$(XVENV)/build_ext.cfg \
		$(XVENV)/bin/python -m pip install --quiet --no-build-isolation -r $(XREQ)-pysph.txt
	touch $(XSTAMP)

crosscheck: install $(XSTAMP)
	$(BIN)/python tools/crosscheck/sphstudy_side.py -o $(XOUT)/sphstudy.npz
	$(XVENV)/bin/python tools/crosscheck/pysph_side.py $(XOUT)/sphstudy.npz \
		-o $(XOUT)/pysph.npz --controls
	$(BIN)/python tools/crosscheck/compare.py $(XOUT)/sphstudy.npz $(XOUT)/pysph.npz \
		--json report/crosscheck.json

# Mutation testing of 16 modules (kernels, metrics, lattice, theory, reduce, rules,
# smoothing, motion, relaxation, disorder, snapshots, domain, store, schedule, operators,
# contract) with cosmic-ray over each module's fast tests: a fixed-seed sample of mutants,
# about 1.5 hours on 2 cores (a contract mutant recompiles the generated passes); writes mutants/REPORT.md (scores with their 95% Clopper–Pearson lower
# bounds, survivors' diffs).  Not part of `make test` or CI.
# MUTANTS_ARGS="--modules metrics --sample 10" for a quick look.
MUTANTS_STAMP := $(VENV)/.mutants-installed

$(MUTANTS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS),mutants]"
	touch $(MUTANTS_STAMP)

mutants: $(MUTANTS_STAMP)
	nice -n 10 $(BIN)/python tools/mutants.py $(MUTANTS_ARGS)

clean:
	rm -rf $(VENV) $(XVENV) build *.egg-info .pytest_cache .cache
