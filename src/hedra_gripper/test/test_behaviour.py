"""Grasp state machine against synthetic measurement traces."""

import math

from hedra_gripper import behaviour as bh
from hedra_gripper.behaviour import BehaviourConfig, GraspBehaviour, Measurement
import pytest

DT = 0.01
SPRING = 400.0 / 2.3  # N per m of aperture closed, roughly (free-closing tension)


def free_tension(aperture):
    """Stand-in for the model's empty-gripper tension."""
    return SPRING * (0.045 - aperture)


def make(**kw):
    """Build a behaviour with the test's free-tension model."""
    return GraspBehaviour(BehaviourConfig(**kw), free_tension)


def trace(b, t0, apertures, efforts, ok=True, reason=''):
    """Feed a trace; return the outputs."""
    out = []
    for i, (a, f) in enumerate(zip(apertures, efforts)):
        out.append(b.update(Measurement(t0 + i * DT, a, f, ok, reason)))
    return out


def ramp(a0, a1, speed, hold_steps=0):
    """Apertures moving from a0 to a1 at speed (m/s), then holding."""
    n = max(1, int(abs(a1 - a0) / (speed * DT)))
    return [a0 + (a1 - a0) * i / n for i in range(n + 1)] + [a1] * hold_steps


def first_result(outs):
    """Return the first output carrying a result, and its index."""
    for i, o in enumerate(outs):
        if o.result is not None:
            return i, o.result
    return None, None


def test_close_on_nothing_reaches_goal_and_holds():
    b = make()
    assert trace(b, 0.0, [0.045], [0.0])[0].state == bh.OPEN
    b.start(0.01, 0.0, 10.0)
    aps = ramp(0.045, 0.0, 0.06)
    outs = trace(b, 0.02, aps, [free_tension(a) for a in aps])
    assert outs[1].state == bh.CLOSING
    # the command leads the measurement by closing_lead (at rest), never past the goal,
    # and by at most another closing_lead while the jaws move (feedback delay)
    assert outs[0].command == pytest.approx(outs[0].position - 0.0015)
    assert all(o.position - 0.003 - 1e-12 <= o.command < o.position - 0.0015 + 1e-12
               for o in outs[1:] if o.state == bh.CLOSING and o.command > 0.0)
    i, res = first_result(outs)
    assert res.outcome == bh.SUCCEEDED and res.reached_goal and not res.stalled
    assert res.position <= 0.002
    assert outs[i].state == bh.HOLDING and not outs[i].object_detected


def test_slow_approach_with_spring_load_is_not_a_stall():
    b = make()
    trace(b, 0.0, [0.010], [free_tension(0.010)])
    b.start(0.01, 0.0, 10.0)
    aps = ramp(0.010, 0.0, 0.003, hold_steps=0)  # slower than the stall speed
    outs = trace(b, 0.02, aps, [free_tension(a) for a in aps])
    _, res = first_result(outs)
    assert res.reached_goal and not res.stalled


def test_close_on_object_stalls_after_timeout():
    b = make(stall_timeout=0.25)
    trace(b, 0.0, [0.045], [0.0])
    b.start(0.0, 0.0, 15.0)
    aps = ramp(0.045, 0.030, 0.06, hold_steps=60)
    efforts = [free_tension(a) + (8.0 if a <= 0.030 else 0.0) for a in aps]
    outs = trace(b, 0.01, aps, efforts)
    i, res = first_result(outs)
    stop = aps.index(0.030)
    assert res.outcome == bh.SUCCEEDED and res.stalled and not res.reached_goal
    assert res.position == pytest.approx(0.030)
    # not before the speed has settled and stall_timeout has run
    assert (i - stop) * DT >= 0.25
    assert (i - stop) * DT < 0.25 + 0.2
    assert outs[i].state == bh.STALLED and outs[i].object_detected
    assert outs[i].command == pytest.approx(0.030 - 0.0015)  # keeps squeezing
    later = trace(b, 2.0, [0.030], [efforts[-1]])[0]
    assert later.state == bh.STALLED and later.command == pytest.approx(0.0285)


def test_stall_on_max_effort_alone():
    b = make(stall_effort_threshold=100.0)
    trace(b, 0.0, [0.030], [free_tension(0.030)])
    b.start(0.0, 0.0, 4.0)
    outs = trace(b, 0.01, [0.030] * 60, [3.7] * 60)  # 0.9 * 4 N reached, no motion
    _, res = first_result(outs)
    assert res is not None and res.stalled


def test_disallowed_stall_aborts():
    b = make(allow_stalling=False)
    trace(b, 0.0, [0.030], [0.0])
    b.start(0.0, 0.0, 15.0)
    outs = trace(b, 0.01, [0.030] * 60, [free_tension(0.03) + 8.0] * 60)
    i, res = first_result(outs)
    assert res.outcome == bh.ABORTED and res.stalled and 'allow_stalling' in res.message
    assert outs[i].command == pytest.approx(0.030)  # stops where it is


def test_release_after_grasp():
    b = make()
    trace(b, 0.0, [0.030], [0.0])
    b.start(0.0, 0.0, 15.0)
    trace(b, 0.01, [0.030] * 60, [free_tension(0.03) + 8.0] * 60)
    assert b.state == bh.STALLED
    b.start(1.0, 1.0, 15.0)  # clamped to fully open
    aps = ramp(0.030, 0.045, 0.05)
    outs = trace(b, 1.01, aps, [free_tension(a) for a in aps])
    assert outs[0].state == bh.OPENING and outs[0].command == pytest.approx(0.045)
    i, res = first_result(outs)
    assert res.outcome == bh.SUCCEEDED and res.reached_goal
    assert outs[i].state == bh.RELEASED


def test_preempt_returns_aborted_old_goal():
    b = make()
    trace(b, 0.0, [0.045], [0.0])
    assert b.start(0.0, 0.0, 10.0) is None
    trace(b, 0.01, [0.044, 0.043], [0.2, 0.4])
    old = b.start(0.05, 0.040, 10.0)
    assert old.outcome == bh.ABORTED and 'preempted' in old.message
    outs = trace(b, 0.06, ramp(0.043, 0.040, 0.05), [0.5] * 10)
    _, res = first_result(outs)
    assert res.reached_goal and res.position == pytest.approx(0.040, abs=0.002)


def test_cancel_stops_where_it_is():
    b = make()
    trace(b, 0.0, [0.045], [0.0])
    b.start(0.0, 0.0, 10.0)
    trace(b, 0.01, [0.040, 0.035], [1.0, 2.0])
    res = b.cancel(0.03)
    assert res.outcome == bh.CANCELED and not b.active
    out = trace(b, 0.04, [0.034], [2.0])[0]
    assert out.command == pytest.approx(0.035) and out.result is None
    assert b.cancel(0.05) is None


def test_fault_aborts_with_reason_and_recovers():
    b = make()
    trace(b, 0.0, [0.045], [0.0])
    b.start(0.0, 0.0, 10.0)
    outs = trace(b, 0.01, [0.04, 0.039], [1.0, 1.0], ok=False, reason='driver in FAULT')
    assert outs[0].state == bh.FAULT and math.isnan(outs[0].command)
    assert outs[0].result.outcome == bh.ABORTED and outs[0].result.message == 'driver in FAULT'
    assert outs[1].result is None
    assert trace(b, 0.1, [0.039], [1.0])[0].state == bh.HOLDING


def test_goal_timeout_aborts():
    b = make(goal_timeout=0.5)
    trace(b, 0.0, [0.045], [0.0])
    b.start(0.0, 0.0, 10.0)
    outs = trace(b, 0.01, ramp(0.045, 0.040, 0.001), [0.0] * 200)  # crawls, no load
    _, res = first_result(outs)
    assert res.outcome == bh.ABORTED and 'not reached' in res.message


@pytest.mark.parametrize('target, effort', [(math.nan, 1.0), (0.01, 0.0), (0.01, -2.0)])
def test_invalid_goal_rejected(target, effort):
    with pytest.raises(ValueError):
        make().start(0.0, target, effort)


def test_invalid_config_rejected():
    with pytest.raises(ValueError):
        make(stall_timeout=-1.0)
    with pytest.raises(ValueError):
        make(open_aperture=0.0, closed_aperture=0.01)


def test_hold_backs_off_above_max_effort_and_squeezes_again_below():
    b = make(effort_time_constant=0.0)
    trace(b, 0.0, [0.030], [0.0])
    b.start(0.0, 0.0, 6.0)
    outs = trace(b, 0.01, [0.030] * 60, [5.5] * 60)  # 0.9 * 6 N: stall on max_effort
    i, res = first_result(outs)
    assert res.stalled
    squeeze = outs[i].command
    over = trace(b, 0.61, [0.030] * 20, [9.0] * 20)  # the board overshoots: back off
    rate = min(0.01, b.config.hold_gain * (9.0 - 0.9 * 6.0))  # toward the band's middle
    assert over[-1].command == pytest.approx(squeeze + 20 * DT * rate)
    assert all(o.state == bh.STALLED for o in over)
    mid = trace(b, 0.81, [0.030] * 20, [5.5] * 20)   # within the band: hold still
    assert mid[-1].command == pytest.approx(over[-1].command)
    under = trace(b, 1.01, [0.030] * 200, [2.0] * 200)  # too little: squeeze back
    # back in, but never more than hold_squeeze inside the stall point
    assert under[-1].command == pytest.approx(0.030 - b.config.hold_squeeze)
    assert under[-1].command <= squeeze
    fault = trace(b, 3.01, [0.030], [2.0], ok=False, reason='x')[0]
    assert math.isnan(fault.command)
    assert math.isnan(trace(b, 3.02, [0.030] * 5, [2.0] * 5)[-1].command)  # no re-squeeze


def test_no_speed_lead_once_the_tension_rises_toward_the_limit():
    """The speed part of the lead is for free motion; in contact it would crush the object."""
    b = make()
    trace(b, 0.0, [0.045], [0.0])
    b.start(0.01, 0.0, 4.0)
    aps = ramp(0.045, 0.030, 0.04)  # closing freely at 40 mm/s
    outs = trace(b, 0.02, aps, [0.5] * len(aps))
    free = outs[-1]
    assert free.command == pytest.approx(free.position - 0.003)  # lead + speed lead
    t = 0.02 + len(aps) * DT
    contact = trace(b, t, [aps[-1] - 0.0004], [0.5 * 0.9 * 4.0])[0]  # half the force limit
    assert contact.state == bh.CLOSING
    assert contact.command == pytest.approx(contact.position - 0.0015)  # closing_lead only
