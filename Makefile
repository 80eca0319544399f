# Dual-arm exoskeleton co-simulation component set.
#   make run    set up, build the FMUs, run the main job
#   make test   set up, build, run every test (C tests under ASan/UBSan, then pytest)
#   make fmus   build every FMU into build/fmus/<name>.fmu (FMI 2.0) and
#               build/fmus/fmi3/<name>.fmu (FMI 3.0), for PLATFORMS (default linux64)
#   make dist   the same for linux64 and win64 (mingw-w64), tested under Wine (make wine-test)
#   make bench  print the benchmarks
#   make fuzz   fuzz every FMU's FMI API for FUZZ_SECONDS each (libFuzzer, ASan, UBSan)
SHELL := /bin/bash
.DEFAULT_GOAL := run

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
FMI_INC := $(VENV)/fmi-headers
BUILD := build
CC := cc
# Debian's wine64 package puts its loader here, not on PATH
WINE := /usr/lib/wine/wine64

WARN := -std=c99 -D_POSIX_C_SOURCE=200809L -Wall -Wextra -Wpedantic -Werror
FMU_CFLAGS := $(WARN) -O3 -fPIC -shared -fvisibility=hidden
SAN_CFLAGS := $(WARN) -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all
BENCH_CFLAGS := $(WARN) -O3

COMMON_DIR := fmus/common
COMMON_SRC := $(wildcard $(COMMON_DIR)/*.c)
COMMON_DEPS := $(wildcard $(COMMON_DIR)/*.c $(COMMON_DIR)/*.h $(COMMON_DIR)/fmugen/*.py) Makefile
# the generator: a package in fmus/common (python -m fmugen)
FMUGEN := PYTHONPATH=$(COMMON_DIR) $(PY) -m fmugen

# Every FMU as variant:folder: each folder with a variables.toml, and the variants its
# [variants] table names (one folder may build several), read by the generator so that the
# tables are the one list; tests/conftest.py reads it through `make -s print-variants`.
FMU_FOLDERS := $(patsubst fmus/%/variables.toml,%,$(sort $(wildcard fmus/*/variables.toml)))
FMU_VARIANTS := $(foreach f,$(FMU_FOLDERS),$(addsuffix :$(f),$(shell PYTHONPATH=$(COMMON_DIR) $(PYTHON) -m fmugen variants fmus/$(f)/variables.toml)))
variant = $(word 1,$(subst :, ,$(1)))
folder = $(word 2,$(subst :, ,$(1)))
VARIANT_NAMES := $(foreach v,$(FMU_VARIANTS),$(call variant,$(v)))
FMU_FILES := $(VARIANT_NAMES:%=$(BUILD)/fmus/%.fmu)

.PHONY: run test test-latest lock fmus win-fmus dist bench venv sysdeps sysdeps-win browserdeps ctests testlibs testfmus lint clean print-variants

# ---------------------------------------------------------------- environment
# Two Python environments from one lock (uv.lock, made by uv from pyproject.toml):
#   run   (.venv with [project.dependencies])      what `make run` needs
#   test  (the same .venv plus the `test` group)   pinocchio, libcosim, ecos, pytest, ...
# Every package, direct and transitive, is pinned with its hash; uv itself is pinned with its
# hashes in requirements/uv.txt and installed into build/uv by pip. `make lock` refreshes
# uv.lock; `make test-latest` runs the suite on the newest versions instead (.venv-latest).
DEPS ?= locked
UV_VENV := $(BUILD)/uv
UV := $(UV_VENV)/bin/uv
export UV_PYTHON_DOWNLOADS := never
export UV_PROJECT_ENVIRONMENT := $(abspath $(VENV))
UV_SYNC := $(UV) sync --python $(PYTHON)
RUN_STAMP := $(VENV)/.installed-run
TEST_STAMP := $(VENV)/.installed-test
STAMP := $(RUN_STAMP)

# apt_install PACKAGES: install the missing system packages with one apt-get as root; as any
# other user, name them and the command to run, and stop
define APT_INSTALL
	if [ "$$(id -u)" != 0 ]; then \
	  echo "make: these system packages are missing: $(1)"; \
	  echo "make: install them as root, then run make again:  sudo apt-get install -y $(1)"; \
	  exit 1; \
	fi; \
	echo "installing system packages: $(1)"; \
	apt-get update -q && apt-get install -y -q $(1)
endef

sysdeps:
	@missing=; \
	{ command -v $(CC) && command -v git; } >/dev/null || missing="$$missing build-essential git"; \
	$(PYTHON) -c 'import venv, ensurepip' 2>/dev/null || missing="$$missing python3-venv"; \
	ldconfig -p | grep -q 'libtbb.so.12 ' || missing="$$missing libtbb12"; \
	test -z "$$missing" && exit 0; missing="$${missing# }"; \
	$(call APT_INSTALL,$$missing)

# the browser the tests of `exo-cosim view` drive headless (tests/test_view_browser.py);
# the test set only: `make run` never opens a page
browserdeps:
	@missing=; \
	command -v chromium >/dev/null || missing="$$missing chromium"; \
	command -v chromedriver >/dev/null || missing="$$missing chromium-driver"; \
	test -z "$$missing" && exit 0; missing="$${missing# }"; \
	$(call APT_INSTALL,$$missing)

# mingw-w64 and Wine, for the win64 binaries (make dist)
sysdeps-win:
	@missing=; \
	command -v $(MINGW_CC) >/dev/null || missing="$$missing gcc-mingw-w64-x86-64"; \
	test -x $(WINE) || missing="$$missing wine64"; \
	test -z "$$missing" && exit 0; missing="$${missing# }"; \
	$(call APT_INSTALL,$$missing)

$(UV): requirements/uv.txt | sysdeps
	@echo "installing uv, the lock tool (requirements/uv.txt)"
	test -x $(UV_VENV)/bin/python || $(PYTHON) -m venv $(UV_VENV)
	$(UV_VENV)/bin/python -m pip install -q --disable-pip-version-check --require-hashes -r requirements/uv.txt
	touch $@

# fmpy ships the FMI headers the C builds include
define LINK_FMI_HEADERS
	ln -sfn "$$($(PY) -c 'import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), "c-code"))')" $(FMI_INC)
endef

ifeq ($(DEPS),locked)
# exact to the lock; the run set leaves the test group in place (--inexact), so that
# `make run` after `make test` does not uninstall it
$(RUN_STAMP): pyproject.toml uv.lock | $(UV)
	@echo "installing the run environment into $(VENV) from uv.lock"
	$(UV_SYNC) --locked --inexact
	$(LINK_FMI_HEADERS)
	touch $@

$(TEST_STAMP): pyproject.toml uv.lock | $(UV) browserdeps
	@echo "installing the test environment into $(VENV) from uv.lock"
	$(UV_SYNC) --locked --group test
	$(LINK_FMI_HEADERS)
	touch $@ $(RUN_STAMP)
else
# DEPS=latest: the newest versions the ranges in pyproject.toml allow, ignoring the lock
$(RUN_STAMP) $(TEST_STAMP): pyproject.toml | $(UV) browserdeps
	@echo "installing the newest versions into $(VENV), ignoring uv.lock"
	test -x $(PY) || $(UV) venv --python $(PYTHON) $(VENV)
	$(UV) pip install --python $(PY) --upgrade -e . --group test
	$(LINK_FMI_HEADERS)
	touch $(RUN_STAMP) $(TEST_STAMP)
endif

venv: $(RUN_STAMP)

# refresh uv.lock to the newest versions the ranges allow (then run make test, and commit)
lock: | $(UV)
	$(UV) lock --upgrade --python $(PYTHON)

# ---------------------------------------------------------------- FMUs
# The platforms the archives carry binaries for: linux64 (cc) and win64 (mingw-w64).
PLATFORMS ?= linux64
MINGW_CC := x86_64-w64-mingw32-gcc
# static libgcc: the DLL needs nothing beyond what Windows ships (msvcrt, kernel32)
# mingw's own C99 printf family (%zu, %lld), not msvcrt's
WIN_CFLAGS := $(WARN) -D__USE_MINGW_ANSI_STDIO=1 -O3 -shared -static-libgcc
FMI3_GLUE := $(COMMON_DIR)/fmi3/fmi3_glue.c
FMI3_DEPS := $(FMI3_GLUE) $(COMMON_DIR)/fmi3/exports.map
FMI3_LDFLAGS := -Wl,--version-script=$(COMMON_DIR)/fmi3/exports.map
# binary FMI_VERSION PLATFORM VARIANT: where that variant's library is built
binary = $(BUILD)/bin/$(if $(filter win64,$(2)),win64/)$(if $(filter 3,$(1)),fmi3/)$(3).$(if $(filter win64,$(2)),dll,so)
comma := ,
space := $(subst ,, )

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

$(BUILD)/fmus/$(1).fmu: $(foreach p,$(PLATFORMS),$(call binary,2,$(p),$(1))) $$(wildcard fmus/$(2)/resources/*)
	$(FMUGEN) package fmus/$(2)/variables.toml $(1) $(BUILD)/gen/$(1) \
	  $$(subst $$(space),$$(comma),$(foreach p,$(PLATFORMS),$(p)=$(call binary,2,$(p),$(1)))) $$@

# FMI 3.0: the same sources and the FMI 3.0 layer over the glue (fmus/common/fmi3/)
$(BUILD)/bin/fmi3/$(1).so: $(BUILD)/bin/$(1).so $(FMI3_DEPS)
	@mkdir -p $$(@D)
	$(CC) $(FMU_CFLAGS) -I$(FMI_INC) -I$(COMMON_DIR) -Ifmus/$(2) -I$(BUILD)/gen/$(1) -o $$@ \
	  $(COMMON_SRC) $(FMI3_GLUE) $$(wildcard fmus/$(2)/*.c) -lm $(FMI3_LDFLAGS)

$(BUILD)/fmus/fmi3/$(1).fmu: $(foreach p,$(PLATFORMS),$(call binary,3,$(p),$(1))) $$(wildcard fmus/$(2)/resources/*)
	$(FMUGEN) package fmus/$(2)/variables.toml $(1) $(BUILD)/gen/$(1) \
	  $$(subst $$(space),$$(comma),$(foreach p,$(PLATFORMS),$(p)=$(call binary,3,$(p),$(1)))) $$@ 3

# win64, cross-compiled with mingw-w64: the FMI 2.0 and the FMI 3.0 DLL
$(BUILD)/bin/win64/$(1).dll: $(BUILD)/bin/$(1).so | sysdeps-win
	@mkdir -p $$(@D)
	$(MINGW_CC) $(WIN_CFLAGS) -I$(FMI_INC) -I$(COMMON_DIR) -Ifmus/$(2) -I$(BUILD)/gen/$(1) -o $$@ \
	  $(COMMON_SRC) $$(wildcard fmus/$(2)/*.c) -lm

$(BUILD)/bin/win64/fmi3/$(1).dll: $(BUILD)/bin/$(1).so $(FMI3_DEPS) | sysdeps-win
	@mkdir -p $$(@D)
	$(MINGW_CC) $(WIN_CFLAGS) -I$(FMI_INC) -I$(COMMON_DIR) -Ifmus/$(2) -I$(BUILD)/gen/$(1) -o $$@ \
	  $(COMMON_SRC) $(FMI3_GLUE) $$(wildcard fmus/$(2)/*.c) -lm

$(BUILD)/ctest/$(1)_misuse: tests/c/fmi_misuse.c tests/c/misuse_checks.h $(BUILD)/gen/$(1)/model_vars.h $$(wildcard fmus/$(2)/*.c fmus/$(2)/*.h) $(COMMON_DEPS)
	@mkdir -p $$(@D)
	$(CC) $(SAN_CFLAGS) -I$(FMI_INC) -I$(COMMON_DIR) -Ifmus/$(2) -I$(BUILD)/gen/$(1) -o $$@ \
	  $$< $(COMMON_SRC) $$(wildcard fmus/$(2)/*.c) -lm

$(BUILD)/ctest/$(1)_fmi3_misuse: tests/c/fmi3_misuse.c tests/c/misuse_checks.h $(BUILD)/gen/$(1)/model_vars.h $$(wildcard fmus/$(2)/*.c fmus/$(2)/*.h) $(COMMON_DEPS) $(FMI3_DEPS)
	@mkdir -p $$(@D)
	$(CC) $(SAN_CFLAGS) -I$(FMI_INC) -I$(COMMON_DIR) -Ifmus/$(2) -I$(BUILD)/gen/$(1) -o $$@ \
	  $$< $(COMMON_SRC) $(FMI3_GLUE) $$(wildcard fmus/$(2)/*.c) -lm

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

# The HIL cycle core (hw_bridge/core: the bus cycle and its watchdogs in C), loaded through ctypes.
HILCORE := $(BUILD)/lib/libhilcore.so
HILCORE_SRC := $(wildcard hw_bridge/core/*.c)
$(HILCORE): $(HILCORE_SRC) hw_bridge/core/hilcore.h Makefile
	@mkdir -p $(@D)
	$(CC) -std=c11 -D_GNU_SOURCE -Wall -Wextra -Wpedantic -Werror -O2 -fPIC -shared -fvisibility=hidden \
	  -o $@ $(HILCORE_SRC) -lm

# A scenario as one FMU, our master over its FMUs, for PLATFORMS: make build/scenario_fmus/EX4.fmu
# (FMI 2.0) or build/scenario_fmus/fmi3/EX4.fmu (FMI 3.0; both over the FMI 2.0 FMUs)
SYSTEM_FMU_SRC := $(wildcard orchestrator/cosim/native/system/*) orchestrator/cosim/native/stepper.c \
  orchestrator/cosim/fmu_export.py
$(BUILD)/scenario_fmus/%.fmu: $(FMU_FILES) $(SYSTEM_FMU_SRC) $(COMMON_DEPS)
	$(PY) -m orchestrator export-fmu $* $@ --platforms $(PLATFORMS)
$(BUILD)/scenario_fmus/fmi3/%.fmu: $(FMU_FILES) $(SYSTEM_FMU_SRC) $(COMMON_DEPS) $(FMI3_DEPS)
	$(PY) -m orchestrator export-fmu $* $@ --fmi-version 3 --platforms $(PLATFORMS)

# FMUs this project's generator did not make, for the tests of names from a model
# description (tests/test_third_party_fmus.py): a hand-written C FMU with Modelica-style
# names, packaged with its hand-written modelDescription.xml, and a pythonfmu export
TEST_FMUS := $(BUILD)/testfmus/modelica_filter.fmu $(BUILD)/testfmus/assist_gain.fmu
$(BUILD)/testfmus/modelica_filter.fmu: tests/fmus/modelica_filter/filter.c tests/fmus/modelica_filter/modelDescription.xml Makefile | $(STAMP)
	rm -rf $(BUILD)/testfmus/modelica_filter && mkdir -p $(BUILD)/testfmus/modelica_filter/binaries/linux64
	$(CC) $(WARN) -O2 -fPIC -shared -I$(FMI_INC) -o $(BUILD)/testfmus/modelica_filter/binaries/linux64/modelica_filter.so $< -lm
	cp tests/fmus/modelica_filter/modelDescription.xml $(BUILD)/testfmus/modelica_filter/
	cd $(BUILD)/testfmus/modelica_filter && $(abspath $(PY)) -m zipfile -c ../modelica_filter.fmu modelDescription.xml binaries
$(BUILD)/testfmus/assist_gain.fmu: tests/fmus/assist_gain/assist_gain.py Makefile | $(TEST_STAMP)
	@mkdir -p $(@D)
	$(PY) -m pythonfmu build -f $< -d $(@D)
testfmus: $(TEST_FMUS)

FMU3_FILES := $(VARIANT_NAMES:%=$(BUILD)/fmus/fmi3/%.fmu)
fmus: $(FMU_FILES) $(FMU3_FILES) $(STEPPER) $(HILCORE)

# the multi-platform archives, their Windows binaries checked under Wine
dist:
	$(MAKE) fmus wine-test PLATFORMS="linux64 win64"

# tests/c/fmu_driver.c twice: natively for the .so, with mingw-w64 for the DLL under Wine,
# in a Wine prefix of its own under build/ (silent; no Mono or Gecko: nothing is downloaded)
# The prefix lives outside the source tree: its dosdevices/z: links to /, and setuptools'
# file list (the editable install's egg_info) follows links, so a prefix under build/ made
# every later `uv sync` walk the whole file system
WINE_PREFIX ?= $(or $(XDG_CACHE_HOME),$(HOME)/.cache)/exo-cosim/wine-prefix
export EXO_COSIM_WINEPREFIX := $(WINE_PREFIX)
WINE_ENV := WINEPREFIX=$(WINE_PREFIX) WINEARCH=win64 WINEDEBUG=-all \
  WINEDLLOVERRIDES="mscoree,mshtml=" DISPLAY=
$(BUILD)/wine/fmu_driver: tests/c/fmu_driver.c | $(STAMP)
	@mkdir -p $(@D)
	$(CC) $(WARN) -O2 -I$(FMI_INC) -o $@ $< -ldl -lm
$(BUILD)/wine/fmu_driver.exe: tests/c/fmu_driver.c | $(STAMP) sysdeps-win
	@mkdir -p $(@D)
	$(MINGW_CC) $(WARN) -D__USE_MINGW_ANSI_STDIO=1 -O2 -static-libgcc -I$(FMI_INC) -o $@ $<
$(WINE_PREFIX)/system.reg: | sysdeps-win
	@mkdir -p $(dir $(WINE_PREFIX))
	$(WINE_ENV) timeout 300 $(WINE) wineboot --init
# `make test` ships and checks the Windows binaries as well: the archives get them, and the
# suite's tests/test_wine.py runs them under Wine against the linux64 ones
.PHONY: win-fmus
win-fmus: $(BUILD)/wine/fmu_driver $(BUILD)/wine/fmu_driver.exe $(WINE_PREFIX)/system.reg
	$(MAKE) fmus PLATFORMS="linux64 win64"
.PHONY: wine-test
wine-test: $(TEST_STAMP) fmus $(BUILD)/wine/fmu_driver $(BUILD)/wine/fmu_driver.exe $(WINE_PREFIX)/system.reg
	$(TEST_ENV) $(PY) -m pytest -q -rs tests/test_wine.py
ctests: $(VARIANT_NAMES:%=$(BUILD)/ctest/%_misuse) $(VARIANT_NAMES:%=$(BUILD)/ctest/%_fmi3_misuse)
testlibs: $(ARM_VARIANTS:%=$(BUILD)/testlib/%_chain.so)

# one variant:folder a line, for tests/conftest.py
print-variants:
	@printf '%s\n' $(FMU_VARIANTS)

# docs/ports.md's port tables, rendered from every variant's variables.toml between their
# markers (fmugen/ports_doc.py); tests/test_docs.py fails while they are stale
.PHONY: ports-doc
ports-doc: | $(STAMP)
	$(FMUGEN) ports-doc docs/ports.md

# docs/scenario.schema.json, the scenario file's JSON Schema, written from the engine's
# fields (orchestrator/cosim/scenario.py: file_schema); tests/test_scenario_schema.py fails
# while it is stale
.PHONY: scenario-schema
scenario-schema: | $(STAMP)
	$(PY) -m orchestrator schema docs/scenario.schema.json

# ---------------------------------------------------------------- jobs
lint: | $(STAMP)
	$(PY) tools/lint.py

# a build folder other than build/ (make test-latest) is handed to the tests and the engine
ifneq ($(BUILD),build)
TEST_ENV := EXO_COSIM_BUILD_DIR=$(abspath $(BUILD)) EXO_COSIM_FMU_DIR=$(abspath $(BUILD))/fmus \
  EXO_COSIM_LIB_DIR=$(abspath $(BUILD))/lib
endif

# the machine's floor for the 1 kHz HIL cycle, run by bench/bench_hil.py and tests/test_bench_bare_loop.py
BARE_LOOP := $(BUILD)/bench/bare_loop
$(BARE_LOOP): bench/bare_loop.c Makefile
	@mkdir -p $(@D)
	$(CC) $(BENCH_CFLAGS) -o $@ $<

# win-fmus builds the FMUs (every platform's binaries in each archive): `fmus` before it would
# pack every archive twice
test: $(TEST_STAMP) lint win-fmus ctests testlibs testfmus fuzz-smoke $(BARE_LOOP)
	$(TEST_ENV) $(PY) -m pytest -q -rs tests

run: fmus
	$(PY) -m orchestrator reproduce --out results/reproduce
	@echo "open results/reproduce/report.md"

BENCH_VARIANTS := $(foreach v,$(FMU_VARIANTS),$(if $(wildcard bench/bench_$(call folder,$(v)).c),$(call variant,$(v))))
bench: fmus $(BENCH_VARIANTS:%=$(BUILD)/bench/%_bench) $(BARE_LOOP)
	@for v in $(BENCH_VARIANTS); do $(BUILD)/bench/$${v}_bench; done
	$(PY) bench/bench_cosim.py
	$(PY) bench/bench_hil.py
	$(PY) bench/bench_sweep.py
	$(PY) bench/bench_output.py

# the suite on the newest versions of every dependency, in its own environment and build
# folder (not part of CI's default path): drift shows here before a user meets it
test-latest:
	$(MAKE) test DEPS=latest VENV=.venv-latest BUILD=build-latest

clean:
	rm -rf $(BUILD)

# Mutation testing, not part of `make test`: each mutant of tools/mutants.py applied alone in
# a scratch copy of the tree, rebuilt there against this .venv, and its tests run (those that
# pass unmutated; a kill by a timing-sensitive test only if it fails on reruns too); prints
# killed / survived per mutant and the run time.
.PHONY: mutants
mutants: fmus testlibs
	$(PY) tools/mutants.py

# Mutation testing of the Python modules that decide safety or a paper's number, not part of
# `make test`: cosmic-ray's mutants in a scratch copy of the tree, each run against the tests
# that covered its line in a baseline that must pass (tools/mutation.toml: the modules, their
# tests, their time budgets); prints the score per module and every survivor.
# MUTATION_ARGS passes options on: MUTATION_ARGS='-k sim/drive', '--survivors', '--report'.
MUTATION_STAMP := $(VENV)/.installed-mutation
$(MUTATION_STAMP): pyproject.toml uv.lock $(TEST_STAMP) | $(UV)
	@echo "adding the mutation group (cosmic-ray, pytest-cov) to $(VENV) from uv.lock"
	$(UV_SYNC) --locked --group test --group mutation
	touch $@

.PHONY: mutation
mutation: $(MUTATION_STAMP) fmus testlibs
	$(PY) tools/mutation.py $(MUTATION_ARGS)

# ---------------------------------------------------------------- fuzzing
# libFuzzer over random FMI call sequences, values and mutated FMU states
# (tests/c/fuzz_fmi.c), one binary per variant under ASan and UBSan. `make fuzz` runs each
# FMU for FUZZ_SECONDS, keeping its corpus in build/fuzz/corpus/<variant>; a finding lands
# in build/fuzz/artifacts/ (keep its reproducer in tests/fuzz/corpus/<variant>/).
# `make fuzz-smoke`, part of `make test`, replays tests/fuzz/corpus/<variant>/ and fuzzes
# each FMU for FUZZ_SMOKE_SECONDS. Both print the executions per FMU.
FUZZ_CC := clang
FUZZ_CFLAGS := $(WARN) -O1 -g -fno-omit-frame-pointer -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all
FUZZ_SECONDS ?= 60
FUZZ_SMOKE_SECONDS ?= 3
FUZZ_RUN_FLAGS := -timeout=20 -rss_limit_mb=2048 -max_len=4096 -print_final_stats=1
# each variant through FMI 2.0 (fuzz_fmi.c) and through FMI 3.0 (fuzz_fmi3.c, <variant>_fmi3)
FUZZ_TARGETS := $(VARIANT_NAMES) $(VARIANT_NAMES:%=%_fmi3)
FUZZ_BINS := $(FUZZ_TARGETS:%=$(BUILD)/fuzz/%_fuzz)

.PHONY: fuzz fuzz-smoke fuzzdeps
fuzzdeps:
	@mkdir -p $(BUILD)/fuzz
	@printf 'int LLVMFuzzerTestOneInput(const unsigned char *d, unsigned long n) { (void)d; (void)n; return 0; }\n' \
	  > $(BUILD)/fuzz/probe.c
	@$(FUZZ_CC) -fsanitize=fuzzer,address,undefined -o $(BUILD)/fuzz/probe $(BUILD)/fuzz/probe.c 2>/dev/null || \
	  { $(call APT_INSTALL,clang libclang-rt-dev); }

define FUZZ_RULES
$(BUILD)/fuzz/$(1)_fuzz: tests/c/fuzz_fmi.c tests/c/fuzz_input.h $(BUILD)/gen/$(1)/model_vars.h $$(wildcard fmus/$(2)/*.c fmus/$(2)/*.h) $(COMMON_DEPS) | fuzzdeps
	@mkdir -p $$(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -I$(FMI_INC) -I$(COMMON_DIR) -Ifmus/$(2) -I$(BUILD)/gen/$(1) -o $$@ \
	  $$< $(COMMON_SRC) $$(wildcard fmus/$(2)/*.c) -lm

$(BUILD)/fuzz/$(1)_fmi3_fuzz: tests/c/fuzz_fmi3.c tests/c/fuzz_input.h $(BUILD)/gen/$(1)/model_vars.h $$(wildcard fmus/$(2)/*.c fmus/$(2)/*.h) $(COMMON_DEPS) $(FMI3_DEPS) | fuzzdeps
	@mkdir -p $$(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -I$(FMI_INC) -I$(COMMON_DIR) -Ifmus/$(2) -I$(BUILD)/gen/$(1) -o $$@ \
	  $$< $(COMMON_SRC) $(FMI3_GLUE) $$(wildcard fmus/$(2)/*.c) -lm
endef
$(foreach v,$(FMU_VARIANTS),$(eval $(call FUZZ_RULES,$(call variant,$(v)),$(call folder,$(v)))))

# run_fuzz MODE SECONDS EXTRA: each variant's binary on its corpora; one line per FMU
define RUN_FUZZ
	@mkdir -p $(BUILD)/fuzz/artifacts; failed=; start=$$(date +%s); \
	for v in $(FUZZ_TARGETS); do \
	  work=$(BUILD)/fuzz/$(1)/$$v; $(if $(filter smoke,$(1)),rm -rf $$work;) mkdir -p $$work tests/fuzz/corpus/$$v; \
	  $(BUILD)/fuzz/$${v}_fuzz $(FUZZ_RUN_FLAGS) $(3) -max_total_time=$(2) -artifact_prefix=$(BUILD)/fuzz/artifacts/$$v- \
	    $$work tests/fuzz/corpus/$$v > $(BUILD)/fuzz/$(1)-$$v.log 2>&1 || failed="$$failed $$v"; \
	  printf 'fuzz %-6s %-20s %10s executions in %3s s (%s exec/s), %s corpus inputs replayed\n' $(1) $$v \
	    "$$(sed -n 's/^stat::number_of_executed_units: *//p' $(BUILD)/fuzz/$(1)-$$v.log)" \
	    "$$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' $(BUILD)/fuzz/$(1)-$$v.log)" \
	    "$$(sed -n 's/^stat::average_exec_per_sec: *//p' $(BUILD)/fuzz/$(1)-$$v.log)" \
	    "$$(ls tests/fuzz/corpus/$$v | wc -l)"; \
	done; \
	echo "fuzz $(1): $$(( $$(date +%s) - start )) s"; \
	for v in $$failed; do echo "fuzz $(1): $$v FAILED, see $(BUILD)/fuzz/$(1)-$$v.log:"; tail -40 $(BUILD)/fuzz/$(1)-$$v.log; done; \
	test -z "$$failed"
endef

fuzz: $(FUZZ_BINS)
	$(call RUN_FUZZ,long,$(FUZZ_SECONDS),)

fuzz-smoke: $(FUZZ_BINS)
	$(call RUN_FUZZ,smoke,$(FUZZ_SMOKE_SECONDS),-seed=1)
