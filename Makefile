# Two set-up commands (README): `make demo` runs the main job on the bundled default, `make test` runs
# every test. Both create .venv on first use, so a fresh machine needs nothing else.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean-venv

$(STAMP): pyproject.toml training/pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]' -e './training[torch]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/edge-run --demo

test: $(STAMP)
	$(BIN)/python -m pytest -q tests; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

bench: $(STAMP)
	$(BIN)/edge-run --bench

clean-venv:
	rm -rf $(VENV)
