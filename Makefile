# Quick start: `make serve` (the service on the built-in catalog) and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test serve bench clean clean-cache

install: $(STAMP)

$(STAMP): pyproject.toml clients/python/pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[train,test]' -e 'clients/python[fast]'
	touch $(STAMP)

test: install
	$(PY) -m pytest -q tests

serve: install
	$(VENV)/bin/brdf serve --host 127.0.0.1 --port 8000

bench: install
	$(PY) -m bench

clean: clean-cache
	rm -rf $(VENV) build *.egg-info

# numba's cache (cache=True) checks only the file of the compiled function itself: after
# editing a kernel helper that another module inlines, drop the cache
clean-cache:
	find brdf -name '*.nbi' -delete -o -name '*.nbc' -delete
