PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean chromium docs warm

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	$(MAKE) --no-print-directory warm
	touch $(STAMP)

# numba compiles the kernels on first use and caches them (cache=True): compile them at install
# with three tiny runs (flat floor, tracker on the flat floor and on the height map), so that the
# first run after install starts as fast as any other; benchmarks/bench_commands.py times it
warm:
	@echo "compiling the simulation kernels (numba, once: about a minute)"
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	$(BIN)/flatfloor run coast --set scenario.duration=1 --out "$$tmp/coast" --quiet && \
	$(BIN)/flatfloor run circle --set scenario.states=8 --set scenario.duration=12 \
		--out "$$tmp/flat" --quiet && \
	$(BIN)/flatfloor run circle --floor default --set scenario.states=8 \
		--set scenario.duration=12 --out "$$tmp/map" --quiet

demo: $(STAMP)
	$(BIN)/flatfloor run circle --floor default --out out/demo --overwrite
	@echo "demo outputs in out/demo: open out/demo/report.html (metrics.json, timeseries.csv, log.mcap; PNG figures: flatfloor figures out/demo/log.mcap --out out/demo-figures)"

test: $(STAMP) chromium
	$(BIN)/ruff check src tests benchmarks examples docs
	$(BIN)/lint-imports
	$(BIN)/pytest -n auto --dist loadfile -m "not fork"
	$(BIN)/pytest -m fork

# headless Chromium for the report's browser test (Debian's package, without its recommended
# packages: the test drives it over a pipe, so neither the driver nor printing, sharing or
# desktop services are needed; the machine runs as root). The message says what is there after
# the attempt, whatever apt-get's exit status (the install is tried even if the update fails).
CHROMIUM ?= /usr/bin/chromium
APT_GET ?= apt-get
chromium:
	@if [ -x $(CHROMIUM) ]; then :; else \
		echo "installing chromium (Debian, --no-install-recommends) for the report's browser test"; \
		{ $(APT_GET) update -qq; DEBIAN_FRONTEND=noninteractive $(APT_GET) install -y -qq \
			--no-install-recommends chromium; } >/tmp/flatfloor-chromium-install.log 2>&1; \
		if [ -x $(CHROMIUM) ]; then \
			echo "chromium installed: $$($(CHROMIUM) --version 2>/dev/null | head -n 1)"; \
		else \
			echo "could not install chromium (see /tmp/flatfloor-chromium-install.log): the browser test will be skipped"; \
		fi; \
	fi

# the documentation site (mkdocs.yml): docs/ and the docstrings, warnings as errors, into site/;
# tests/test_docs.py builds it the same way in `make test`
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet
	@echo "documentation in site/: open site/index.html, or serve it: $(BIN)/mkdocs serve -a 127.0.0.1:8000"

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_plant.py

clean:
	rm -rf $(VENV) out site
