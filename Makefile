# Two entry points a newcomer needs: `make sim` and `make test`. Both build their own venv.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: sim test test-slow fuzz lint bench clean unit-check wheel wheel-check systemd-try dialect

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,gcs,campaign]'
	touch $(STAMP)

sim: $(STAMP)
	$(BIN)/autopilot sim --scenario paper-square

# The MAVLink dialect of the ground-station link, from autopilot/gcs/message_definitions/.
dialect: $(STAMP)
	$(BIN)/python -m autopilot.gcs.dialect_gen

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/hadolint Dockerfile

test: lint
	$(BIN)/pytest -q -m "not slow"

test-slow: $(STAMP)
	$(BIN)/pytest -q -m slow

fuzz: $(STAMP)
	HYPOTHESIS_PROFILE=long $(BIN)/pytest -q tests -k "fuzz or property"

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

# The systemd unit as `autopilot service install` writes it: systemd-analyze must say nothing.
unit-check: $(STAMP)
	mkdir -p build/unit
	$(BIN)/autopilot service unit > build/unit/autopilot.service
	systemd-analyze verify build/unit/autopilot.service > build/unit/verify.txt 2>&1 \
		|| { cat build/unit/verify.txt; exit 1; }
	@if [ -s build/unit/verify.txt ]; then cat build/unit/verify.txt; exit 1; fi
	@echo "unit-check: systemd-analyze verify: autopilot.service clean"

# The wheel, alone: built from the tree, installed into a fresh venv (dependencies from the
# pip cache), then run from outside the source tree.
wheel: $(STAMP)
	rm -rf build/dist
	$(BIN)/pip wheel --quiet --no-deps --wheel-dir build/dist .

wheel-check: wheel
	rm -rf build/wheel-venv
	$(PYTHON) -m venv build/wheel-venv
	build/wheel-venv/bin/pip install --quiet build/dist/*.whl
	bash .ci/wheel-check build/wheel-venv

# The unit under a real systemd (PID 1 of private namespaces; needs root): readiness, the
# watchdog restarting a hung daemon, the journal, a clean stop. The wheel is installed in a
# venv on the system's Python, as on the boat (the service cannot see a Python in /root).
systemd-try: wheel
	rm -rf build/system-venv
	/usr/bin/python3 -m venv build/system-venv
	build/system-venv/bin/pip install --quiet build/dist/*.whl
	bash deploy/systemd-try.sh build/system-venv

clean:
	rm -rf $(VENV) build *.egg-info
