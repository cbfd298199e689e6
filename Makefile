# ncsgs: two commands from a fresh clone.
#   make demo   set everything up, then derive, verify, generate and simulate
#   make test   set everything up, then run the whole test suite
# Development: make dev (editable install), then make test-fast for a quick loop.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
SOURCES := pyproject.toml $(shell find src symbolic synthesis codegen generated runtime simulation certify bench \
             -type f \( -name '*.py' -o -name '*.c' -o -name '*.h' -o -name '*.json' \
             -o -name '*.j2' -o -name '*.md' \) 2>/dev/null)
# Debian packages the checks need (C compilers and analysers, the ARM
# cross-toolchain and QEMU); installed with apt-get when missing and root.
DEB_PKGS := gcc clang cppcheck clang-tidy valgrind gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm
DEB_CMDS := gcc clang cppcheck clang-tidy valgrind arm-none-eabi-gcc qemu-system-arm

.PHONY: all demo test test-fast dev system-deps demo-deps venv clean firmware bench tables

all: test

$(BIN)/python:
	$(PY) -m venv $(VENV)

EDITABLE := $(VENV)/.editable
# What the targets below run on: the editable install once `make dev` made one (a real
# install over it would hide every later edit), else a real one.
INSTALL = $(if $(wildcard $(EDITABLE)),$(EDITABLE),$(STAMP))

# A real (non-editable) install: what users get from `pip install .`.  --no-compile: Python
# compiles what is imported when it is first imported; compiling every installed module up
# front (SymPy, SciPy, CasADi, Dask, ...) doubled the install (40 s -> 21 s measured).
$(STAMP): $(SOURCES) | $(BIN)/python
	$(BIN)/python -m pip install -q --no-compile ".[test]"
	rm -f $(EDITABLE)
	touch $@

venv: $(STAMP)

# An editable install for development: edits under the layer folders take effect at once,
# and test, test-fast, bench and the rest keep it (make venv goes back to a real install).
dev: | $(BIN)/python
	$(BIN)/python -m pip install -q --no-compile -e ".[test]"
	rm -f $(STAMP)
	touch $(EDITABLE)

$(EDITABLE):

# $(call deb,COMMANDS,PACKAGES): install PACKAGES with apt-get when one of COMMANDS is missing
define deb
	@missing=""; for c in $(1); do command -v $$c >/dev/null 2>&1 || missing="$$missing $$c"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing Debian packages for:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(2) >/dev/null; \
	  else \
	    echo "warning: missing$$missing (apt-get install $(2)); what needs them will fail"; \
	  fi; \
	fi
endef

system-deps:
	$(call deb,$(DEB_CMDS),$(DEB_PKGS))

# make demo needs a C compiler and Python only (valgrind, the analysers, QEMU and the ARM
# toolchain stay with make test, make firmware and make bench)
demo-deps:
	$(call deb,gcc,gcc)

# Two cores at once (pytest-xdist), then the real-time tests on their own: the UDP loop runs
# against the wall clock and must not share the cores with a synthesis.
test: system-deps $(INSTALL)
	$(BIN)/pytest -q -n auto --dist loadgroup -m "not realtime"
	$(BIN)/pytest -q -m realtime

# The quick loop: everything but the slow checks (no system packages needed beyond a C compiler).
test-fast: $(INSTALL)
	$(BIN)/pytest -q -n auto --dist loadgroup -m "not slow and not realtime"
	$(BIN)/pytest -q -m "realtime and not slow"

demo: demo-deps $(INSTALL)
	$(BIN)/ncsgs derive --out build/derivation
	$(BIN)/ncsgs verify --thesis --casadi
	$(BIN)/ncsgs derive --plant pendulum --out build/derivation
	$(BIN)/ncsgs verify --plant pendulum
	$(BIN)/ncsgs verify --plant examples/plants/dc_motor_arm.toml
	$(BIN)/ncsgs generate --out build/generated
	diff -r -x __pycache__ generated build/generated && echo "generated/ is up to date"
	$(BIN)/ncsgs report --out report
	$(BIN)/ncsgs robustness --out report
	@echo "report: report/index.md, report/robustness.md"

clean:
	rm -rf build report $(VENV) *.egg-info

# The generated controller in Cortex-M4F firmware under QEMU (examples/firmware/cortex-m4).
firmware: system-deps $(INSTALL)
	$(BIN)/python examples/firmware/cortex-m4/firmware.py --out build/firmware

# Benchmarks: writes BENCHMARKS.md (ratios measured side by side, callgrind instruction counts).
bench: system-deps $(INSTALL)
	$(BIN)/ncsgs bench --out .

# Re-solve the built-in plants' synthesis tables into synthesis/tables/ (after a change of the
# solver or of what it is given), then regenerate generated/ from them.
tables: $(INSTALL)
	$(BIN)/python -m ncsgs.synthesis.store --into synthesis/tables
	$(MAKE) $(INSTALL)
	$(BIN)/ncsgs generate --out generated
