# The two commands a fresh machine needs (see README): `make hammer` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: setup hammer test lint clean

# setuptools warns on every editable install that a folder named like the package may shadow it
# (we run from the checkout on purpose): PYTHONWARNINGS keeps a first install quiet.
$(BIN)/.installed: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	PYTHONWARNINGS=ignore::UserWarning $(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

setup: $(BIN)/.installed

hammer: setup
	$(BIN)/pvi-cosim run scenarios/hammer.yaml

test: setup
	$(BIN)/ruff check pvi_cosim fmus tests setup.py
	$(BIN)/pytest -q

clean:
	rm -rf build results
