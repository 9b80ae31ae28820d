# slipsense: every user-facing job is a target here. Each target does its own set-up.
#   make demo      the SIL demo on the default virtual bus with the committed model
#   make test      every test: lint (ruff, mypy, clang-format), C unit tests (ctest), pytest
#   make firmware  the flash-ready STM32F405 image in build/firmware/ (MODEL=DIR: your model's)
#   make fuzz      each libFuzzer harness for FUZZ_SECONDS (default 60) seconds
SHELL := /bin/bash
MAKEFLAGS += --no-print-directory
VENV  := .venv
PY    := $(VENV)/bin/python
SLIPSENSE := $(VENV)/bin/slipsense
JOBS  ?= $(shell nproc)
ARM_TOOLCHAIN := firmware/cmake/arm-none-eabi.cmake

.PHONY: setup test test-c test-py firmware firmware-host flash demo bench fuzz lint clean help

help:
	@sed -n 's/^#   //p' Makefile

setup:
	@scripts/setup.sh

# MODEL=DIR (a folder from `slipsense build-model --out DIR`) builds the node, ss_infer and the
# flash image with that model, into DIR/build/host and DIR/build/firmware; without it, the
# committed default and everything else (tests, tools) into build/.
MODEL ?=
ifeq ($(strip $(MODEL)),)
HOST_BUILD := build/host
FW_BUILD   := build/firmware
HOST_TARGETS :=
FW_TARGETS :=
else
MODEL_DIR  := $(abspath $(MODEL))
HOST_BUILD := $(MODEL_DIR)/build/host
FW_BUILD   := $(MODEL_DIR)/build/firmware
HOST_TARGETS := --target slipsense_node ss_infer
FW_TARGETS := --target slipsense slipsense_size
endif

# Host build of the firmware core (tests run under ASan/UBSan) plus the POSIX SIL node.
firmware-host: setup
	@cmake -S firmware -B $(HOST_BUILD) -DCMAKE_BUILD_TYPE=Debug -DSLIPSENSE_SANITIZE=ON \
	  -DSLIPSENSE_MODEL_DIR=$(MODEL_DIR) -DPython3_EXECUTABLE=$(abspath $(PY)) >/dev/null
	@cmake --build $(HOST_BUILD) -j $(JOBS) $(HOST_TARGETS)

# Cross build for the STM32F405: build/firmware/slipsense.{elf,bin,hex,map} and a size report
# (naming the linked model and its robot).
firmware: setup
	@cmake -S firmware -B $(FW_BUILD) -DCMAKE_TOOLCHAIN_FILE=$(abspath $(ARM_TOOLCHAIN)) \
	  -DCMAKE_BUILD_TYPE=MinSizeRel -DSLIPSENSE_MODEL_DIR=$(MODEL_DIR) \
	  -DPython3_EXECUTABLE=$(abspath $(PY)) >/dev/null
	@cmake --build $(FW_BUILD) -j $(JOBS) $(FW_TARGETS)

# Flash a real board over SWD (ST-LINK); cannot run on machines without a probe.
flash: firmware
	@if command -v st-flash >/dev/null; then st-flash --reset write $(FW_BUILD)/slipsense.bin 0x08000000; \
	elif command -v openocd >/dev/null; then openocd -f interface/stlink.cfg -f target/stm32f4x.cfg \
	  -c "program $(FW_BUILD)/slipsense.elf verify reset exit"; \
	else echo "flash: install stlink-tools or openocd (see docs/firmware.md)"; exit 1; fi

test-c: firmware-host
	@ctest --test-dir build/host --output-on-failure -j $(JOBS)

test-py: setup firmware-host firmware
	@$(VENV)/bin/pytest -q

test: lint test-c test-py

# The SIL node + the SLIP robot + a recorder on the default bus (vcan0, else udp_multicast
# on its default group at a port of the run's own, so two demos at once never meet):
# 100 strides from x' = 1.6, y = 1.3; summary on stdout, bus log and figure in build/demo/.
demo: setup firmware-host
	@$(SLIPSENSE) sil --record build/demo/demo.log --plot build/demo/demo.png \
	  --json build/demo/summary.json

bench: setup firmware-host firmware
	@$(PY) -m bench

# libFuzzer harnesses (firmware/fuzz/, clang + ASan/UBSan): each runs FUZZ_SECONDS, one process.
FUZZ_SECONDS ?= 60
fuzz: setup
	@FUZZ_SECONDS=$(FUZZ_SECONDS) firmware/fuzz/run.sh

# Hand-written C (firmware/gen and firmware/models are generated): the style of .clang-format.
C_SOURCES = $(shell git ls-files 'firmware/*.c' 'firmware/*.h' | grep -v -e '^firmware/gen/' -e '^firmware/models/')

lint: setup
	@$(VENV)/bin/ruff check .
	@$(VENV)/bin/mypy
	@clang-format --dry-run --Werror $(C_SOURCES)

clean:
	rm -rf build
