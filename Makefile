# contwrench_ros developer Makefile.
#
#   make demo    build, then run the live demo (simulated load cells -> estimator)
#   make test    build, then run the test suite against the installed package
#   make bench   build, then every bench/bench_*.py (the soak for SOAK_SECONDS, default 60 s;
#                the 10-minute soak of issue 6: make bench SOAK_SECONDS=600)
#
# Everything runs inside a local virtualenv ($(VENV)) created from the pinned
# requirements.txt; no system ROS installation is needed. See docs/build.md.

SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
.DEFAULT_GOAL := help

# Interpreter used to create the virtualenv: python3.12 if it runs, else a
# pyenv-installed 3.12, else python3. The ROS wheels in requirements.txt are
# built for CPython 3.12; anything older than 3.11 is refused (the recipes use
# `python -P` so the source tree never shadows the installed package).
ifeq ($(origin PYTHON),undefined)
PYTHON := $(shell for p in python3.12 $$(pyenv root 2>/dev/null)/versions/3.12*/bin/python3.12 python3; do \
            if "$$p" -c 'import sys' >/dev/null 2>&1; then command -v "$$p"; break; fi; done)
endif
VENV ?= .venv
# ROS_DOMAIN_ID for this run: derived from the shell's pid, in 1..100 (never 0),
# so parallel runs on one machine rarely share a domain. Override: make test DOMAIN=42
ifeq ($(origin DOMAIN),undefined)
DOMAIN := $(shell echo $$(( $$$$ % 100 + 1 )))
endif
DEMO_SECONDS ?= 8
# Simulator rate of `make demo` [Hz]; empty = the shipped load_cell_sim.yaml (1000 Hz)
DEMO_RATE ?=
# Length of bench/bench_soak.py in `make bench` [s]; 600 is the full soak of issue 6
SOAK_SECONDS ?= 60
# Which benchmarks `make bench` runs
BENCH ?= bench/bench_*.py
PYTEST_ARGS ?=
# What pytest collects; narrow it with e.g. TESTS=test/package/test_launch_file.py
TESTS ?= test

INSTALL_BASE := install
BUILD_STAMP := $(INSTALL_BASE)/.contwrench_build_stamp
PYTEST_RC_FILE := log/pytest_exit_code

# Everything that ends up in the install tree; directories are listed too so an
# added or removed file changes a prerequisite's mtime.
PACKAGE_SOURCES := setup.py setup.cfg package.xml \
    $(shell find contwrench_ros config launch bags scripts resource \
            -name __pycache__ -prune -o -print 2>/dev/null)

# Shell prologue for every target that runs project code: venv + colcon
# overlay + DDS confined to this host and to this run's domain.
RUN_ENV = . $(VENV)/bin/activate && . $(INSTALL_BASE)/setup.bash && \
    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=$(DOMAIN) &&

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID := $(DOMAIN)

.PHONY: help venv build test demo bench list clean distclean

help:
	@echo "targets: venv build test demo bench list clean distclean"
	@echo "variables: PYTHON=$(PYTHON) VENV=$(VENV) DOMAIN=$(DOMAIN) (per run) DEMO_SECONDS=$(DEMO_SECONDS) DEMO_RATE=$(DEMO_RATE) TESTS=$(TESTS) PYTEST_ARGS=$(PYTEST_ARGS) SOAK_SECONDS=$(SOAK_SECONDS) BENCH=$(BENCH)"

venv: $(VENV)/.installed

$(VENV)/.installed: requirements.txt
	@if [ -z "$(PYTHON)" ]; then echo "ERROR: no Python interpreter found; set PYTHON=/path/to/python3.12" >&2; exit 1; fi
	@"$(PYTHON)" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' || \
	    { echo "ERROR: $(PYTHON) is Python $$("$(PYTHON)" -c 'import platform; print(platform.python_version())'); 3.11 or newer is required (3.12 for the ROS wheels)" >&2; exit 1; }
	@"$(PYTHON)" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 12) else 1)' || \
	    echo "WARNING: $(PYTHON) is not CPython 3.12; the ros-jazzy-* wheels are cp312 only and may not install" >&2
	[ -x $(VENV)/bin/python ] || "$(PYTHON)" -m venv $(VENV)
	touch $(VENV)/COLCON_IGNORE
	$(VENV)/bin/python -m pip install -r requirements.txt
	touch $@

# Plain (copying) colcon build, re-run only when a package source changed;
# the tests and the demo run the installed executables.
build: $(BUILD_STAMP)

# After the build, the constant-curvature one-sample kernels are compiled ahead of time (numba's pycc,
# models/constant_curvature/_aot.py) into the installed package and copied into the source tree
# (contwrench_ros/models/constant_curvature/_cc_aot*.so, git-ignored), so that the estimator loads them
# without importing numba (far less resident memory, no compile at start: docs/performance.md); the same step fills
# numba's JIT cache, the fallback. Without numba or a C compiler this only says so.
$(BUILD_STAMP): $(VENV)/.installed $(PACKAGE_SOURCES)
	. $(VENV)/bin/activate && colcon build --base-paths . --install-base $(INSTALL_BASE)
	@$(RUN_ENV) so=$$(python -P -m contwrench_ros.models.constant_curvature._aot) && \
	    cp "$$so" contwrench_ros/models/constant_curvature/.cc_aot.tmp && \
	    mv -f contwrench_ros/models/constant_curvature/.cc_aot.tmp contwrench_ros/models/constant_curvature/$$(basename "$$so") && \
	    echo "built $$so and copied it into the source tree" || \
	    echo "NOTE: the compiled one-sample kernels were not built ahead of time (numba or a C compiler missing?)" >&2
	touch $@

list: $(VENV)/.installed
	. $(VENV)/bin/activate && colcon list --base-paths .

# pytest's exit code is propagated and also written to $(PYTEST_RC_FILE) for
# .ci/run; exit code 5 (no tests collected) is a failure.
test: build
	@mkdir -p log
	@echo "pytest with ROS_DOMAIN_ID=$(DOMAIN) ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"
	@rc=0; $(RUN_ENV) python -P -m pytest $(TESTS) -q $(PYTEST_ARGS) || rc=$$?; \
	echo $$rc > $(PYTEST_RC_FILE); \
	if [ $$rc -eq 5 ]; then echo "ERROR: pytest collected no tests (exit code 5)" >&2; \
	elif [ $$rc -ne 0 ]; then echo "ERROR: pytest failed with exit code $$rc (ROS_DOMAIN_ID=$(DOMAIN))" >&2; fi; \
	exit $$rc

demo: build
	$(RUN_ENV) python -P -m contwrench_ros.demo --seconds $(DEMO_SECONDS) $(if $(DEMO_RATE),--rate $(DEMO_RATE))

bench: build
	@rc=0; found=0; for script in $(BENCH); do \
	    [ -e "$$script" ] || continue; found=1; \
	    args=""; [ "$$(basename "$$script")" = bench_soak.py ] && args="--seconds $(SOAK_SECONDS)"; \
	    echo "== python -P $$script $$args (ROS_DOMAIN_ID=$(DOMAIN))"; \
	    ( $(RUN_ENV) python -P "$$script" $$args ) || { echo "FAILED: $$script" >&2; rc=1; }; \
	done; \
	[ $$found -eq 1 ] || echo "no bench/bench_*.py scripts found"; \
	exit $$rc

clean:
	rm -rf build install log

distclean: clean
	rm -rf $(VENV)
