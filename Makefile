# slipsense: every user-facing job is a target here. Each target does its own set-up.
#   make demo      the SIL demo on the default virtual bus with the committed model
#   make test      every test: C unit tests (ctest) and pytest
#   make firmware  the flash-ready STM32F405 image in build/firmware/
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

# Host build of the firmware core (tests run under ASan/UBSan) plus the POSIX SIL node.
firmware-host: setup
	@cmake -S firmware -B build/host -DCMAKE_BUILD_TYPE=Debug -DSLIPSENSE_SANITIZE=ON \
	  -DPython3_EXECUTABLE=$(abspath $(PY)) >/dev/null
	@cmake --build build/host -j $(JOBS)

# Cross build for the STM32F405: build/firmware/slipsense.{elf,bin,hex,map} and a size report.
firmware: setup
	@cmake -S firmware -B build/firmware -DCMAKE_TOOLCHAIN_FILE=$(abspath $(ARM_TOOLCHAIN)) \
	  -DCMAKE_BUILD_TYPE=MinSizeRel -DPython3_EXECUTABLE=$(abspath $(PY)) >/dev/null
	@cmake --build build/firmware -j $(JOBS)

# Flash a real board over SWD (ST-LINK); cannot run on machines without a probe.
flash: firmware
	@if command -v st-flash >/dev/null; then st-flash --reset write build/firmware/slipsense.bin 0x08000000; \
	elif command -v openocd >/dev/null; then openocd -f interface/stlink.cfg -f target/stm32f4x.cfg \
	  -c "program build/firmware/slipsense.elf verify reset exit"; \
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

lint: setup
	@$(VENV)/bin/ruff check .
	@$(VENV)/bin/mypy

clean:
	rm -rf build
