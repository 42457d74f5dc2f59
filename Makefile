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
	$(BIN)/kafsim build-fmus
	$(BIN)/kafsim run paper-sim --subject 2 --summary-json recordings/paper-sim_s2.json --plot recordings/paper-sim_s2.png

test: $(STAMP)
	$(BIN)/python -m pytest

clean:
	rm -rf build $(VENV)
