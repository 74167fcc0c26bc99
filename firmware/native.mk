# Native (PC) builds of the portable core: unit tests, the emulator, the libFuzzer harness, the codec bench.
#   make -C firmware native        -> $(BUILD)/native/{test-core,pentabot-emulator,fuzz-core,bench-codec,frame-dump}
#   make -C firmware native-test   -> builds and runs the unit tests
#   make -C firmware fuzz FUZZ_SECONDS=600   -> a longer libFuzzer run (corpus in $(BUILD)/native/fuzz-corpus)
# Included by firmware/Makefile (which sets BUILD); every variable here is prefixed NATIVE_.

NATIVE_CXX      ?= g++
NATIVE_CLANGXX  ?= clang++
NATIVE_PYTHON   ?= python3
NATIVE_DIR      := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
NATIVE_OUT      := $(BUILD)/native
NATIVE_BUILD_ID := $(shell git -C $(NATIVE_DIR) rev-parse --short=8 HEAD 2>/dev/null || echo 0)

NATIVE_WARN     := -Wall -Wextra -Werror -Wno-error=unused-parameter
NATIVE_STD      := -std=c++17
NATIVE_DEFS     := -DPENTABOT_BUILD_ID=0x$(NATIVE_BUILD_ID)UL
NATIVE_CORE_SRCS := $(NATIVE_DIR)/core/core.cpp $(NATIVE_DIR)/core/frame.cpp
NATIVE_CORE_HDRS := $(wildcard $(NATIVE_DIR)/core/*.h) $(wildcard $(NATIVE_DIR)/tests/*.h)
NATIVE_GOLDEN_JSON := $(NATIVE_DIR)/../protocol/golden.json
NATIVE_GOLDEN_INC  := $(NATIVE_OUT)/golden_frames.inc

NATIVE_TEST     := $(NATIVE_OUT)/test-core
NATIVE_EMU      := $(NATIVE_OUT)/pentabot-emulator
NATIVE_FUZZ     := $(NATIVE_OUT)/fuzz-core
NATIVE_BENCH    := $(NATIVE_OUT)/bench-codec
NATIVE_DUMP     := $(NATIVE_OUT)/frame-dump
FUZZ_SECONDS    ?= 600

.PHONY: native native-test fuzz
native: $(NATIVE_TEST) $(NATIVE_EMU) $(NATIVE_FUZZ) $(NATIVE_BENCH) $(NATIVE_DUMP)

native-test: $(NATIVE_TEST)
	$(NATIVE_TEST)

fuzz: $(NATIVE_FUZZ)
	mkdir -p $(NATIVE_OUT)/fuzz-corpus
	$(NATIVE_FUZZ) -max_total_time=$(FUZZ_SECONDS) -max_len=512 $(NATIVE_OUT)/fuzz-corpus

$(NATIVE_GOLDEN_INC): $(NATIVE_GOLDEN_JSON) $(NATIVE_DIR)/tests/golden_to_inc.py
	@mkdir -p $(NATIVE_OUT)
	$(NATIVE_PYTHON) $(NATIVE_DIR)/tests/golden_to_inc.py $< $@

# Sanitizers on the unit tests: an out-of-bounds access fails the test, not just a wrong value.
# The source lies where `pio test -e native` looks for it (platformio.ini test_dir).
NATIVE_TEST_SRC := $(NATIVE_DIR)/tests/unit/test_core/test_core.cpp
$(NATIVE_TEST): $(NATIVE_TEST_SRC) $(NATIVE_CORE_SRCS) $(NATIVE_CORE_HDRS) $(NATIVE_GOLDEN_INC)
	@mkdir -p $(NATIVE_OUT)
	$(NATIVE_CXX) $(NATIVE_STD) $(NATIVE_WARN) $(NATIVE_DEFS) -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all \
	  -I$(NATIVE_OUT) -I$(NATIVE_DIR)/core -I$(NATIVE_DIR)/tests -o $@ $(NATIVE_TEST_SRC) $(NATIVE_CORE_SRCS)

$(NATIVE_EMU): $(wildcard $(NATIVE_DIR)/emulator/*.cpp) $(wildcard $(NATIVE_DIR)/emulator/*.h) $(NATIVE_CORE_SRCS) $(NATIVE_CORE_HDRS)
	@mkdir -p $(NATIVE_OUT)
	$(NATIVE_CXX) $(NATIVE_STD) $(NATIVE_WARN) $(NATIVE_DEFS) -O2 -g -o $@ $(wildcard $(NATIVE_DIR)/emulator/*.cpp) $(NATIVE_CORE_SRCS)

$(NATIVE_FUZZ): $(NATIVE_DIR)/fuzz/fuzz_core.cpp $(NATIVE_CORE_SRCS) $(NATIVE_CORE_HDRS)
	@mkdir -p $(NATIVE_OUT)
	$(NATIVE_CLANGXX) $(NATIVE_STD) $(NATIVE_DEFS) -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
	  -o $@ $(NATIVE_DIR)/fuzz/fuzz_core.cpp $(NATIVE_CORE_SRCS)

$(NATIVE_BENCH): $(NATIVE_DIR)/tests/bench_codec.cpp $(NATIVE_CORE_SRCS) $(NATIVE_CORE_HDRS)
	@mkdir -p $(NATIVE_OUT)
	$(NATIVE_CXX) $(NATIVE_STD) $(NATIVE_WARN) $(NATIVE_DEFS) -O2 -o $@ $(NATIVE_DIR)/tests/bench_codec.cpp $(NATIVE_CORE_SRCS)

$(NATIVE_DUMP): $(NATIVE_DIR)/tests/frame_dump.cpp $(NATIVE_CORE_SRCS) $(NATIVE_CORE_HDRS)
	@mkdir -p $(NATIVE_OUT)
	$(NATIVE_CXX) $(NATIVE_STD) $(NATIVE_WARN) $(NATIVE_DEFS) -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all \
	  -o $@ $(NATIVE_DIR)/tests/frame_dump.cpp $(NATIVE_DIR)/core/frame.cpp
