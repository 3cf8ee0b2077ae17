PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean chromium

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/flatfloor run circle --floor default --out out/demo
	@echo "demo outputs in out/demo: open out/demo/report.html (metrics.json, timeseries.csv, log.mcap, figures/)"

test: $(STAMP) chromium
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/lint-imports
	$(BIN)/pytest

# headless Chromium for the report's browser test (Debian's package; the machine runs as root)
chromium:
	@test -x /usr/bin/chromium || { \
		echo "installing chromium (Debian) for the report's browser test"; \
		(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
			chromium chromium-driver) >/dev/null 2>&1 \
		|| echo "could not install chromium: the browser test will be skipped"; }

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_plant.py

clean:
	rm -rf $(VENV) out
