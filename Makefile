# The two commands of the README:
#   make demo   - set up, then run the main job end to end on the bundled default demonstration
#   make test   - set up, then run the test suite
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: setup demo test bench clean

setup:
	bash scripts/setup.sh

demo: setup
	$(VENV)/bin/pbd-bt demo

test: setup
	$(PY) -m pytest -q $(PYTEST_ARGS)

bench: setup
	$(VENV)/bin/pbd-bt bench --quick

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
