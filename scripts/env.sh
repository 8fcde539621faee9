# Source this file (bash) to use the workspace without a system ROS:
#   source scripts/env.sh
# It activates .venv, points ament at the venv's ROS packages and sources the
# workspace's install/setup.bash when the workspace has been built.
_hedra_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$_hedra_root/.venv/bin/activate"
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$VIRTUAL_ENV:"*) ;;
  *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
if [ -f "$_hedra_root/install/setup.bash" ]; then
  # shellcheck disable=SC1091
  source "$_hedra_root/install/setup.bash"
fi
unset _hedra_root
