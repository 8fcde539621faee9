"""
hedra-bringup's ``--executor`` and ``--set``: parsed, rejected, and applied in a real run.

The run starts ``python -m hedra_bringup.bringup --hardware mock --profile prototype
--executor events --set ik_node.profile=<the force-density profile>`` (the mock board as its
child), asks ik_node for its ``profile`` parameter through its parameter service, and stops
it with SIGINT.
"""

import os
import select
import signal
import subprocess
import sys
import time

import pytest

from hedra_bringup import bringup

rclpy = pytest.importorskip('rclpy')
from rcl_interfaces.srv import GetParameters  # noqa: E402
from conftest import force_density_profile, spin_until  # noqa: E402


def test_set_parses_node_parameter_and_a_yaml_value():
    assert bringup.override('driver_node.cycle_rate=200.0') == ('driver_node', 'cycle_rate',
                                                                200.0)
    assert bringup.override('ik_node.limits.max_bend=1') == ('ik_node', 'limits.max_bend', 1)
    assert bringup.override('ik_node.profile=/a/b.yaml') == ('ik_node', 'profile', '/a/b.yaml')
    assert bringup.override('gripper_node.allow_stalling=false')[2] is False
    assert bringup.overrides_of([('ik_node', 'r', 0.04), ('ik_node', 'h', 0.05),
                                 ('driver_node', 'baud', 9600)]) == {
        'ik_node': {'r': 0.04, 'h': 0.05}, 'driver_node': {'baud': 9600}}


@pytest.mark.parametrize('argv', [
    ['--executor', 'threads'],
    ['--set', 'cycle_rate=200.0'],           # no node
    ['--set', 'driver_node.cycle_rate'],     # no value
    ['--set', 'nobody_node.x=1'],            # not a node of the graph
    ['--set', 'driver_node.x={a: 1}'],       # a mapping is no parameter value
    ['--set', 'driver_node.x=[1'],           # not YAML
])
def test_bad_command_lines_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        bringup.main(argv)
    assert exc.value.code == bringup.EXIT_USAGE
    assert 'hedra-bringup' in capsys.readouterr().err


def test_executor_choices_and_default():
    parser = bringup.build_parser()
    assert parser.parse_args([]).executor == 'events'
    for kind in ('multi', 'handover', 'events', 'single'):
        assert parser.parse_args(['--executor', kind]).executor == kind


def test_an_override_that_is_not_an_integer_baud_is_a_usage_error(capsys):
    assert bringup.main(['--hardware', 'mock', '--profile', 'prototype',
                         '--set', 'driver_node.baud=fast']) == bringup.EXIT_USAGE
    assert 'driver_node.baud' in capsys.readouterr().err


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


def run_bringup(tmp_path, *extra):
    return subprocess.Popen(
        [sys.executable, '-m', 'hedra_bringup.bringup', '--hardware', 'mock', '--profile',
         'prototype', '--log-dir', str(tmp_path)] + list(extra),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)


def test_a_parameter_of_the_wrong_type_fails_the_start(tmp_path):
    proc = run_bringup(tmp_path, '--set', 'driver_node.cycle_rate=fast')
    try:
        out = read_until(proc, 'could not start', 60.0)
        assert proc.wait(timeout=15.0) == bringup.EXIT_FAILURE
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert 'cycle_rate' in out


def test_bringup_runs_the_events_executor_with_the_override(peer, tmp_path):
    node, executor = peer
    fd = force_density_profile()
    proc = run_bringup(tmp_path, '--executor', 'events', '--set', f'ik_node.profile={fd}')
    try:
        out = read_until(proc, 'hedra-bringup: running', 90.0)
        assert 'executor events' in out
        client = node.create_client(GetParameters, '/ik_node/get_parameters')
        assert client.wait_for_service(timeout_sec=20.0)
        future = client.call_async(GetParameters.Request(names=['profile']))
        assert spin_until(executor, future.done, 10.0)
        assert future.result().values[0].string_value == fd
        os.killpg(proc.pid, signal.SIGINT)
        read_until(proc, 'hedra-bringup: stopped', 15.0)
        assert proc.wait(timeout=15.0) == bringup.EXIT_OK
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
