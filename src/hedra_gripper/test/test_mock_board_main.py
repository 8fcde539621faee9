"""The gripper_mock_board executable (hedra_driver's MockBoard with the gripper plant)."""

import os
import signal
import subprocess
import sys

from hedra_gripper.mock_board_main import apply_gripper_command, parse_state
from hedra_gripper.plant import GripperPlant
import pytest


def test_place_and_remove_commands():
    plant = GripperPlant()
    assert apply_gripper_command(plant, 'place ball 0.058 0.003 0.0') == \
        'OK place ball 0.058 0.003 0.0'
    assert plant.obj.diameter == pytest.approx(0.058)
    assert plant.object_centre == pytest.approx((0.003, 0.0))
    assert apply_gripper_command(plant, 'remove') == 'OK remove'
    assert plant.obj is None
    assert apply_gripper_command(plant, 'place anvil').startswith('ERR place')
    assert apply_gripper_command(plant, 'stall 3') is None  # the board's own commands


def test_parse_state():
    state = parse_state('STATE uptime_ms=1234 faults=0,0,0,16 aperture=0.045 tension=1.5 '
                        'grip=0.0 can_lift=1')
    assert state == {'uptime_ms': 1234, 'faults': [0, 0, 0, 16], 'aperture': 0.045,
                     'tension': 1.5, 'grip': 0.0, 'can_lift': 1}
    with pytest.raises(ValueError):
        parse_state('OK remove')


def test_state_and_fault_commands_over_stdin(tmp_path):
    pytest.importorskip('hedra_driver.mock_board')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'hedra_gripper.mock_board_main', '--object', 'ball',
         '--link', str(tmp_path / 'board')],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1,
        cwd=os.path.dirname(os.path.dirname(__file__)))
    try:
        assert proc.stdout.readline().startswith('PTY /dev/')
        proc.stdin.write('state\ndriver-fault 3\n')
        proc.stdin.flush()
        state = parse_state(proc.stdout.readline())
        assert state['aperture'] == pytest.approx(0.045, abs=1e-4)
        assert state['faults'] == [0, 0, 0, 0] and not state['can_lift']
        assert proc.stdout.readline().strip() == 'OK driver-fault 3'
        proc.stdin.close()  # the board exits when its stdin closes
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_executable_prints_pty_and_stops_on_sigterm(tmp_path):
    pytest.importorskip('hedra_driver.mock_board')
    link = tmp_path / 'board'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'hedra_gripper.mock_board_main', '--object', 'ball',
         '--link', str(link), '--no-stdin'],
        stdout=subprocess.PIPE, text=True, cwd=os.path.dirname(os.path.dirname(__file__)))
    try:
        line = proc.stdout.readline()
        assert line.startswith('PTY /dev/'), line
        assert os.path.realpath(link) == line.split()[1]
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
