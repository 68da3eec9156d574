# Two set-up commands: `make run` and `make test` (each creates the venv first).
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed

.PHONY: run test venv clean bench fuzz

$(STAMP): pyproject.toml
	python3.11 -m venv $(VENV) || python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0 || $(PIP) install -q /opt/wheels/torch-2.13.0+cpu-cp311-cp311-manylinux_2_28_x86_64.whl
	$(PIP) install -q -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/dbap serve

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

# Schemathesis against the OpenAPI schema of a live server (tests/fuzz_api.py): no 500, no schema
# violation. CI runs it bounded: make fuzz FUZZ_EXAMPLES=10 FUZZ_SECONDS=75
FUZZ_EXAMPLES ?= 50
FUZZ_SECONDS ?= 300
fuzz: $(STAMP)
	$(PY) -m tests.fuzz_api --max-examples $(FUZZ_EXAMPLES) --max-time $(FUZZ_SECONDS)

clean:
	rm -rf $(VENV)
