# The two commands a fresh machine needs (see README): `make hammer` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: setup hammer test lint clean mutants mutants-fast

# setuptools warns on every editable install that a folder named like the package may shadow it
# (we run from the checkout on purpose): PYTHONWARNINGS keeps a first install quiet.
$(BIN)/.installed: pyproject.toml setup.py
	@echo "make: first run: creating the virtual environment $(VENV) (once)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	@echo "make: installing pvi-cosim and its dependencies into $(VENV) (fmpy, numpy, scipy, matplotlib, ...;"
	@echo "      a few minutes on a fresh machine, nothing is printed while pip works)"
	PYTHONWARNINGS=ignore::UserWarning $(BIN)/python -m pip install --quiet -e '.[test]'
	@echo "make: installed; later runs skip this step"
	touch $@

setup: $(BIN)/.installed

hammer: setup
	@echo "make: running scenarios/hammer.yaml (the first run also builds the FMUs into build/fmus)"
	$(BIN)/pvi-cosim run scenarios/hammer.yaml

test: setup
	$(BIN)/ruff check pvi_cosim fmus tests setup.py
	$(BIN)/pytest -q

# Plant each bug of tests/mutants/mutants.yaml in a copy of the checkout; every one must be caught.
mutants: setup
	$(BIN)/python tests/mutants/run_mutants.py

mutants-fast: setup
	$(BIN)/python tests/mutants/run_mutants.py --fast

clean:
	rm -rf build results
