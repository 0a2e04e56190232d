# The README's two commands, and the everyday ones. VENV can point at an existing environment.
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: install demo test lint bench

$(PY):
	python3 -m venv $(VENV)

install: $(PY)
	$(PY) -m pip install -q -e '.[test]'

demo: install
	$(VENV)/bin/uaicrl train

test: install
	$(PY) -m pytest

lint: install
	$(VENV)/bin/ruff check .

bench: install
	$(VENV)/bin/uaicrl train --seeds 5 --out runs/bench --overwrite
