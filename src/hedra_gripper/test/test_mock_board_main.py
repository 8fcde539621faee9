"""The gripper_mock_board executable (hedra_driver's MockBoard with the gripper plant)."""

import os
import signal
import subprocess
import sys

from hedra_gripper.mock_board_main import apply_gripper_command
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
