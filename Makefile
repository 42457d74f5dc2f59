# kafsim: the two commands a user needs are `make run` and `make test`.
# Both set up .venv on a fresh machine (idempotent: re-installs only when pyproject.toml changes).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test fmus clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

fmus: $(STAMP)
	$(BIN)/kafsim build-fmus

run: $(STAMP)
	$(BIN)/kafsim torques --subject 2 --trajectory sine --rate 100 --out recordings/torques.csv --plot recordings/torques.png

test: $(STAMP)
	$(BIN)/python -m pytest

clean:
	rm -rf build $(VENV)
