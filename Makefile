# Every target bootstraps .venv itself: a fresh clone needs nothing but python3.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
CONFIG ?= etc/driverwom/floor8.xml
LOOPS  ?= 100

.PHONY: run test lint bench demo clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

## run: scan the simulated radio with the example site, live table on screen + run.csv
run: $(STAMP)
	$(BIN)/driverwom -c $(CONFIG) -w sim -C 9 -o run.csv -l $(LOOPS)

## test: lint, then the whole test suite
test: lint
	$(BIN)/pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .

## bench: hot-path costs, printed as numbers and ratios
bench: $(STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

## demo: sim radio -> driverwom daemon -> Zenoh -> jiwyd; demo-out/demo.png + summary
demo: $(STAMP)
	$(BIN)/python -m driverwom.jiwy.demo --seconds 30 --out demo-out

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache demo-out
