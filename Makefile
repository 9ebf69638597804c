# Two entry points: `make book` and `make test` (see README.md).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

export PYTHONHASHSEED := 0

.PHONY: setup test book clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".[test,book]"
	touch $@

test: setup
	MPLBACKEND=Agg $(BIN)/python -m pytest
	$(BIN)/dynlcd book execute --profile smoke
	$(BIN)/dynlcd book build

book: setup
	$(BIN)/dynlcd book execute --profile full
	$(BIN)/dynlcd book build
	@echo "The book is at $(CURDIR)/_build/html/index.html"

clean:
	rm -rf _build .pytest_cache .hypothesis
