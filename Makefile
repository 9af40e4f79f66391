# Two entry points: `make report` (main job) and `make test` (test suite).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: report test bench clean-venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# The install also compiles the simulation kernel (numba, one kernel per built-in controller law and one for every network
# policy, cached on disk: about 80 s on 2 cores, once), so no later command pays for it; with a C compiler, also the kernel
# of the exported laws (`spatialpend export`).
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test,dask]'
	@echo "compiling the simulation kernel (once; numba caches it on disk) ..."
	$(BIN)/python -W ignore -c "from spatialpend_cli.control import export; from spatialpend_cli.sim import compiled_engine; compiled_engine.load_kernel(); export.load_kernel()"
	touch $(STAMP)

report: $(STAMP)
	$(BIN)/spatialpend report $(REPORT_ARGS)

# On every core (pytest-xdist); PYTEST_ARGS='-n 0' runs it in one process.
test: $(STAMP)
	$(BIN)/python -m pytest -n auto --dist loadgroup $(PYTEST_ARGS)

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean-venv:
	rm -rf $(VENV)
