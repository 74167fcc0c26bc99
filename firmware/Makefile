# Builds everything C/C++ of the project. Outputs go to ../build/ (ignored by git).
#   make -C firmware native     portable core unit tests, emulator, fuzzers (host gcc/clang)
#   make -C firmware avr        the Arduino Mega 2560 image (Debian avr-gcc + Arduino core)
#   make -C firmware simavr     the simavr harness that runs the AVR image
BUILD ?= $(abspath ../build)
.PHONY: all
all: native avr simavr
include native.mk
include avr.mk
