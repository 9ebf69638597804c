# Two entry points: `make book` and `make test` (see README.md).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

export PYTHONHASHSEED := 0

.PHONY: setup browser test book clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".[test,book]"
	touch $@

# Headless Chromium for the rendered-book check (Debian packages; needs root).
browser:
	@if command -v chromium >/dev/null && command -v chromedriver >/dev/null; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null; \
	else echo "note: install Debian's chromium and chromium-driver for the browser check"; fi

test: setup browser
	$(BIN)/ruff check .
	$(BIN)/mypy
	MPLBACKEND=Agg $(BIN)/python -m pytest --ignore=tests/browser
	$(BIN)/dynlcd book execute --profile smoke --jobs 2
	$(BIN)/dynlcd book build
	$(BIN)/python -m pytest tests/browser

book: setup
	$(BIN)/dynlcd book execute --profile full --jobs 2
	$(BIN)/dynlcd book build
	@echo "The book is at $(CURDIR)/_build/html/index.html"

clean:
	rm -rf _build .pytest_cache .hypothesis
