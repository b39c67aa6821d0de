# One-command set-up: every target creates .venv and installs requirements.txt when missing or changed.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
CASE ?= a255_exp3_rot60
METHOD ?= soco
# make demo SECURE=1: security enforced, every node its enclave of KEYSTORE (made when missing)
SECURE ?= 0
KEYSTORE ?= out/keystore

.PHONY: demo test bench lint colcon-test clean

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install -q --disable-pip-version-check --no-deps -e .
	@touch $(STAMP)

demo: $(STAMP)
	$(if $(filter 1,$(SECURE)),test -d $(KEYSTORE)/enclaves || $(VENV)/bin/socovs-keystore create $(KEYSTORE))
	$(VENV)/bin/socovs-demo --case $(CASE) --method $(METHOD) --out out \
		$(if $(filter 1,$(SECURE)),--keystore $(KEYSTORE))

test: $(STAMP)
	$(PY) -m pytest -q test

bench: $(STAMP)
	$(PY) -m bench.run_all --out docs/benchmarks.md

lint: $(STAMP)
	$(PY) -m flake8 socovs_ros test bench launch

colcon-test: $(STAMP)
	$(PY) -m pytest -q test/test_colcon.py

clean:
	rm -rf $(VENV) build install log out
