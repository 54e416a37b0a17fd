# The two entry points (README.md): `make demo` and `make test`. Only Python ≥ 3.11 and make needed.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml Makefile | cksum | cut -d' ' -f1)

.PHONY: setup demo test bench clean

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	# MAVProxy for the real-client tests: its GUI dependencies are not needed headless, so it is
	# installed without them, plus the few modules it imports at start (docs/connecting.md,
	# "Headless MAVProxy and MAVSDK").
	$(PY) -m pip install --quiet --no-deps 'mavproxy==1.8.75' pyserial pynmeagps defusedxml
	rm -f $(VENV)/.installed-*
	# Compile every kernel once into numba's cache, so the first flights (two side by side in the
	# demo, two tests at a time) do not all compile at once.
	$(PY) -m ground warm-up
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(PY) -m ground demo --log-dir logs

test: $(STAMP)
	$(PY) -m pytest -n 2 tests

bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[bench]'
	$(PY) bench/run_all.py

clean:
	rm -rf $(VENV)
