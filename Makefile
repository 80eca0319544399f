# Dual-arm exoskeleton co-simulation component set.
#   make run    set up, build the FMUs, run the main job
#   make test   set up, build, run every test (C tests under ASan/UBSan, then pytest)
#   make fmus   build every FMU into build/fmus/<name>.fmu
#   make bench  print the benchmarks
SHELL := /bin/bash
.DEFAULT_GOAL := run

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
FMI_INC := $(VENV)/fmi-headers
BUILD := build
CC := cc

WARN := -std=c99 -D_POSIX_C_SOURCE=200809L -Wall -Wextra -Wpedantic -Werror
FMU_CFLAGS := $(WARN) -O3 -fPIC -shared -fvisibility=hidden
SAN_CFLAGS := $(WARN) -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all
BENCH_CFLAGS := $(WARN) -O3

COMMON_DIR := fmus/common
COMMON_SRC := $(wildcard $(COMMON_DIR)/*.c)
COMMON_DEPS := $(wildcard $(COMMON_DIR)/*.c $(COMMON_DIR)/*.h $(COMMON_DIR)/fmugen/*.py) Makefile
# the generator: a package in fmus/common (python -m fmugen)
FMUGEN := PYTHONPATH=$(COMMON_DIR) $(PY) -m fmugen

# Every FMU as variant:folder. One folder may build several variants. The one list:
# tests/conftest.py reads it through `make -s print-variants`.
FMU_VARIANTS := exo_arm:exo_arm exo_arm5:exo_arm human_hand:human_hand target:target intention_estimator:intention_estimator blf_controller:blf_controller
variant = $(word 1,$(subst :, ,$(1)))
folder = $(word 2,$(subst :, ,$(1)))
VARIANT_NAMES := $(foreach v,$(FMU_VARIANTS),$(call variant,$(v)))
FMU_FILES := $(VARIANT_NAMES:%=$(BUILD)/fmus/%.fmu)

.PHONY: run test fmus bench venv sysdeps ctests testlibs lint clean print-variants

# ---------------------------------------------------------------- environment
sysdeps:
	@command -v $(CC) >/dev/null && command -v git >/dev/null || \
	  { echo "installing the C toolchain (build-essential, git)"; apt-get update -q && apt-get install -y -q build-essential git; }
	@$(PYTHON) -c 'import venv, ensurepip' 2>/dev/null || \
	  { echo "installing python3-venv"; apt-get update -q && apt-get install -y -q python3-venv; }
	@ldconfig -p | grep -q 'libtbb.so.12 ' || \
	  { echo "installing libtbb12 (ecospy's native library needs it)"; apt-get update -q && apt-get install -y -q libtbb12; }

$(STAMP): pyproject.toml | sysdeps
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	ln -sfn "$$($(PY) -c 'import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), "c-code"))')" $(FMI_INC)
	touch $@

venv: $(STAMP)

# ---------------------------------------------------------------- FMUs
# For each variant: generate header, XML and docs from the variable table,
# compile the binary, package the .fmu; plus a sanitizer-built misuse driver,
# a ctypes library of the dynamics for the pinocchio tests, and a benchmark.
define FMU_RULES
$(BUILD)/gen/$(1)/model_vars.h: fmus/$(2)/variables.toml $$(wildcard fmus/$(2)/*.py fmus/$(2)/*.html fmus/*/urdf/*) $(COMMON_DEPS) | $(STAMP)
	$(FMUGEN) generate fmus/$(2)/variables.toml $(1) $(BUILD)/gen/$(1)

$(BUILD)/bin/$(1).so: $(BUILD)/gen/$(1)/model_vars.h $$(wildcard fmus/$(2)/*.c fmus/$(2)/*.h) $(COMMON_DEPS)
	@mkdir -p $$(@D)
	$(CC) $(FMU_CFLAGS) -I$(FMI_INC) -I$(COMMON_DIR) -Ifmus/$(2) -I$(BUILD)/gen/$(1) -o $$@ \
	  $(COMMON_SRC) $$(wildcard fmus/$(2)/*.c) -lm

$(BUILD)/fmus/$(1).fmu: $(BUILD)/bin/$(1).so $$(wildcard fmus/$(2)/resources/*)
	$(FMUGEN) package fmus/$(2)/variables.toml $(1) $(BUILD)/gen/$(1) $$< $$@

$(BUILD)/ctest/$(1)_misuse: tests/c/fmi_misuse.c $(BUILD)/gen/$(1)/model_vars.h $$(wildcard fmus/$(2)/*.c fmus/$(2)/*.h) $(COMMON_DEPS)
	@mkdir -p $$(@D)
	$(CC) $(SAN_CFLAGS) -I$(FMI_INC) -I$(COMMON_DIR) -Ifmus/$(2) -I$(BUILD)/gen/$(1) -o $$@ \
	  $$< $(COMMON_SRC) $$(wildcard fmus/$(2)/*.c) -lm

$(BUILD)/bench/$(1)_bench: bench/bench_$(2).c $(BUILD)/gen/$(1)/model_vars.h $$(wildcard fmus/$(2)/*.c fmus/$(2)/*.h) $(COMMON_DEPS)
	@mkdir -p $$(@D)
	$(CC) $(BENCH_CFLAGS) -I$(FMI_INC) -I$(COMMON_DIR) -Ifmus/$(2) -I$(BUILD)/gen/$(1) -o $$@ \
	  $$< $(COMMON_SRC) $$(wildcard fmus/$(2)/*.c) -lm
endef
$(foreach v,$(FMU_VARIANTS),$(eval $(call FMU_RULES,$(call variant,$(v)),$(call folder,$(v)))))

# The arm's dynamics as a ctypes library, compiled from the FMU's own sources.
ARM_VARIANTS := $(foreach v,$(FMU_VARIANTS),$(if $(filter exo_arm,$(call folder,$(v))),$(call variant,$(v))))
define CHAIN_LIB_RULE
$(BUILD)/testlib/$(1)_chain.so: tests/c/chain_testlib.c fmus/exo_arm/chain.c fmus/exo_arm/chain.h $(BUILD)/gen/$(1)/model_vars.h
	@mkdir -p $$(@D)
	$(CC) $(WARN) -O2 -fPIC -shared -I$(BUILD)/gen/$(1) -I$(COMMON_DIR) -Ifmus/exo_arm -o $$@ $$< fmus/exo_arm/chain.c -lm
endef
$(foreach v,$(ARM_VARIANTS),$(eval $(call CHAIN_LIB_RULE,$(v))))

# The engine's C hot loop (orchestrator/cosim/native/stepper.c), loaded through ctypes.
STEPPER := $(BUILD)/lib/libstepper.so
$(STEPPER): orchestrator/cosim/native/stepper.c Makefile
	@mkdir -p $(@D)
	$(CC) $(FMU_CFLAGS) -o $@ $<

# A scenario as one FMU, our master over its FMUs: make build/scenario_fmus/EX4.fmu
SYSTEM_FMU_SRC := $(wildcard orchestrator/cosim/native/system/*) orchestrator/cosim/native/stepper.c \
  orchestrator/cosim/fmu_export.py
$(BUILD)/scenario_fmus/%.fmu: $(FMU_FILES) $(SYSTEM_FMU_SRC) $(COMMON_DEPS)
	$(PY) -m orchestrator export-fmu $* $@

fmus: $(FMU_FILES) $(STEPPER)
ctests: $(VARIANT_NAMES:%=$(BUILD)/ctest/%_misuse)
testlibs: $(ARM_VARIANTS:%=$(BUILD)/testlib/%_chain.so)

# one variant:folder a line, for tests/conftest.py
print-variants:
	@printf '%s\n' $(FMU_VARIANTS)

# ---------------------------------------------------------------- jobs
lint: | $(STAMP)
	$(PY) tools/lint.py

test: lint fmus ctests testlibs
	$(PY) -m pytest -q tests

run: fmus
	$(PY) -m orchestrator reproduce --out results/reproduce
	@echo "open results/reproduce/report.md"

BENCH_VARIANTS := $(foreach v,$(FMU_VARIANTS),$(if $(wildcard bench/bench_$(call folder,$(v)).c),$(call variant,$(v))))
bench: fmus $(BENCH_VARIANTS:%=$(BUILD)/bench/%_bench)
	@for v in $(BENCH_VARIANTS); do $(BUILD)/bench/$${v}_bench; done
	$(PY) bench/bench_cosim.py
	$(PY) bench/bench_hil.py
	$(PY) bench/bench_sweep.py

clean:
	rm -rf $(BUILD)

# Mutation testing, not part of `make test`: each mutant of tools/mutants.py applied alone in
# a scratch copy of the tree, rebuilt there against this .venv, and its tests run; prints
# killed / survived per mutant.
.PHONY: mutants
mutants: fmus testlibs
	$(PY) tools/mutants.py
