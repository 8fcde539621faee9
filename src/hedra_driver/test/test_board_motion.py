"""
BoardLogic's position loop slows into its target: no overshoot, never past a travel limit.

A setpoint that stops dead at full speed left the motor 11-12 counts past its target (past
a travel limit too, which PROTOCOL.md forbids); these tests hold the bound of 3 counts and
the limit itself, with the default gains and with stiffer ones.
"""

from hedra_driver import protocol as p
from hedra_driver.board import BoardLogic, next_setpoint
from hedra_driver.plant import DCMotorPlant
import pytest

PERIOD = 0.02  # s between host requests (the watchdog stays fed)


def request(board, msg, t):
    frame = p.FrameParser().feed(p.encode(msg, 1))[0]
    return p.decode(p.FrameParser().feed(board.handle(frame, t))[0])


def move(board, targets, seconds, t=0.0, speeds=None):
    """Send ``targets`` once, keep the host alive; return (peak, final) positions of motor 0."""
    request(board, p.SetTargets(tuple(targets), speeds), t)
    peak_hi, peak_lo = -10 ** 9, 10 ** 9
    end = t + seconds
    while t < end:
        t += PERIOD / 20
        board.advance(t)
        if round(t / PERIOD) != round((t - PERIOD / 20) / PERIOD):
            request(board, p.GetStatus(), t)
        pos = board.motors[0].position
        peak_hi, peak_lo = max(peak_hi, pos), min(peak_lo, pos)
    return peak_hi, peak_lo, board.motors[0].position


@pytest.mark.parametrize('distance', [40, 400, 3000, -3000, 20000])
@pytest.mark.parametrize('kp', [0.01, 0.03])
def test_full_speed_step_overshoots_at_most_3_counts(distance, kp):
    board = BoardLogic([DCMotorPlant()], now=0.0)
    request(board, p.SetGains(p.ALL_MOTORS, kp, 0.0, 0.0, 0.3), 0.0)
    assert request(board, p.Enable(1), 0.0) == p.Ack(p.ENABLE)
    seconds = abs(distance) / 3000.0 + 1.5
    hi, lo, final = move(board, [distance], seconds)
    overshoot = hi - distance if distance > 0 else distance - lo
    assert overshoot <= 3, f'{overshoot} counts past a {distance}-count step'
    assert abs(final - distance) <= p.AT_TARGET_COUNTS


@pytest.mark.parametrize('speed', [3000, 6000, 65535])
def test_travel_limit_never_passed(speed):
    """Targets at the limits, at the board's speed limit and beyond what the motor can do."""
    board = BoardLogic([DCMotorPlant()], now=0.0)
    assert request(board, p.SetLimits(0, -1500, 2500, speed, 2000), 0.0) == p.Ack(p.SET_LIMITS)
    request(board, p.Enable(1), 0.0)
    hi, _, final = move(board, [2500], 3.0)
    assert hi <= 2500, f'{hi - 2500} counts past max_pos'
    _, lo, final = move(board, [-1500], 3.0, t=3.0)
    assert lo >= -1500, f'{-1500 - lo} counts past min_pos'
    assert abs(final + 1500) <= p.AT_TARGET_COUNTS
    assert board.motors[0].faults == 0


def test_setpoint_never_passes_its_target_and_waits_for_the_motor():
    sp = 0.0
    for _ in range(5000):
        sp = next_setpoint(sp, 1000, int(sp), 3000.0, 0.01, 0.001)
        assert sp <= 1000
    assert sp == 1000.0
    # A motor that does not follow holds the setpoint within 1/kp counts of itself.
    sp = 0.0
    for _ in range(100):
        sp = next_setpoint(sp, 1000, 0, 1e6, 0.01, 0.001)
    assert sp == pytest.approx(100.0)
