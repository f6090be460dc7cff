# celldepth — developer entry points. Every target creates .venv itself on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP_RUN := $(VENV)/.stamp-run
STAMP_DEV := $(VENV)/.stamp-dev

.PHONY: serve test test-slow test-container lint bench bench-fill proto clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip setuptools wheel

$(STAMP_RUN): pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e ".[serve]" "grpcio-tools>=1.66"
	$(BIN)/python -m service.api.grpc.build
	touch $@

$(STAMP_DEV): pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q "torch==2.13.0"
	$(BIN)/pip install -q -e ".[serve,train,dev]"
	$(BIN)/python -m service.api.grpc.build
	touch $@ $(STAMP_RUN)

serve: $(STAMP_RUN)
	$(BIN)/celldepth serve

lint: $(STAMP_DEV)
	$(BIN)/ruff check service training tests benchmarks setup.py
	$(BIN)/ruff format --check service training tests benchmarks setup.py
	$(BIN)/mypy service training benchmarks

test: lint browser
	$(BIN)/python -m pytest -m "not slow" -q

test-slow: $(STAMP_DEV)
	$(BIN)/python -m pytest -m slow -q

test-container: $(STAMP_DEV)
	bash docker/test-container.sh

bench-fill: $(STAMP_DEV)
	$(BIN)/python benchmarks/bench_global_fill.py

BENCH_MODEL ?= service/models/celldepth-default.onnx
bench: $(STAMP_DEV)
	$(BIN)/python benchmarks/bench_global_fill.py --json benchmarks/results/global_fill.json
	if $(BIN)/python -c "import torch" 2>/dev/null; then \
	  $(BIN)/python benchmarks/bench_torch_vs_ort.py --model $(BENCH_MODEL) \
	    --runs 10 --json benchmarks/results/torch_vs_ort.json; fi
	$(BIN)/celldepth bench --model $(BENCH_MODEL) --out benchmarks/results

clean:
	rm -rf $(VENV) build *.egg-info service/api/grpc/_gen .pytest_cache .mypy_cache .ruff_cache

# Debian's Chromium for the viewer's browser tests (tests/browser): apt-get, only when missing.
.PHONY: browser test-browser
browser:
	bash tests/browser/install-chromium.sh

test-browser: $(STAMP_DEV) browser
	$(BIN)/python -m pytest -q tests/browser
