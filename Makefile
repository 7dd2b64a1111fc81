# The README's commands: `make demo` runs the main job on the shipped sample,
# `make test` runs the tests. Both create .venv/ on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test test-fast lint format bench baseline clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: install
	$(BIN)/ccm deform samples/cylinder/rig.json samples/cylinder/anim.json -o demo-out
	@echo "cylinder frames written to demo-out/ccm/ (SVG, PNG and vertex CSV per frame)"

test: install
	$(BIN)/python -m pytest -q

# The quick loop: everything but the tests marked slow (fuzzing, signals,
# subprocess start-up), on every core; `make test` and CI run those too.
test-fast: install
	$(BIN)/python -m pytest -q -m "not slow" -n auto

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: install
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: install
	$(BIN)/python bench/bench.py

# Regenerate the golden frames in tests/baseline/ after an intended change.
baseline: install
	$(BIN)/python tests/golden.py

clean:
	rm -rf $(VENV) demo-out ccm-out .pytest_cache
