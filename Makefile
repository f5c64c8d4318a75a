# Quick start: `make serve` (the service on the built-in catalog) and `make test`.
#
# Both use one virtual environment, .venv. `make serve` installs only what serving needs
# (the project without its extras: no torch, no test tools); `make test` adds the `test`,
# `train`, `fit` and `plot` extras and the Python client. Each set has its own stamp file,
# so `make serve` on a fresh machine installs the small set and a later `make test` the rest.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
SERVE_STAMP := $(VENV)/.installed-serve
TEST_STAMP  := $(VENV)/.installed-test

.PHONY: install install-serve test serve bench clean clean-cache

install: $(TEST_STAMP)
install-serve: $(SERVE_STAMP)

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(SERVE_STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e .
	touch $@

$(TEST_STAMP): $(SERVE_STAMP) pyproject.toml clients/python/pyproject.toml
	$(PY) -m pip install --quiet -e '.[train,fit,plot,test]' -e clients/python
	touch $@

serve: $(SERVE_STAMP)
	$(VENV)/bin/brdf serve --host 127.0.0.1 --port 8000

test: $(TEST_STAMP)
	$(PY) -m pytest -q tests

bench: $(TEST_STAMP)
	$(PY) -m bench

clean: clean-cache
	rm -rf $(VENV) build *.egg-info

# compiled kernels: one folder per version of the kernel sources (brdf/kernel_cache.py)
clean-cache:
	rm -rf brdf/__pycache__/brdf-kernels-*
	find brdf -name '*.nbi' -delete -o -name '*.nbc' -delete
