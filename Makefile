# Two set-up commands: `make run` and `make test` (each creates the venv first).
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed

.PHONY: run test venv clean bench fuzz

INSTALL_LOG := $(VENV)/install.log

# pip's output goes to $(INSTALL_LOG); on a failure its tail is shown.
$(STAMP): pyproject.toml
	@echo "dbap: creating $(VENV) and installing (a few minutes the first time; log: $(INSTALL_LOG))"
	@python3.11 -m venv $(VENV) || python3 -m venv $(VENV)
	@( $(PIP) install --upgrade pip && $(PIP) install torch==2.13.0 && $(PIP) install -e '.[test]' ) \
		> $(INSTALL_LOG) 2>&1 || { tail -n 30 $(INSTALL_LOG); echo "dbap: install failed, see $(INSTALL_LOG)"; exit 1; }
	@touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	@echo "dbap: a fresh database prints a sign-in URL below; more operators: $(VENV)/bin/dbap token create NAME"
	@$(VENV)/bin/dbap serve

# Test files run in TEST_WORKERS processes (pytest-xdist), a file's tests in one of them (its
# module fixtures — a server, a browser, a Ray cluster — start once): most tests wait on a server, a
# worker process or Chromium, so two processes keep a 2-core machine busy (a clean-clone `bash .ci/run`:
# the suite in 489 s, against 792 s in one process when it was smaller; CI in all 671 s).
TEST_WORKERS ?= 2
test: $(STAMP)
	$(VENV)/bin/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# Schemathesis against the OpenAPI schema of a live server (tests/fuzz_api.py): no 500, no schema
# violation. CI runs it bounded: make fuzz FUZZ_EXAMPLES=10 FUZZ_SECONDS=75
FUZZ_EXAMPLES ?= 50
FUZZ_SECONDS ?= 300
fuzz: $(STAMP)
	$(PY) -m tests.fuzz_api --max-examples $(FUZZ_EXAMPLES) --max-time $(FUZZ_SECONDS)

clean:
	rm -rf $(VENV)
