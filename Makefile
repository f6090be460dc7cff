# celldepth — developer entry points. Every target creates .venv itself on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
TYPECHECK := build/typecheck
# .venv holds exactly one lock, requirements*.txt (install/venv.sh makes it anew when the
# lock changes): dev for the targets below, serve for `make serve` alone.
VENV_DEV := PY=$(PY) bash install/venv.sh dev
VENV_SERVE := PY=$(PY) bash install/venv.sh serve

.PHONY: serve test test-slow test-container lint lock bench bench-fill proto clean venv

venv:
	$(VENV_DEV)

# Re-resolve every lock from pyproject.toml (pip-tools); commit the locks with the change.
lock:
	bash install/lock.sh

serve:
	$(VENV_SERVE)
	$(BIN)/celldepth serve

lint: venv
	$(BIN)/ruff check service training tests benchmarks setup.py install
	$(BIN)/ruff format --check service training tests benchmarks setup.py install
	@# mypy cannot follow setuptools' editable import hook from `celldepth` to service/ and
	@# training/ (setup.py): a tree of links gives it the installed layout, made anew each run.
	rm -rf $(TYPECHECK) && mkdir -p $(TYPECHECK)/celldepth
	for e in service/*; do [ "$${e##*/}" = __pycache__ ] || ln -s "$(CURDIR)/$$e" $(TYPECHECK)/celldepth/; done
	ln -s "$(CURDIR)/training" $(TYPECHECK)/celldepth/training
	MYPYPATH=$(TYPECHECK) $(BIN)/mypy -p celldepth -p benchmarks

test: lint browser
	$(BIN)/python -m pytest -m "not slow" -q

test-slow: venv
	$(BIN)/python -m pytest -m slow -q

test-container: venv
	bash docker/test-container.sh

bench-fill: venv
	$(BIN)/python benchmarks/bench_global_fill.py

BENCH_MODEL ?= service/models/celldepth-default.onnx
bench: venv
	$(BIN)/python benchmarks/bench_global_fill.py --json benchmarks/results/global_fill.json
	if $(BIN)/python -c "import torch" 2>/dev/null; then \
	  $(BIN)/python benchmarks/bench_torch_vs_ort.py --model $(BENCH_MODEL) \
	    --runs 10 --json benchmarks/results/torch_vs_ort.json; fi
	$(BIN)/celldepth bench --model $(BENCH_MODEL) --out benchmarks/results

clean:
	rm -rf $(VENV) build/lib build/bdist* *.egg-info service/api/grpc/_gen .pytest_cache .mypy_cache .ruff_cache

# Debian's Chromium for the viewer's browser tests (tests/browser): apt-get, only when missing.
.PHONY: browser test-browser
browser:
	bash tests/browser/install-chromium.sh

test-browser: venv browser
	$(BIN)/python -m pytest -q tests/browser

# The README's picture of the viewer: remade when the bundled model's card or the viewer changes
# (tests/browser/test_screenshot.py fails while it shows another model than the card).
SCREENSHOT_DEPS := service/models/celldepth-default.json service/models/celldepth-default.onnx \
  $(wildcard service/api/rest/viewer/*) tests/browser/make_screenshot.py examples/brightfield.png
.PHONY: screenshot card
screenshot: docs/viewer.png
docs/viewer.png: $(SCREENSHOT_DEPS) | venv browser
	$(BIN)/python -m tests.browser.make_screenshot $@

# Rewrite the bundled model's card from an evaluation report (celldepth-train card), then the
# screenshot: make card REPORT=reports CARD_ARGS="--train-data ... --card-command ..."
MODEL ?= service/models/celldepth-default.onnx
REPORT ?= reports
card: venv
	$(BIN)/celldepth-train card $(MODEL) --report $(REPORT) $(CARD_ARGS)
	$(MAKE) docs/viewer.png
