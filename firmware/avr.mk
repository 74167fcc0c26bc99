# The Arduino Mega 2560 image (Debian avr-gcc + Debian's Arduino core) and the simavr harness.
#   make -C firmware avr                       -> $(BUILD)/avr/pentabot.elf, .hex; prints flash/RAM
#   make -C firmware avr PENTABOT_BAUD=1000000 -> $(BUILD)/avr-1000000/ (1 Mbaud UART)
#   make -C firmware simavr                    -> $(BUILD)/simavr/harness (+ the avr image)
# Included by firmware/Makefile (which sets BUILD); every variable here is prefixed AVR_ or
# SIMAVR_ so it cannot collide with native.mk.

AVR_CC      ?= avr-gcc
AVR_CXX     ?= avr-g++
AVR_AR      ?= avr-gcc-ar
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE    ?= avr-size
AVR_MCU     ?= atmega2560
AVR_F_CPU   ?= 16000000L
PENTABOT_BAUD ?= 115200

# Budgets the build must fit: flash minus the 8 KiB stk500v2 bootloader; RAM minus 2 KiB
# kept for the stack (the core's frames live on it; nothing is allocated from a heap).
AVR_FLASH_BUDGET ?= 253952
AVR_RAM_BUDGET   ?= 6144

ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
AVR_ARDUINO_CORE    := $(ARDUINO_AVR)/cores/arduino
AVR_ARDUINO_VARIANT := $(ARDUINO_AVR)/variants/mega

ifeq ($(PENTABOT_BAUD),115200)
AVR_BUILD ?= $(BUILD)/avr
else
AVR_BUILD ?= $(BUILD)/avr-$(PENTABOT_BAUD)
endif

AVR_FW_DIR := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
AVR_BUILD_ID := $(shell git -C $(AVR_FW_DIR) rev-parse --short=8 HEAD 2>/dev/null || echo 0)

AVR_COMMON := -mmcu=$(AVR_MCU) -DF_CPU=$(AVR_F_CPU) -DARDUINO=10807 -DARDUINO_AVR_MEGA2560 \
  -DARDUINO_ARCH_AVR -Os -g -ffunction-sections -fdata-sections -MMD -MP \
  -I$(AVR_ARDUINO_CORE) -I$(AVR_ARDUINO_VARIANT)
# gcc-avr 5.4's float.h lacks DECIMAL_DIG, which the Arduino core's WString.cpp needs.
AVR_ARDUINO_FLAGS := $(AVR_COMMON) -w -DDECIMAL_DIG=__DECIMAL_DIG__
# -O3 for the firmware's own code: ~5 % fewer cycles per set_duties than -O2 in simavr (bench
# avr), for ~2 KB more flash (of 248 KB).
AVR_FW_FLAGS := $(AVR_COMMON) -O3 -flto -Wall -Wextra -I$(AVR_FW_DIR)/core -I$(AVR_FW_DIR)/board \
  -DPENTABOT_BAUD=$(PENTABOT_BAUD)UL -DPENTABOT_BUILD_ID=0x$(AVR_BUILD_ID)UL
AVR_CXXSTD := -std=gnu++14 -fno-exceptions -fno-rtti -fno-threadsafe-statics
AVR_LDFLAGS := -mmcu=$(AVR_MCU) -O3 -g -flto -Wl,--gc-sections

AVR_FW_SRCS := $(sort $(wildcard $(AVR_FW_DIR)/core/*.cpp) $(wildcard $(AVR_FW_DIR)/board/*.cpp))
AVR_FW_OBJS := $(patsubst $(AVR_FW_DIR)/%.cpp,$(AVR_BUILD)/fw/%.o,$(AVR_FW_SRCS))

AVR_ARD_C   := $(sort $(wildcard $(AVR_ARDUINO_CORE)/*.c))
AVR_ARD_CPP := $(sort $(wildcard $(AVR_ARDUINO_CORE)/*.cpp))
AVR_ARD_S   := $(sort $(wildcard $(AVR_ARDUINO_CORE)/*.S))
AVR_ARD_OBJS := $(patsubst $(AVR_ARDUINO_CORE)/%,$(AVR_BUILD)/arduino/%.o,$(AVR_ARD_C) $(AVR_ARD_CPP) $(AVR_ARD_S))
AVR_ARD_LIB := $(AVR_BUILD)/libarduino.a

AVR_ELF := $(AVR_BUILD)/pentabot.elf
AVR_HEX := $(AVR_BUILD)/pentabot.hex

.PHONY: avr avr-size avr-check-tools
avr: avr-check-tools $(AVR_HEX) avr-size

avr-check-tools:
	@command -v $(AVR_CXX) >/dev/null || { echo "avr-g++ not found: install the Debian packages gcc-avr avr-libc (scripts/install-system-deps.sh)"; exit 1; }
	@test -f $(AVR_ARDUINO_CORE)/Arduino.h || { echo "Arduino core not found at $(AVR_ARDUINO_CORE): install arduino-core-avr, or pass ARDUINO_AVR=<dir of cores/ and variants/>"; exit 1; }

# Flash = .text + .data (the initial values live in flash); RAM = .data + .bss + .noinit.
# Fails the build when either is over its budget.
avr-size: $(AVR_ELF) | $(AVR_HEX)
	@$(AVR_SIZE) -A $(AVR_ELF) | awk -v fb=$(AVR_FLASH_BUDGET) -v rb=$(AVR_RAM_BUDGET) \
	  '$$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} $$1==".noinit"{n=$$2} \
	   END{f=t+d; r=d+b+n; \
	   printf "avr flash: %d bytes (%.1f%% of the %d-byte budget)\navr ram:   %d bytes (%.1f%% of the %d-byte budget; .data %d .bss %d .noinit %d)\n", \
	     f, 100*f/fb, fb, r, 100*r/rb, rb, d, b, n; \
	   if (f>fb) {print "error: flash over budget"; exit 1} \
	   if (r>rb) {print "error: RAM over budget"; exit 1}}'

$(AVR_HEX): $(AVR_ELF)
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

$(AVR_ELF): $(AVR_FW_OBJS) $(AVR_ARD_LIB)
	$(AVR_CXX) $(AVR_LDFLAGS) -o $@ $(AVR_FW_OBJS) $(AVR_ARD_LIB) -lm

# Rebuild when the flags change (a new commit changes PENTABOT_BUILD_ID, a new baud rate ...):
# the stamp file is rewritten only when its content differs.
AVR_FLAGS_STAMP := $(AVR_BUILD)/flags.txt
AVR_FLAGS_NOW := $(AVR_FW_FLAGS) $(AVR_CXXSTD)
$(shell mkdir -p $(AVR_BUILD) && (echo '$(AVR_FLAGS_NOW)' | cmp -s - $(AVR_FLAGS_STAMP) || echo '$(AVR_FLAGS_NOW)' > $(AVR_FLAGS_STAMP)))
$(AVR_FW_OBJS): $(AVR_FLAGS_STAMP)

$(AVR_BUILD)/fw/%.o: $(AVR_FW_DIR)/%.cpp
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_FW_FLAGS) $(AVR_CXXSTD) -c $< -o $@

$(AVR_ARD_LIB): $(AVR_ARD_OBJS)
	@rm -f $@
	$(AVR_AR) rcs $@ $^

$(AVR_BUILD)/arduino/%.c.o: $(AVR_ARDUINO_CORE)/%.c
	@mkdir -p $(dir $@)
	@$(AVR_CC) $(AVR_ARDUINO_FLAGS) -std=gnu11 -c $< -o $@

$(AVR_BUILD)/arduino/%.cpp.o: $(AVR_ARDUINO_CORE)/%.cpp
	@mkdir -p $(dir $@)
	@$(AVR_CXX) $(AVR_ARDUINO_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -c $< -o $@

$(AVR_BUILD)/arduino/%.S.o: $(AVR_ARDUINO_CORE)/%.S
	@mkdir -p $(dir $@)
	@$(AVR_CC) $(AVR_ARDUINO_FLAGS) -x assembler-with-cpp -c $< -o $@

-include $(AVR_FW_OBJS:.o=.d) $(AVR_ARD_OBJS:.o=.d)

# ---- simavr harness: the AVR image above, run on libsimavr with UART0 on a pty ----------
SIMAVR_BUILD := $(BUILD)/simavr
SIMAVR_HARNESS := $(SIMAVR_BUILD)/harness
SIMAVR_CFLAGS := -O2 -g -Wall -Wextra -std=gnu11 -I/usr/include/simavr
# libelf: Debian ships the runtime (libelf1) without the libelf.so dev link, so name the
# soname; libsimavr.a only needs its symbols.
SIMAVR_LIBS := -lsimavr -l:libelf.so.1 -lpthread -lm

.PHONY: simavr simavr-check-tools
simavr: avr simavr-check-tools $(SIMAVR_HARNESS)

simavr-check-tools:
	@test -f /usr/include/simavr/sim_avr.h || { echo "simavr headers not found: install the Debian packages simavr libsimavr-dev"; exit 1; }

$(SIMAVR_HARNESS): $(AVR_FW_DIR)/simavr/harness.c $(wildcard $(AVR_FW_DIR)/simavr/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(SIMAVR_CFLAGS) -o $@ $< $(SIMAVR_LIBS)
