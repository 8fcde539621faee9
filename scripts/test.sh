#!/usr/bin/env bash
# make test: set up if needed, build, run every package's tests (colcon test) and the
# workspace tests in test/, then print one summary. Exit non-zero on any failure or error.
set -uo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh || { echo "test: setup failed"; echo "0 passed, 1 failed"; exit 1; }
set +u
# shellcheck disable=SC1091
source scripts/env.sh
set -u
# Keep test traffic on this machine; packages run one after another so that node tests
# of different packages never share a DDS domain at the same time.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export PYTHONDONTWRITEBYTECODE=1
rm -rf build/workspace_tests
# See scripts/keep_awake.py: on these VMs an idle machine delays rclpy's callbacks; a graph
# test (hedra-bringup on the mock board) got no command within 30 s on an idle VM once the
# spinner was gone, and passed with it.
python scripts/keep_awake.py &
keep_awake=$!
trap 'kill "$keep_awake" 2>/dev/null' EXIT
mkdir -p build/workspace_tests

echo "test: colcon test (every package)"
colcon test --executor sequential --event-handlers console_cohesion- status- summary+ \
  ${COLCON_TEST_ARGS:-}
colcon_rc=$?
colcon test-result --verbose >/dev/null 2>&1 || colcon test-result --verbose | tail -n 40

echo "test: workspace tests (test/)"
python -m pytest test -q -p no:cacheprovider --junitxml=build/workspace_tests/pytest.xml \
  ${PYTEST_ARGS:-}
ws_rc=$?
[ "$ws_rc" = 5 ] && ws_rc=0  # pytest's "no tests collected" is not a failure here

python scripts/test_summary.py build
summary_rc=$?
if [ "$colcon_rc" != 0 ] || [ "$ws_rc" != 0 ] || [ "$summary_rc" != 0 ]; then
  exit 1
fi
