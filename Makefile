# Two commands on a fresh machine: `make demo` and `make test`. Both install first.
SHELL := /bin/bash
UV_VERSION := 0.13.8
UV := $(shell command -v uv 2>/dev/null || echo .tools/bin/uv)
PY := .venv/bin/python
SAFEX := .venv/bin/safex
export UV_LINK_MODE := copy

.PHONY: install demo test test-fast lint bench clean

install: .venv/.installed

.tools/bin/uv:
	python3 -m venv .tools
	.tools/bin/pip install --quiet uv==$(UV_VERSION)

.venv/.installed: pyproject.toml uv.lock $(UV)
	$(UV) sync --frozen --all-extras --compile-bytecode --quiet
	touch $@

demo: install
	$(SAFEX) reproduce --profile quick

lint: install
	.venv/bin/ruff check .

# --durations: the slowest tests, printed by every CI run (the suite must stay under 15 minutes)
test: install lint
	$(PY) -m pytest -q -n auto --dist loadgroup --durations=15

test-fast: install
	$(PY) -m pytest -q -n auto --dist loadgroup -m "not slow"

bench: install
	$(PY) bench/throughput.py
	$(PY) bench/learning.py
	$(PY) bench/pretrain.py
	$(PY) bench/floor.py

clean:
	rm -rf .venv .tools .pytest_cache .ruff_cache
