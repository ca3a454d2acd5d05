# Builds the bridge for an Arduino Uno/Nano (ATmega328P, 16 MHz) with Debian's packages only:
#   apt-get install gcc-avr avr-libc binutils-avr arduino-core-avr
#   make -C firmware                       # -> firmware/build/75hz-50hz/hmc5883-bridge.{elf,hex}
#   make -C firmware HMC_RATE_HZ=160 QMC_ODR_HZ=200 OUT=/tmp/bridge
# The core and Wire are compiled from /usr/share/arduino as the Arduino IDE would (their own
# warnings are not ours: -w); the sketch with -Wall -Wextra -Werror.
ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
HMC_RATE_HZ ?= 75
QMC_ODR_HZ ?= 50
OUT ?= build/$(HMC_RATE_HZ)hz-$(QMC_ODR_HZ)hz
REPO := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/..)
SKETCH := $(REPO)/firmware/hmc5883-bridge

CC := avr-gcc
CXX := avr-g++
MCU := -mmcu=atmega328p
# DECIMAL_DIG: Debian 12's gcc-avr 5.4 does not define it in C++, and the core's WString.cpp
# needs it; the compiler's own __DECIMAL_DIG__ is the value it stands for.
DEFS := -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
        -DDECIMAL_DIG=__DECIMAL_DIG__
INCLUDES := -I$(ARDUINO_DIR)/cores/arduino -I$(ARDUINO_DIR)/variants/standard \
            -I$(ARDUINO_DIR)/libraries/Wire/src -I$(REPO)/protocol/include
COMMON := -c -g -Os $(MCU) $(DEFS) $(INCLUDES) -ffunction-sections -fdata-sections -flto -MMD
CFLAGS := $(COMMON) -std=gnu11 -fno-fat-lto-objects
CXXFLAGS := $(COMMON) -std=gnu++11 -fpermissive -fno-exceptions -fno-threadsafe-statics \
            -Wno-error=narrowing
OURS := -Wall -Wextra -Werror
RATES := -DMAGCAL_BRIDGE_HMC_RATE_HZ=$(HMC_RATE_HZ) -DMAGCAL_BRIDGE_QMC_ODR_HZ=$(QMC_ODR_HZ)

CORE_C := $(wildcard $(ARDUINO_DIR)/cores/arduino/*.c) \
          $(ARDUINO_DIR)/libraries/Wire/src/utility/twi.c
CORE_CXX := $(wildcard $(ARDUINO_DIR)/cores/arduino/*.cpp) \
            $(ARDUINO_DIR)/libraries/Wire/src/Wire.cpp
CORE_S := $(wildcard $(ARDUINO_DIR)/cores/arduino/*.S)
CORE_OBJ := $(patsubst $(ARDUINO_DIR)/%,$(OUT)/core/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S))
SKETCH_CXX := $(wildcard $(SKETCH)/*.cpp)
SKETCH_OBJ := $(patsubst $(SKETCH)/%,$(OUT)/sketch/%.o,$(SKETCH_CXX)) \
              $(OUT)/sketch/hmc5883-bridge.ino.o

ELF := $(OUT)/hmc5883-bridge.elf

all: $(ELF) $(OUT)/hmc5883-bridge.hex
	avr-size --mcu=atmega328p -C $(ELF) | grep -E 'Program|Data'

$(OUT)/core/%.c.o: $(ARDUINO_DIR)/%.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -w $< -o $@
$(OUT)/core/%.cpp.o: $(ARDUINO_DIR)/%.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) -w $< -o $@
$(OUT)/core/%.S.o: $(ARDUINO_DIR)/%.S
	@mkdir -p $(dir $@)
	$(CC) -c -g -x assembler-with-cpp -flto -MMD $(MCU) $(DEFS) $(INCLUDES) $< -o $@
$(OUT)/sketch/%.cpp.o: $(SKETCH)/%.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) $(OURS) $(RATES) -I$(SKETCH) $< -o $@
$(OUT)/sketch/hmc5883-bridge.ino.o: $(SKETCH)/hmc5883-bridge.ino
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) $(OURS) $(RATES) -I$(SKETCH) -x c++ $< -o $@

$(ELF): $(CORE_OBJ) $(SKETCH_OBJ)
	$(CC) -Os -g -flto -fuse-linker-plugin -Wl,--gc-sections $(MCU) $^ -o $@ -lm

$(OUT)/hmc5883-bridge.hex: $(ELF)
	avr-objcopy -O ihex -R .eeprom $< $@

clean:
	rm -rf build

.PHONY: all clean
-include $(CORE_OBJ:.o=.d) $(SKETCH_OBJ:.o=.d)
