"""
BoardLogic's position loop slows into its target: no overshoot, never past a travel limit.

A setpoint that stops dead at full speed left the motor 11-12 counts past its target (past
a travel limit too, which PROTOCOL.md forbids); these tests hold the bound of 3 counts and
the limit itself, with the default gains and with stiffer ones.  A load that pulls the
motor along (a cable tension on an unwinding spool: the mock board's ``load`` command, the
sim board's tendons) carried it load/kp counts past (10-20 counts at 0.1-0.2 of stall
torque) on the first move after ENABLE, before any integral held it, and for good with
ki = 0; the tests with a load failed so.
"""

from hedra_driver import protocol as p
from hedra_driver.board import BoardLogic, next_setpoint
from hedra_driver.plant import DCMotorPlant
import pytest

PERIOD = 0.02  # s between host requests (the watchdog stays fed)


def request(board, msg, t):
    frame = p.FrameParser().feed(p.encode(msg, 1))[0]
    return p.decode(p.FrameParser().feed(board.handle(frame, t))[0])


def loaded_board(load, kp=0.01, ki=0.0, limits=None):
    """Return an enabled one-motor board whose motor carries ``load`` (fraction of stall)."""
    plant = DCMotorPlant()
    plant.external_load = load
    board = BoardLogic([plant], now=0.0)
    assert request(board, p.SetGains(p.ALL_MOTORS, kp, ki, 0.0, 1.0), 0.0) == \
        p.Ack(p.SET_GAINS)
    if limits:
        assert request(board, p.SetLimits(0, *limits, 3000, 2000), 0.0) == p.Ack(p.SET_LIMITS)
    assert request(board, p.Enable(1), 0.0) == p.Ack(p.ENABLE)
    return board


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


@pytest.mark.parametrize('distance', [40, 400, -3000])
@pytest.mark.parametrize('load', [0.1, -0.1, 0.2, -0.2])
@pytest.mark.parametrize('kp,ki', [(0.01, 0.0), (0.01, 0.05), (0.03, 0.0), (0.03, 0.05)])
def test_first_move_after_enable_under_a_load_overshoots_at_most_3_counts(
        distance, load, kp, ki):
    """
    The first full-speed move after ENABLE, with a load pulling along or holding back.

    A load pulling along (its sign opposite the move's) carries the motor ahead of its
    setpoint; the setpoint slows by the motor's distance left and waits for it.
    """
    board = loaded_board(load, kp, ki)
    hi, lo, final = move(board, [distance], abs(distance) / 3000.0 + 2.5)
    overshoot = hi - distance if distance > 0 else distance - lo
    assert overshoot <= 3, f'{overshoot} counts past a {distance}-count step, load {load}'
    if ki > 0 or load * distance < 0:  # held back with no integral: short of it, load/kp
        assert abs(final - distance) <= p.AT_TARGET_COUNTS, final - distance
    assert board.motors[0].faults == 0


@pytest.mark.parametrize('ki', [0.0, 0.05])
def test_travel_limit_under_a_load_pulling_past_it(ki):
    """
    A load pulling toward the limit: at most 1 count past it.

    With ki = 0.05 and no load the integral used to creep the motor 1 count past; a load of
    0.15 of stall torque carried it 15 counts past (for good with ki = 0).  With ki = 0 the
    motor now rests on the count boundary at the limit (it reads 1 count past now and then);
    with an integral it ends on the limit.
    """
    for target, load in ((2500, -0.15), (-1500, 0.15), (2500, 0.0), (-1500, 0.0)):
        board = loaded_board(load, ki=ki, limits=(-1500, 2500))
        hi, lo, final = move(board, [target], 3.0)
        past = hi - 2500 if target > 0 else -1500 - lo
        assert past <= (1 if load else 0), f'{past} counts past {target}, load {load}'
        off = abs(final - target)
        assert off <= (1 if load and not ki else 0), f'ends {off} counts off, load {load}'
        assert board.motors[0].faults == 0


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


def test_target_set_between_the_setpoint_and_a_blocked_motor_is_gone_to():
    """
    A gripper squeezing an object: the host lowers the target below the setpoint.

    The motor, held back by the object, is on the far side of the new target from the
    setpoint, as a motor carried past a target by a load would be; but it set out toward
    the target, so the setpoint goes to the target (duty kp x 50) rather than wait there
    and squeeze at full duty (the first version of the waiting setpoint latched
    OVERCURRENT in hedra_gripper's soft-ball grasp).
    """
    plant = DCMotorPlant()
    plant.stalled = True  # the object
    board = BoardLogic([plant], now=0.0)
    assert request(board, p.SetLimits(0, -1500, 2500, 3000, 5000), 0.0) == p.Ack(p.SET_LIMITS)
    assert request(board, p.Enable(1), 0.0) == p.Ack(p.ENABLE)
    move(board, [200], 0.3)
    assert board.motors[0].setpoint == pytest.approx(100.0)  # 1/kp ahead of the motor
    move(board, [50], 0.3, t=0.3)
    m = board.motors[0]
    assert m.setpoint == 50.0 and m.duty == pytest.approx(0.5, abs=0.01), (m.setpoint, m.duty)
