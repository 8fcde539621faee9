"""
Run the driver's board conformance tests against the firmware in simavr.

``test_board_conformance.py`` normally runs against the mock board.

The conformance module's tests are collected here a second time with ``board_process``
pointing at ``hedra_simavr`` (real-time paced; its stdin takes the mock board's fault words,
``driver-fault 0`` ...).  Each test opens the port, which resets the simulated MCU.
"""

import pytest

try:
    from conftest import BoardProcess
    from test_board_conformance import *  # noqa: F401,F403
except ImportError as exc:  # the conformance suite is not in this checkout
    pytest.skip(f'board conformance tests not available: {exc}', allow_module_level=True)

import test_firmware as fw


@pytest.fixture(scope='module')
def board_process():
    """Run the simulated firmware as the board under test."""
    fw.build_firmware()
    board = BoardProcess(fw.runner_command())
    yield board
    board.close()
