# IBIS firmware: build for the Arduino Uno (ATmega328P, 16 MHz) with avr-gcc and the Debian Arduino
# core, plus the host tools the tests use. Everything lands in firmware/build/ (git-ignored).
#
#   make              ibis.elf / ibis.hex for the Uno, and the flash/RAM report
#   make flash PORT=/dev/ttyACM0     upload with avrdude through the Uno's bootloader
#   make host         firmware/build/host/ibis_host  (kinematics vectors, codec checks; g++)
#   make sim          firmware/build/sim/ibis_sim    (simavr runner; needs libsimavr-dev)

HERE        := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
BUILD       ?= $(abspath $(HERE)/../build)
SKETCH      := $(HERE)/ibis
ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR    := $(ARDUINO_DIR)/cores/arduino
VARIANT_DIR := $(ARDUINO_DIR)/variants/standard
PORT        ?= /dev/ttyACM0

MCU   := atmega328p
F_CPU := 16000000L
AVR_CC  := avr-gcc
AVR_CXX := avr-g++
AVR_AR  := avr-ar
AVR_OBJCOPY := avr-objcopy
AVR_SIZE := avr-size

# Flags as the Arduino IDE's platform.txt, without LTO. The Debian core's WString.cpp needs
# __STDC_VERSION__ under avr-gcc 5.4's C++ mode.
AVR_DEFS  := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10819 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR
AVR_INC   := -I$(CORE_DIR) -I$(VARIANT_DIR) -I$(SKETCH)
EXTRA_DEFS ?=
AVR_COMMON := -Os -g -Wall -ffunction-sections -fdata-sections $(AVR_DEFS) $(EXTRA_DEFS) $(AVR_INC)
AVR_CFLAGS := $(AVR_COMMON) -std=gnu11
AVR_CXXFLAGS := $(AVR_COMMON) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -fno-rtti \
                -D__STDC_VERSION__=199901L
AVR_LDFLAGS := -mmcu=$(MCU) -Os -Wl,--gc-sections

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CXX := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(BUILD)/avr/core/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S))

SKETCH_CXX := kinematics.cpp frame.cpp controller.cpp servo_pulse.cpp servo_timer1.cpp
SKETCH_HDR := $(wildcard $(SKETCH)/*.h)
SKETCH_OBJ := $(BUILD)/avr/ibis.ino.o $(patsubst %,$(BUILD)/avr/%.o,$(SKETCH_CXX))

HOST_CXX ?= g++
HOST_CXXFLAGS ?= -std=c++11 -O2 -Wall -Wextra -Werror
HOST_SRC := $(HERE)/../host/ibis_host.cpp $(addprefix $(SKETCH)/,kinematics.cpp frame.cpp \
            controller.cpp servo_pulse.cpp)

SIM_CC ?= cc
SIM_CFLAGS ?= -std=gnu11 -O2 -Wall -Wextra -I/usr/include/simavr
SIM_LIBS ?= -lsimavr -lsimavrparts -lelf -lutil -lpthread -lm

.PHONY: all size flash host sim clean
all: $(BUILD)/avr/ibis.hex size

$(BUILD)/avr/core/%.c.o: $(CORE_DIR)/%.c
	@mkdir -p $(dir $@)
	$(AVR_CC) -c $(AVR_CFLAGS) -w $< -o $@

$(BUILD)/avr/core/%.cpp.o: $(CORE_DIR)/%.cpp
	@mkdir -p $(dir $@)
	$(AVR_CXX) -c $(AVR_CXXFLAGS) -w $< -o $@

$(BUILD)/avr/core/%.S.o: $(CORE_DIR)/%.S
	@mkdir -p $(dir $@)
	$(AVR_CC) -c -x assembler-with-cpp $(AVR_DEFS) $(AVR_INC) $< -o $@

$(BUILD)/avr/core.a: $(CORE_OBJ)
	rm -f $@
	$(AVR_AR) rcs $@ $^

$(BUILD)/avr/ibis.ino.o: $(SKETCH)/ibis.ino $(SKETCH_HDR)
	@mkdir -p $(dir $@)
	$(AVR_CXX) -c $(AVR_CXXFLAGS) -Wextra -x c++ -include Arduino.h $< -o $@

$(BUILD)/avr/%.cpp.o: $(SKETCH)/%.cpp $(SKETCH_HDR)
	@mkdir -p $(dir $@)
	$(AVR_CXX) -c $(AVR_CXXFLAGS) -Wextra $< -o $@

$(BUILD)/avr/ibis.elf: $(SKETCH_OBJ) $(BUILD)/avr/core.a
	$(AVR_CC) $(AVR_LDFLAGS) -o $@ $(SKETCH_OBJ) $(BUILD)/avr/core.a -lm

$(BUILD)/avr/ibis.hex: $(BUILD)/avr/ibis.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

size: $(BUILD)/avr/ibis.elf
	$(AVR_SIZE) -C --mcu=$(MCU) $<

flash: $(BUILD)/avr/ibis.hex
	avrdude -p m328p -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

host: $(BUILD)/host/ibis_host
$(BUILD)/host/ibis_host: $(HOST_SRC) $(SKETCH_HDR)
	@mkdir -p $(dir $@)
	$(HOST_CXX) $(HOST_CXXFLAGS) -I$(SKETCH) -o $@ $(HOST_SRC)

sim: $(BUILD)/sim/ibis_sim
$(BUILD)/sim/ibis_sim: $(HERE)/../simavr/ibis_sim.c
	@mkdir -p $(dir $@)
	$(SIM_CC) $(SIM_CFLAGS) -o $@ $< $(SIM_LIBS)

clean:
	rm -rf $(BUILD)
