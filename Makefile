# Two commands for a newcomer: `make pipeline` and `make test`. Each sets up .venv when missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TRIALS ?= sample_data
OUT    ?= out
# `make -j4 pipeline` runs 4 trials at a time (the -j value is read from MAKEFLAGS); JOBS=4 too.
JOBS   ?= $(patsubst -j%,%,$(filter -j%,$(MAKEFLAGS)))
FUZZ_MUTANTS ?= 5000
FUZZ_SEED    ?= 20261213

.PHONY: pipeline test bench lint fuzz clean setup wheel screenshots

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

pipeline: $(STAMP)
	$(BIN)/gait run $(TRIALS) --out $(OUT) $(if $(JOBS),--jobs $(JOBS))

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m bench.run --out bench/results.md

# Many more damaged C3D files than CI's 500, through every stage (tests/test_fuzz.py).
fuzz: $(STAMP)
	GAIT_FUZZ_MUTANTS=$(FUZZ_MUTANTS) GAIT_FUZZ_SEED=$(FUZZ_SEED) GAIT_FUZZ_STAGES=all \
		$(BIN)/python -m pytest tests/test_fuzz.py -s -p no:cacheprovider

# A wheel in dist/ (package data: pipeline/configs, the report templates). build/ is removed
# first: setuptools keeps files of an earlier build there and would ship a deleted module.
wheel: $(STAMP)
	rm -rf build dist
	$(BIN)/python -m pip wheel --no-deps --quiet -w dist .

# The README's images (docs/report.png, docs/viewer.png, docs/session.png) from a fresh run of
# sample_data, in headless Chromium (/usr/bin/chromium; ../shared/BROWSER.md).
screenshots: $(STAMP)
	$(BIN)/python docs/screenshots.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

clean:
	rm -rf $(OUT) .cache build dist
