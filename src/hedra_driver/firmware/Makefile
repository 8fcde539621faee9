# HEDRA board firmware: real (build-mega) and simulated-plant (build-sim) builds with
# Debian's arduino-mk, and the simavr runner. `make` builds all three and prints the sizes.
SKETCH := hedra_board
REAL_ELF := build-mega/$(SKETCH).elf
SIM_ELF := build-sim/$(SKETCH).elf
RUNNER := simrunner/hedra_simavr
SOURCES := $(wildcard $(SKETCH)/*.ino $(SKETCH)/*.cpp $(SKETCH)/*.h) board.mk Makefile

.PHONY: all real sim runner size clean upload
all: real sim runner size

real: $(REAL_ELF)
sim: $(SIM_ELF)
runner: $(RUNNER)

$(REAL_ELF): $(SOURCES)
	$(MAKE) -C $(SKETCH) -f ../board.mk OBJDIR=$(CURDIR)/build-mega all

$(SIM_ELF): $(SOURCES)
	$(MAKE) -C $(SKETCH) -f ../board.mk OBJDIR=$(CURDIR)/build-sim \
	  HEDRA_DEFS=-DHEDRA_SIM_PLANT all

$(RUNNER): simrunner/hedra_simavr.c
	$(CC) -O2 -Wall -Wextra -std=gnu11 -I/usr/include/simavr -o $@ $< -lsimavr -lm

# Flash and RAM use of both builds (the Mega has 256 KiB flash, 8 KiB SRAM).
size: $(REAL_ELF) $(SIM_ELF)
	@for elf in $(REAL_ELF) $(SIM_ELF); do \
	  echo "== $$elf"; avr-size -C --mcu=atmega2560 $$elf | grep -E 'Program|Data'; \
	  data=$$(avr-size -A $$elf | awk '$$1==".data"||$$1==".bss"||$$1==".noinit"{s+=$$2} END{print s}'); \
	  echo "RAM free: $$((8192 - data)) of 8192 bytes ($$(( (8192 - data) * 100 / 8192 ))%)"; \
	  if [ $$((8192 - data)) -lt 2458 ]; then echo "ERROR: less than 30% RAM free"; exit 1; fi; \
	done

upload: $(REAL_ELF)
	avrdude -p atmega2560 -c wiring -P $${PORT:-/dev/ttyACM0} -b 115200 -D \
	  -U flash:w:build-mega/$(SKETCH).hex:i

clean:
	rm -rf build-mega build-sim $(RUNNER)
