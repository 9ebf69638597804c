# Two entry points: `make book` and `make test` (see README.md).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

export PYTHONHASHSEED := 0

.PHONY: setup browser test test-types test-pytest test-smoke test-book book clean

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

# mypy, pytest and the smoke notebooks are independent (separate caches' entries, no shared output folder),
# so they run at once: pytest alone keeps about one core busy, the notebooks two; together they fill both
# cores instead of leaving one idle for pytest's minutes. Each stage's output is printed whole when it ends
# (--output-sync); a failing stage fails `make test` once the others have finished.
test: setup browser
	$(BIN)/ruff check .
	$(MAKE) --no-print-directory -j3 --output-sync=target test-types test-pytest test-book

# The strict book build and the browser check need only the smoke notebooks, so they follow them while
# pytest (the longest stage) is still running, instead of after it on an idle core.
test-book: test-smoke
	$(BIN)/dynlcd book build
	$(BIN)/python -m pytest tests/browser

test-types: setup
	$(BIN)/mypy

test-pytest: setup
	MPLBACKEND=Agg $(BIN)/python -m pytest --ignore=tests/browser

test-smoke: setup
	$(BIN)/dynlcd book execute --profile smoke --jobs 2

book: setup
	$(BIN)/dynlcd book execute --profile full --jobs 2
	$(BIN)/dynlcd book build
	@echo "The book is at $(CURDIR)/_build/html/index.html"

clean:
	rm -rf _build .pytest_cache .hypothesis
