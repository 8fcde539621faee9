#!/usr/bin/env bash
# make setup: create .venv, install the pinned wheels, fix their CMake paths, build.
# Safe to run again: each step is skipped when its inputs have not changed.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=.venv
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV with $($PYTHON --version)"
  "$PYTHON" -m venv "$VENV"
fi
want=$(sha256sum requirements.txt | cut -d' ' -f1)
have=$(cat "$VENV/.requirements.sha256" 2>/dev/null || true)
if [ "$want" != "$have" ]; then
  echo "setup: installing pinned Python packages (requirements.txt) into $VENV"
  # This machine's pip configuration names local mirrors that may be absent: drop that noise.
  set +e
  "$VENV/bin/pip" install --quiet --disable-pip-version-check -r requirements.txt 2>&1 \
    | grep -v "^WARNING: Location '"
  pip_rc=${PIPESTATUS[0]}
  set -e
  [ "$pip_rc" = 0 ] || { echo "setup: pip install failed" >&2; exit 1; }
  echo "$want" > "$VENV/.requirements.sha256"
else
  echo "setup: $VENV already has requirements.txt installed"
fi
"$VENV/bin/python" scripts/fix_venv_cmake.py "$VENV"

# The firmware build and its AVR simulator need Debian packages.
if [ -d src/hedra_driver/firmware ] && [ "${HEDRA_SKIP_APT:-0}" != 1 ]; then
  scripts/apt_deps.sh
fi

# colcon's setup scripts read unset variables.
set +u
# shellcheck disable=SC1091
source scripts/env.sh
set -u
echo "setup: colcon build ($(python --version), AMENT_PREFIX_PATH=$AMENT_PREFIX_PATH)"
colcon build --event-handlers console_cohesion- summary+ status- ${COLCON_BUILD_ARGS:-}
echo "setup: done; use the workspace with: source scripts/env.sh"
