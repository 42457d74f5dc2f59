# Host build of the emulated board: the firmware's controller core and protocol behind a pty.
#     make -C hw_bridge/firmware/host        -> build/host/kaf_emulator (repository root)
# kafsim.hw_bridge.emulator builds the same sources with the same flags on first use (cached by content
# hash in the per-user cache, $KAFSIM_CACHE/native), so `make` is only needed to run the emulator by hand.
CC      ?= cc
CFLAGS  ?= -std=c99 -O2 -Wall -Wextra -Werror=implicit-function-declaration -fno-fast-math
CTRL    := ../../../fmus/controller/core
PROTO   := ../proto
BUILD   ?= ../../../build/host
SOURCES := kaf_emulator.c $(PROTO)/kaf_proto.c $(CTRL)/kaf_ctrl.c
HEADERS := $(wildcard $(PROTO)/*.h $(CTRL)/*.h)

.PHONY: all clean
all: $(BUILD)/kaf_emulator

$(BUILD)/kaf_emulator: $(SOURCES) $(HEADERS)
	mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -I$(PROTO) -I$(CTRL) -o $@ $(SOURCES) -lm

clean:
	rm -f $(BUILD)/kaf_emulator
