# Every target creates .venv and installs the project into it when missing, so on a fresh
# machine `make demo` and `make test` are the only commands a user types.
PYTHON ?= python3
TORCH  ?= 2.13.0
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEV    := $(VENV)/.installed-dev

.PHONY: demo test lint bench clean venv

venv: $(STAMP)

# The demo needs the library and the report extra only.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[report]"
	touch $(STAMP)

# Tests, lint and benchmarks: every optional extra. The training test fits a tiny model, so
# torch comes first as its CPU build (a plain `torch` would pull the CUDA stack).
$(DEV): $(STAMP) pyproject.toml
	$(BIN)/python -m pip install --quiet "torch==$(TORCH)"
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(DEV)

demo: $(STAMP)
	$(BIN)/labeltools demo -o demo-out --overwrite

# One test process per core (at most 4); a test module's tests stay in
# one process so that its fixtures are built once. Plain `pytest` runs them serially.
test: $(DEV)
	$(BIN)/python -m pytest -q -n auto --maxprocesses 4 --dist loadscope

lint: $(DEV)
	$(BIN)/ruff check labeltools tests benchmarks
	$(BIN)/ruff format --check labeltools tests benchmarks
	$(BIN)/mypy labeltools

bench: $(DEV)
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) demo-out .pytest_cache .mypy_cache .ruff_cache
