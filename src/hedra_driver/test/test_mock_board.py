"""Mock-board specifics: plant and board logic faults, pacing, the command line."""

import subprocess
import sys
import time

from conftest import BoardClient
from hedra_driver import protocol as p
from hedra_driver.board import BoardLogic
from hedra_driver.mock_board import MockBoard
from hedra_driver.plant import DCMotorPlant, SpringLoadedPlant
import pytest


def logic(plants=None, n=2):
    return BoardLogic(plants or [DCMotorPlant() for _ in range(n)], now=0.0)


def request(board, msg, t):
    frame = p.FrameParser().feed(p.encode(msg, 1))[0]
    return p.decode(p.FrameParser().feed(board.handle(frame, t))[0])


def run(board, t0, seconds, period=0.05):
    """Keep the host alive with GET_STATUS every ``period`` for ``seconds``."""
    t = t0
    while t < t0 + seconds:
        t += period
        request(board, p.GetStatus(), t)
    return t


def test_position_loop_reaches_target_with_speed_limit():
    b = logic()
    assert request(b, p.Enable(3), 0.0) == p.Ack(p.ENABLE)
    request(b, p.SetTargets((1500, -300)), 0.0)
    t = run(b, 0.0, 0.3)
    assert b.motors[0].position < 1500, 'the speed limit (3000 counts/s) was not applied'
    run(b, t, 1.0)
    st = b.status(t + 1.0)
    assert [m.position for m in st.motors] == pytest.approx([1500, -300], abs=2)
    assert all(m.at_target for m in st.motors)


def test_current_rises_with_load_and_overcurrent_latches():
    plants = [DCMotorPlant(), DCMotorPlant()]
    b = logic(plants)
    request(b, p.Enable(3), 0.0)
    request(b, p.SetTargets((100000, 100000)), 0.0)
    run(b, 0.0, 0.3)
    free = b.motors[0].current
    plants[0].external_load = 0.5
    t = run(b, 0.3, 0.3)
    assert b.motors[0].current > free + 0.5
    request(b, p.SetLimits(0, -2000000, 2000000, 3000, 300), t)
    t = run(b, t, 0.3)
    # Holding the load takes 0.85 A whatever the duty: the limiter cannot help, it latches.
    assert b.motors[0].faults == p.FAULT_OVERCURRENT and not b.motors[0].enabled
    assert b.motors[1].enabled


def test_current_limiter_holds_a_stalled_motor():
    plants = [DCMotorPlant(), DCMotorPlant()]
    b = logic(plants)
    request(b, p.SetLimits(0, -2000000, 2000000, 3000, 800), 0.0)
    request(b, p.Enable(1), 0.0)
    plants[0].stalled = True
    request(b, p.SetTargets((5000, 0)), 0.0)
    run(b, 0.0, 0.3)
    assert b.motors[0].current * 1000 <= 900 and not b.motors[0].faults & p.FAULT_OVERCURRENT
    run(b, 0.3, 0.5)
    assert b.motors[0].faults & p.FAULT_STALL


class ShortedPlant(DCMotorPlant):
    """A motor whose current does not follow the duty (a shorted bridge)."""

    def step(self, dt, duty):
        super().step(dt, duty)
        return self.position, 3.0


def test_overcurrent_latches_after_100ms():
    b = logic([ShortedPlant(), DCMotorPlant()])
    request(b, p.Enable(3), 0.0)
    run(b, 0.0, 0.05, period=0.01)
    assert b.motors[0].enabled, 'tripped before 100 ms'
    run(b, 0.05, 0.1, period=0.01)
    assert b.motors[0].faults == p.FAULT_OVERCURRENT and not b.motors[0].enabled
    assert b.motors[1].enabled


def test_encoder_glitch_latches_encoder_fault():
    b = logic()
    request(b, p.Enable(1), 0.0)
    b.motors[0].encoder_glitch = 5000
    run(b, 0.0, 0.05)
    assert b.motors[0].faults & p.FAULT_ENCODER and not b.motors[0].enabled


def test_travel_limit_fault_stays_while_outside():
    b = logic()
    request(b, p.SetLimits(0, 100, 200), 0.0)
    run(b, 0.0, 0.05)
    assert b.motors[0].faults & p.FAULT_TRAVEL_LIMIT
    request(b, p.ClearFaults(1), 0.1)
    assert b.motors[0].faults & p.FAULT_TRAVEL_LIMIT, 'cause still present'
    request(b, p.SetLimits(0, -100, 200), 0.1)
    request(b, p.ClearFaults(1), 0.1)
    assert not b.motors[0].faults


def test_spring_plant_backdrives_under_weak_duty_and_holds_when_off():
    plant = SpringLoadedPlant(stiffness=1e-3)
    plant.position = 500.0
    for _ in range(200):
        plant.step(0.001, 0.1)  # load 0.5 > duty 0.1: turned backwards
    assert plant.position < 500.0
    held = plant.position
    for _ in range(200):
        plant.step(0.001, 0.0)
    assert plant.position == pytest.approx(held, abs=20), 'gearbox holds with the bridge off'


def test_bytes_paced_at_baud(tmp_path):
    with MockBoard(link=str(tmp_path / 'b'), baud=9600) as board:
        c = BoardClient(board.link, 9600)
        try:
            c.request(p.HelloReq(), timeout=2.0)
            start = time.monotonic()
            assert isinstance(c.request(p.GetStatus(), timeout=2.0), p.Status)
            elapsed = time.monotonic() - start
            assert elapsed >= (7 + 55) * 10 / 9600 * 0.95  # 64.6 ms on the wire
        finally:
            c.close()


def test_cli_flags_and_exit_on_stdin_close():
    proc = subprocess.Popen([sys.executable, '-m', 'hedra_driver.mock_board', '--motors', '2',
                             '--driver-fault', '1', '--delay-ms', '20'],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith('PTY /dev/')
        c = BoardClient(line.split()[1])
        hello = c.request(p.HelloReq(), timeout=2.0)
        assert hello.motor_count == 2
        start = time.monotonic()
        st = c.request(p.GetStatus(), timeout=2.0)
        assert time.monotonic() - start >= 0.019, '--delay-ms not applied'
        assert st.motors[1].faults & p.FAULT_DRIVER and not st.motors[0].faults
        c.close()
        proc.stdin.write('bogus\n')
        proc.stdin.flush()
        assert proc.stdout.readline().startswith('ERR unknown command')
        proc.stdin.close()
        assert proc.wait(timeout=5) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
