# kinbot wheel firmware.
#   make test   host tests, strict warnings + address/undefined sanitizers
#   make lib    build/libkinbot_fw.so (core + host HAL) for the simulator
#   make dspic  dsPIC33FJ128MC802 image with Microchip XC16 (skipped if not installed)
# THESIS_MODE=1 builds the dsPIC image with the thesis protocol.

CC ?= cc
BUILD := build
CORE := core/proto.c core/encoder.c core/motion.c core/watchdog.c core/fw.c core/app.c
HOST_HAL := hal/host/hal_host.c hal/host/fw_host_api.c
HEADERS := $(wildcard core/*.h hal/*.h hal/host/*.h tests/*.h)
TESTS := tests/test_main.c tests/test_proto.c tests/test_vectors.c tests/test_control.c \
         tests/test_fw.c tests/sim.c
STRICT := -std=c99 -pedantic -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion
SAN := -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all

XC16 ?= xc16-gcc
XC16_BIN2HEX ?= xc16-bin2hex
DSPIC_CPU := 33FJ128MC802
DSPIC_SRC := $(CORE) hal/dspic33/hal_dspic33.c hal/dspic33/main.c
DSPIC_DEFS := $(if $(THESIS_MODE),-DKINBOT_THESIS_MODE,)

.PHONY: all test lib dspic clean

all: test lib

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/test_fw: $(CORE) $(HOST_HAL) $(TESTS) $(HEADERS) | $(BUILD)
	$(CC) $(STRICT) $(SAN) -g -O1 -DVECTORS_PATH='"vectors/protocol.txt"' \
		$(CORE) $(HOST_HAL) $(TESTS) -lm -o $@

test: $(BUILD)/test_fw
	ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 ./$(BUILD)/test_fw

$(BUILD)/libkinbot_fw.so: $(CORE) $(HOST_HAL) $(HEADERS) | $(BUILD)
	$(CC) $(STRICT) -O2 -fPIC -shared $(CORE) $(HOST_HAL) -o $@

lib: $(BUILD)/libkinbot_fw.so

dspic: | $(BUILD)
	@if command -v $(XC16) >/dev/null 2>&1; then \
		$(XC16) -mcpu=$(DSPIC_CPU) -std=c99 -O1 -Wall -Wextra $(DSPIC_DEFS) $(DSPIC_SRC) \
			-Wl,--script=p$(DSPIC_CPU).gld,--heap=0,-Map=$(BUILD)/kinbot_fw.map \
			-o $(BUILD)/kinbot_fw.elf && \
		$(XC16_BIN2HEX) $(BUILD)/kinbot_fw.elf && \
		echo "built $(BUILD)/kinbot_fw.hex"; \
	else \
		echo "dspic: $(XC16) not found; install Microchip XC16 to build the dsPIC image (skipped)"; \
	fi

clean:
	rm -rf $(BUILD)
