# HEDRA workspace. `make demo` runs the demo on simulated hardware, `make test` the tests.
.PHONY: setup build test clean firmware demo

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

# The demo: set up if needed, then the paper's working phases on the simulated robot (whole
# graph in one process, MuJoCo board); pictures and logs in out/.  DEMO_ARGS=--short: shorter.
demo:
	@scripts/setup.sh
	@bash -c 'set +u; source scripts/env.sh; export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; \
	  exec python -m hedra_bringup.demo --out out $(DEMO_ARGS)'
