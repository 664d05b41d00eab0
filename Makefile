# One-word entry points. `make test` and `make demo` create .venv on their own.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
# The venv is (re)installed when any pinned requirement or the package metadata changes.
STAMP := $(VENV)/.stamp-$(shell cat requirements/*.txt setup.py setup.cfg package.xml | sha1sum | cut -c1-12)
# DDS stays on this machine; each run starts from its own domain, and test/conftest.py
# locks a free domain per test from there (so concurrent runs never share one).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= $(shell echo $$(( $$$$ % 90 + 1 )))
export PYTHONDONTWRITEBYTECODE := 1
# What `make test` runs (pytest options, including the per-test timeout, are in setup.cfg).
TESTS ?= test

.PHONY: venv test demo faults lint bench tables clean

venv: $(STAMP)

# Two `make` runs in one tree must not install into the venv at the same time: the
# install holds a lock (per checkout, in /tmp) and is skipped if the other run did it.
VENV_LOCK := /tmp/twowheel_ros_venv_$(shell echo '$(CURDIR)' | sha1sum | cut -c1-12).lock
PIP := $(VPY) -m pip install --quiet --disable-pip-version-check

$(STAMP):
	@set -e; exec 9>$(VENV_LOCK); flock 9; \
	if [ -f $@ ]; then exit 0; fi; \
	if [ ! -x $(VPY) ] || ! $(VPY) -c 'import sys' 2>/dev/null; then \
	  echo "creating $(VENV) with $(PYTHON)"; rm -rf $(VENV); $(PYTHON) -m venv $(VENV); fi; \
	rm -f $(VENV)/.stamp-*; \
	echo 'installing requirements/dev.txt and the package (pip install -e .) into $(VENV)'; \
	$(PIP) -r requirements/dev.txt; \
	$(PIP) --no-deps --no-build-isolation --use-pep517 -e .; \
	touch $@

# pytest exits 5 when it collected nothing: that is a failure, not a pass.
test: venv
	$(VPY) -m pytest -q $(TESTS); rc=$$?; if [ $$rc -eq 5 ]; then echo 'pytest collected no tests: failing'; exit 1; fi; exit $$rc

demo: venv
	$(VPY) -m twowheel_ros.ros.recording.report --out report

# The fault matrix: every row run on the simulated graph, report/faults/faults.{json,md}.
faults: venv
	$(VPY) -m twowheel_ros.ros.fault_matrix --out report/faults

lint: venv
	$(VPY) -m pytest -q test/test_flake8.py test/test_pep257.py test/test_package_xml.py

# The speed benches (bench/perf/, each with --quick; FULL=1 for their own longer defaults)
# into bench/results/perf.json, then the table.
bench: venv
	$(VPY) bench/perf/run_perf.py $(if $(FULL),--full,)

# The result tables of doc/results.md and doc/performance.md, from the fresh JSON of
# `make demo` (report/summary.json) and the benches (bench/results/), copied to doc/data/.
tables: venv
	$(VPY) tools/results_tables.py --collect

clean:
	rm -rf $(VENV) build install log report
