# HEDRA workspace. `make demo` runs the demo on simulated hardware, `make test` the tests.
.PHONY: setup build test clean

setup:
	@scripts/setup.sh

build: setup

test:
	@scripts/test.sh

clean:
	rm -rf build install log out
