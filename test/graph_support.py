"""
Helpers the workspace tests share: the commands they start, reading a process's output, goals.

Plain functions, no fixtures (those live in conftest.py).  ROS imports happen inside the
functions, so that importing this module needs no built workspace.
"""

import os
import select
import subprocess
import sys
import time


def installed_command(script, module):
    """
    Return the command that runs a console script of hedra_bringup.

    The installed ``lib/hedra_bringup/SCRIPT`` when the workspace is built, else
    ``python -m MODULE`` from the source tree.
    """
    try:
        from ament_index_python.packages import get_package_prefix
        exe = os.path.join(get_package_prefix('hedra_bringup'), 'lib', 'hedra_bringup', script)
        if os.access(exe, os.X_OK):
            return [exe]
    except Exception:  # noqa: B902 - not installed: run from the source tree
        pass
    return [sys.executable, '-m', module]


def bringup_command():
    """Return the ``hedra-bringup`` command."""
    return installed_command('hedra-bringup', 'hedra_bringup.bringup')


def hedra_command():
    """Return the ``hedra`` operator command."""
    return installed_command('hedra', 'hedra_bringup.hedra_cli')


def read_until(proc, text, timeout):
    """Return stdout up to a line containing ``text`` (AssertionError on timeout/exit)."""
    deadline = time.monotonic() + timeout
    seen = b''
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                break
            seen += chunk
            if text.encode() in seen:
                return seen.decode(errors='replace')
        elif proc.poll() is not None:
            break
    raise AssertionError(f'no {text!r} within {timeout} s; output:\n{seen.decode()[-3000:]}')


def run_mock_bringup(tmp_path, *extra):
    """Start hedra-bringup on the mock board (config prototype) with extra arguments."""
    # A log folder that does not exist yet: hedra-bringup makes it.
    return subprocess.Popen(
        bringup_command() + ['--hardware', 'mock', '--config', 'prototype', '--log-dir',
                             str(tmp_path / 'logs' / 'board')] + list(extra),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)


def bend_goal(wind_in, actuator=1):
    """
    Return a PoseStamped the prototype can hold: one actuator wound in by ``wind_in`` m.

    The prototype's IK is the underactuated one (passive cables as built), which calls a
    pose OK only when three cables can reach it; the goal is the forward-statics
    equilibrium of the reference rest lengths with that actuator shortened (a bend).
    """
    from geometry_msgs.msg import PoseStamped
    from hedra_ik.kinematics import matrix_to_quat
    from hedra_ik.underactuated import UnderactuatedIK
    uik = UnderactuatedIK('prototype')
    delta = [0.0, 0.0, 0.0]
    delta[actuator] = -wind_in
    config = uik.equilibrium(uik.reference_l0 + delta, uik.ik.reference.config)
    msg = PoseStamped()
    msg.header.frame_id = 'hedra_base'
    p, q = config.ee_position, matrix_to_quat(config.ee_rotation)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in p)
    (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
     msg.pose.orientation.w) = (float(v) for v in q)
    return msg
