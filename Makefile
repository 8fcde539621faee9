# HEDRA workspace. `make demo` runs the demo on simulated hardware, `make test` the tests.
.PHONY: setup build test clean firmware

setup:
	@scripts/setup.sh

build: setup

test:
	@scripts/test.sh

clean:
	rm -rf build install log out

# Board firmware (real and simulated-plant builds) and its simavr runner; prints flash/RAM use.
firmware:
	$(MAKE) -C src/hedra_driver/firmware
