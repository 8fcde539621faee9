"""The safety state machine, event by event, against the table in safety.py."""

from hedra_driver import safety as s
import pytest


def machine(state):
    """Bring a new machine into ``state`` through events only."""
    m = s.SafetyMachine()
    m.activate()
    if state == s.DISCONNECTED:
        return m
    m.connected()
    if state == s.ENABLED:
        assert m.enable().accepted
    elif state == s.FAULT:
        m.board_fault('DRIVER on a0')
    elif state == s.ESTOP:
        m.estop(True)
    assert m.state == state
    return m


# (start state, event, args, accepted, end state)
TABLE = [
    (s.DISCONNECTED, 'connected', (), True, s.IDLE),
    (s.DISCONNECTED, 'enable', (), False, s.DISCONNECTED),
    (s.DISCONNECTED, 'board_fault', ('x',), True, s.DISCONNECTED),
    (s.DISCONNECTED, 'estop', (True,), True, s.ESTOP),
    (s.IDLE, 'enable', (), True, s.ENABLED),
    (s.IDLE, 'link_lost', (), True, s.DISCONNECTED),
    (s.IDLE, 'board_fault', ('x',), True, s.FAULT),
    (s.IDLE, 'estop', (True,), True, s.ESTOP),
    (s.IDLE, 'estop', (False,), True, s.IDLE),
    (s.IDLE, 'command', (), False, s.IDLE),
    (s.IDLE, 'clear_fault', (), True, s.IDLE),
    (s.ENABLED, 'disable', (), True, s.IDLE),
    (s.ENABLED, 'link_lost', (), True, s.DISCONNECTED),
    (s.ENABLED, 'board_fault', ('x',), True, s.FAULT),
    (s.ENABLED, 'estop', (True,), True, s.ESTOP),
    (s.ENABLED, 'deactivate', (), True, s.IDLE),
    (s.ENABLED, 'command', (), True, s.ENABLED),
    (s.ENABLED, 'enable', (), True, s.ENABLED),
    (s.ENABLED, 'connected', (), True, s.IDLE),
    (s.FAULT, 'enable', (), False, s.FAULT),
    (s.FAULT, 'clear_fault', (), True, s.IDLE),
    (s.FAULT, 'link_lost', (), True, s.DISCONNECTED),
    (s.FAULT, 'connected', (), True, s.FAULT),
    (s.FAULT, 'estop', (True,), True, s.ESTOP),
    (s.FAULT, 'disable', (), True, s.FAULT),
    (s.ESTOP, 'enable', (), False, s.ESTOP),
    (s.ESTOP, 'clear_fault', (), False, s.ESTOP),
    (s.ESTOP, 'estop', (False,), True, s.ESTOP),
    (s.ESTOP, 'link_lost', (), True, s.ESTOP),
    (s.ESTOP, 'connected', (), True, s.ESTOP),
    (s.ESTOP, 'board_fault', ('x',), True, s.ESTOP),
]


@pytest.mark.parametrize('start,event,args,accepted,end', TABLE,
                         ids=[f'{a}-{b}{c}' for a, b, c, *_ in TABLE])
def test_table(start, event, args, accepted, end):
    m = machine(start)
    result = getattr(m, event)(*args)
    assert result.accepted == accepted
    assert result.before == start
    assert m.state == end == result.after
    if m.state != s.ENABLED:
        assert not m.may_move and not m.motors_on


def test_estop_latches_until_released_and_cleared():
    m = machine(s.ENABLED)
    m.command()
    m.estop(True)
    assert m.state == s.ESTOP and not m.may_move
    assert not m.clear_fault().accepted
    m.estop(False)
    assert m.state == s.ESTOP, 'releasing the button does not clear the latch'
    assert 'released' in m.reason
    assert m.clear_fault().accepted
    assert m.state == s.IDLE, 'clearing never re-enables'


def test_estop_and_fault_both_need_clearing_once():
    m = machine(s.FAULT)
    m.estop(True)
    m.estop(False)
    m.clear_fault()
    assert m.state == s.IDLE


def test_motion_needs_new_command_after_enable():
    m = machine(s.ENABLED)
    assert m.motors_on and not m.may_move
    m.command()
    assert m.may_move
    m.disable()
    m.enable()
    assert not m.may_move, 'a command from before the enable must not move'
    m.command()
    assert m.may_move


def test_reconnect_goes_to_idle_not_enabled():
    m = machine(s.ENABLED)
    m.command()
    m.link_lost('timeout')
    assert m.state == s.DISCONNECTED
    m.connected()
    assert m.state == s.IDLE and not m.motors_on
    m.enable()
    assert not m.may_move
    m.command()
    assert m.may_move


def test_enable_needs_active_node():
    m = machine(s.IDLE)
    m.deactivate()
    r = m.enable()
    assert not r.accepted and 'activate' in r.message
    m.activate()
    assert m.enable().accepted


def test_fault_reason_kept():
    m = machine(s.IDLE)
    m.board_fault('DRIVER on a0')
    m.board_fault('STALL on a1')
    assert m.reason == 'DRIVER on a0'
    assert m.state == s.FAULT
