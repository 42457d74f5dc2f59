# Arduino Due build of the kafsim board firmware (arduino-cli, core arduino:sam).
#
#   make -C hw_bridge/firmware/due stage                 # sketch folder in build/due/kafsim_due
#   make -C hw_bridge/firmware/due compile               # arduino-cli compile
#   make -C hw_bridge/firmware/due upload PORT=/dev/ttyACM0
#   make -C hw_bridge/firmware/due host                  # the sketch + stub HAL with host gcc
#
# arduino-cli compiles every .c/.cpp of a sketch folder, so `stage` makes one flat folder with
# the sketch, its HAL, the controller core (fmus/controller/core) and the protocol (../proto) (kaf_hal_stub.c
# stays out). See README.md in this folder and docs/hil.md.
ARDUINO_CLI ?= arduino-cli
FQBN        ?= arduino:sam:arduino_due_x_dbg
PORT        ?= /dev/ttyACM0
ROOT        := ../../..
SKETCH      := $(ROOT)/build/due/kafsim_due
CTRL        := $(ROOT)/fmus/controller/core
PROTO       := ../proto
SOURCES     := kafsim_due.ino kaf_sketch.c kaf_sketch.h kaf_hal.h kaf_hal_due.cpp \
               $(CTRL)/kaf_ctrl.c $(CTRL)/kaf_ctrl.h $(CTRL)/kaf_ctrl_params.h \
               $(PROTO)/kaf_proto.c $(PROTO)/kaf_proto.h ../m3/kaf_ddiv.c
# ../m3/kaf_ddiv.c replaces libgcc's bit-by-bit double division by a correctly rounded one 4x as
# fast (the same results; docs/hil.md "Processor in the loop"); the link flag routes the calls to it
LINK_FLAGS  ?= -Wl,--wrap=__aeabi_ddiv
CC          ?= cc
HOST_CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Werror -pedantic

.PHONY: stage compile upload host clean core
stage:
	rm -rf $(SKETCH)
	mkdir -p $(SKETCH)
	cp $(SOURCES) $(SKETCH)/

core:
	$(ARDUINO_CLI) core update-index
	$(ARDUINO_CLI) core install arduino:sam

compile: stage
	$(ARDUINO_CLI) compile --fqbn $(FQBN) --warnings all \
	    --build-property "compiler.c.elf.extra_flags=$(LINK_FLAGS)" $(SKETCH)

upload: compile
	$(ARDUINO_CLI) upload --fqbn $(FQBN) -p $(PORT) $(SKETCH)

host:
	mkdir -p $(ROOT)/build/due
	$(CC) $(HOST_CFLAGS) -I. -I$(CTRL) -I$(PROTO) -c kaf_sketch.c -o $(ROOT)/build/due/kaf_sketch.o
	$(CC) $(HOST_CFLAGS) -I. -c kaf_hal_stub.c -o $(ROOT)/build/due/kaf_hal_stub.o

clean:
	rm -rf $(ROOT)/build/due
