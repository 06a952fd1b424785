# make demo: set up .venv and run the main job.  make test: set up and run lint, types, tests.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.fjr-installed
DEPS := $(VENV)/.fjr-deps
# A real (not editable) install: it lays out lib/fjr_control and the ament
# index exactly as ros2 run expects, so it is re-done whenever a source changes.
SOURCES := $(shell find fjr_control fjr_plant_sim config resource -type f -not -name '*.pyc')

.PHONY: setup demo readme-figure doc-parameters readme-params interface-docs test test-fast lint clean bench

$(DEPS): requirements.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	@touch $@

$(STAMP): $(DEPS) setup.py setup.cfg package.xml $(SOURCES)
	rm -rf build
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --force-reinstall .
	@touch $@

setup: $(STAMP)

demo: setup
	$(VENV)/bin/fjr demo --output demo-output --force

# The README's figure, from a demo run.
readme-figure: demo
	mkdir -p doc && cp demo-output/fig6_error_compare.png doc/fig6_error_compare.png

# The parameter tables of doc/parameters.md, from the parameter specs (test/unit/test_parameter_docs.py fails
# when they differ): run it after adding or changing a parameter. readme-params is its old name.
doc-parameters: setup
	$(PY) -m fjr_control.parameter_docs doc/parameters.md

readme-params: doc-parameters

# doc/interfaces.md's record-layout tables, from the layouts in fjr_control/wire.py (test/unit/test_record_docs.py).
interface-docs: setup
	$(PY) -m fjr_control.record_docs doc/interfaces.md

lint: setup
	$(VENV)/bin/ruff check fjr_control fjr_plant_sim test bench
	$(VENV)/bin/ruff format --check --quiet fjr_control fjr_plant_sim test bench
	$(VENV)/bin/mypy

# Every test. The DDS tests run on DDS_WORKERS pytest-xdist workers at normal priority (their time
# is mostly waiting on processes and lockstep round trips; their in-test readers are late joiners
# and their service calls wait for one reply, so a slow worker delays them and does not fail them;
# DDS_WORKERS=1 runs them one at a time, as if alone). Beside them,
# under nice, the tests that start no DDS run on TEST_WORKERS pytest-xdist workers (worksteal evens
# out tests of 0.01 to 80 s; an expensive shared fixture is computed once for all workers:
# test/harness/shared.py): they take the CPU the DDS tests leave idle while they wait on processes
# and lockstep round trips. Their output goes to TEST_LOG, printed when both are done. Then the tests
# marked timing (a wall-clock bound) one at a time, with nothing of the suite beside them. Exit
# status 5 (nothing selected, e.g. PYTEST_ARGS="-k law" selects no DDS test) is not a failure.
# The test modules' bytecode (pytest's assertion rewrite) is kept in their __pycache__ (git ignores
# it) even where PYTHONDONTWRITEBYTECODE is set: each of the five pytest processes of make test would
# otherwise parse and rewrite every test file again, about 3.5 CPU-s each.
TEST_ENV := PYTHONDONTWRITEBYTECODE=
TEST_WORKERS ?= 2
DDS_WORKERS ?= 2
TEST_NICE ?= 10
TEST_LOG ?= build/test-without-dds.log
test: lint
	@mkdir -p $(dir $(TEST_LOG)); export $(TEST_ENV); nice -n $(TEST_NICE) $(PY) -m pytest -n $(TEST_WORKERS) --dist worksteal -m "not ros and not timing" \
		$(PYTEST_ARGS) > $(TEST_LOG) 2>&1 & others=$$!; \
	$(PY) -m pytest -n $(DDS_WORKERS) --dist worksteal -m "ros and not timing" $(PYTEST_ARGS); dds=$$?; \
	wait $$others; without_dds=$$?; \
	echo "--- the tests without DDS ($(TEST_LOG)):"; cat $(TEST_LOG); \
	$(PY) -m pytest -m timing $(PYTEST_ARGS); timing=$$?; \
	echo "make test: exit status $$dds (DDS), $$without_dds (without DDS), $$timing (timing)"; \
	for status in $$dds $$without_dds $$timing; do test $$status -eq 0 -o $$status -eq 5 || exit 1; done

# The fast loop: no DDS, no test marked slow (whole-scenario runs, fits, builds; test/conftest.py).
test-fast: setup
	$(TEST_ENV) $(PY) -m pytest -m "not ros and not slow" $(PYTEST_ARGS)

# Benchmarks print figures (ratios against a baseline run side by side); none is a test.
bench: setup
	$(PY) bench/core_step.py
	$(PY) bench/record_pack.py
	$(PY) bench/record_publish.py
	$(PY) bench/lockstep_rate.py
	$(PY) bench/realtime_latency.py
	$(PY) bench/analyze_throughput.py
	$(PY) bench/scenarios.py
	$(PY) bench/safety_margins.py
	$(PY) bench/noise.py
	$(PY) bench/identify.py
	$(PY) bench/warm_start.py
	$(PY) bench/batch_loop.py

clean:
	rm -rf $(VENV) build *.egg-info
