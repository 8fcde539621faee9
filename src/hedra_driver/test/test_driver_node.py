"""driver_node against the mock board over a real pty: tracking, every safety rule, faults."""

import copy
import time

from hedra_driver import protocol as p
from hedra_msgs.msg import ActuatorCommand, BoardStatus, CableCommand
from lifecycle_msgs.msg import Transition
from node_rig import CALIBRATION, NODE_BOUNDS, Rig
import pytest
from rclpy.lifecycle import TransitionCallbackReturn

REST = {'a0': 0.30, 'a1': 0.30, 'a2': 0.30}
GOAL = {'a0': 0.295, 'a1': 0.305, 'a2': 0.2975}


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


def at(rig, lengths, tol=3):
    """Check the named motors are within ``tol`` counts of the lengths, and at rest."""
    motors = rig.board.status().motors
    by_name = rig.node.calibration.by_name()
    return all(abs(motors[by_name[n].motor].position - rig.counts(n, v)) <= tol and
               abs(motors[by_name[n].motor].velocity) < 30 for n, v in lengths.items())


def enable_and_move(rig, lengths=GOAL):
    assert rig.enable().success
    rig.cable(lengths)
    rig.spin_until(lambda: at(rig, lengths), 5.0, 'targets reached')


def latest_status(rig):
    return rig.statuses[-1][1] if rig.statuses else None


# ------------------------------------------------------------------ lifecycle

def test_lifecycle_over_change_state_service(rig):
    assert rig.get_state() == 'unconfigured'
    assert rig.change_state(Transition.TRANSITION_CONFIGURE)
    assert rig.get_state() == 'inactive'
    assert rig.node.link.connected
    assert not rig.enable().success, 'enable must need an active node'
    assert rig.change_state(Transition.TRANSITION_ACTIVATE)
    assert rig.get_state() == 'active'
    assert not any(rig.enabled()), 'activate must not enable the motors'
    enable_and_move(rig)
    assert rig.change_state(Transition.TRANSITION_DEACTIVATE)
    assert not any(rig.enabled()), 'deactivate must stop the motors'
    assert rig.change_state(Transition.TRANSITION_CLEANUP)
    assert rig.get_state() == 'unconfigured'
    assert rig.node.link is None


def test_configure_fails_without_board(tmp_path):
    r = Rig(tmp_path, start_board=False, connect_timeout=0.3)
    try:
        assert r.node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert r.node.link is None
    finally:
        r.close()


def test_configure_refuses_wrong_protocol(tmp_path):
    r = Rig(tmp_path, board_kwargs={'protocol_version': 2}, connect_timeout=0.3)
    try:
        assert r.node.trigger_configure() == TransitionCallbackReturn.FAILURE
    finally:
        r.close()


def test_configure_refuses_invalid_calibration(tmp_path):
    cal = copy.deepcopy(CALIBRATION)
    cal['actuators']['a1']['counting_mode'] = 'x3'
    r = Rig(tmp_path, calibration=cal)
    try:
        assert r.node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert r.node.link is None
    finally:
        r.close()


# ------------------------------------------------------------------ tracking

def test_tracks_cable_command_and_publishes_state(rig):
    rig.up()
    assert rig.enable().success
    rig.cable(GOAL)
    rig.spin_until(lambda: at(rig, GOAL), 5.0, 'targets reached')
    rig.spin_for(0.1)
    js = rig.joints[-1]
    assert js.name == ['a0', 'a1', 'a2', 'gripper']
    for name, length in GOAL.items():
        assert js.position[js.name.index(name)] == pytest.approx(length, abs=5e-5)
    assert len(js.velocity) == 4 and len(js.effort) == 4
    st = latest_status(rig)
    assert st.driver_state == 'ENABLED' and st.link_state == BoardStatus.LINK_CONNECTED
    assert st.motor_names == ['a0', 'a1', 'a2', 'gripper']
    assert st.protocol_version == 1 and st.firmware_version == '0.1.0'
    assert st.frames_sent > 10 and st.frames_received > 10
    rig.spin_until(lambda: rig.diagnostics, 3.0, 'diagnostics')
    diag = rig.diagnostics[-1].status[0]
    assert diag.message.startswith('ENABLED')
    assert {kv.key for kv in diag.values} >= {'crc_errors', 'timeouts', 'a0.faults'}


def test_rate_limited_to_max_cable_speed(rig):
    rig.up()
    rig.board.keep_requests = True
    assert rig.enable().success
    rig.board.requests.clear()
    start = time.monotonic()
    rig.cable({'a0': 0.29, 'a1': 0.30, 'a2': 0.30})  # 1 cm at 0.03 m/s: >= 0.33 s
    rig.spin_until(lambda: at(rig, {'a0': 0.29}), 5.0, 'a0 reached')
    assert time.monotonic() - start >= 0.3
    targets = [p.decode(f).targets[0] for f in rig.board.requests if f.type == p.SET_TARGETS]
    speed = rig.node.calibration.by_name()['a0'].speed_to_counts(0.03)
    steps = [b - a for a, b in zip(targets, targets[1:])]
    assert max(steps) <= speed * 0.1 + 1, 'a target step faster than the speed limit'
    assert len(targets) > 10


def test_clamps_to_travel_limits(rig):
    rig.up()
    assert rig.enable().success
    rig.cable({'a0': 0.20, 'a1': 0.40, 'a2': 0.30})
    limits = {'a0': 0.29, 'a1': 0.31}
    rig.spin_until(lambda: at(rig, limits), 5.0, 'clamped targets reached')
    rig.spin_for(0.2)
    assert at(rig, limits)


def test_gripper_actuator_command_counts_and_length(rig):
    rig.up()
    assert rig.enable().success
    rig.actuator(['gripper'], [800], kind=ActuatorCommand.KIND_COUNTS, max_currents=[0.8])
    rig.spin_until(lambda: abs(rig.positions()[3] - 800) <= 3, 5.0, 'gripper counts')
    rig.actuator(['gripper', 'nonexistent'], [0.099, 1.0])
    target = rig.counts('gripper', 0.099)
    rig.spin_until(lambda: abs(rig.positions()[3] - target) <= 3, 5.0, 'gripper length')
    assert rig.positions()[:3] == [0, 0, 0], 'cable actuators must hold'


# ------------------------------------------------------------------ bad commands

def test_no_motion_without_enable_or_before_new_command(rig):
    rig.up()
    rig.cable(GOAL)  # IDLE: ignored
    rig.spin_for(0.3)
    assert rig.positions() == [0, 0, 0, 0]
    assert rig.enable().success
    rig.spin_for(0.4)  # enabled, but the command came before the enable
    assert rig.positions() == [0, 0, 0, 0] and all(rig.enabled())
    rig.cable(GOAL)
    rig.spin_until(lambda: at(rig, GOAL), 5.0, 'moves after a new command')


@pytest.mark.parametrize('case', ['stale', 'unstamped', 'not_ok', 'missing', 'nan',
                                  'mismatch', 'future'])
def test_invalid_cable_command_never_moves(rig, case):
    rig.up()
    assert rig.enable().success
    if case == 'stale':
        rig.cable(GOAL, age=2.0)
    elif case == 'future':
        rig.cable(GOAL, age=-2.0)
    elif case == 'unstamped':
        msg = CableCommand(actuator_names=list(GOAL), actuator_rest_lengths=list(GOAL.values()))
        rig.cable_pub.publish(msg)
    elif case == 'not_ok':
        rig.cable(GOAL, status=CableCommand.UNREACHABLE)
    elif case == 'missing':
        rig.cable({'a0': 0.295, 'a1': 0.305})
    elif case == 'nan':
        rig.cable({'a0': float('nan'), 'a1': 0.305, 'a2': 0.30})
    elif case == 'mismatch':
        rig.cable(GOAL, names=['a0', 'a1', 'a2', 'a3'])
    rig.spin_for(0.5)
    assert rig.positions() == [0, 0, 0, 0]
    assert not rig.node.safety.may_move
    # a valid command still works afterwards
    rig.cable(GOAL)
    rig.spin_until(lambda: at(rig, GOAL), 5.0, 'valid command followed')


def test_unknown_names_ignored_known_followed(rig):
    rig.up()
    assert rig.enable().success
    rig.cable(dict(GOAL, a7=0.3))
    rig.spin_until(lambda: at(rig, GOAL), 5.0, 'followed despite an unknown name')


def test_invalid_actuator_command_never_moves(rig):
    rig.up()
    assert rig.enable().success
    rig.actuator(['gripper'], [500, 600], kind=ActuatorCommand.KIND_COUNTS)
    rig.actuator(['gripper'], [500], kind=7)
    rig.actuator(['gripper'], [500], kind=ActuatorCommand.KIND_COUNTS, max_speeds=[1, 2])
    rig.actuator(['nope'], [500], kind=ActuatorCommand.KIND_COUNTS)
    rig.actuator(['gripper'], [500], kind=ActuatorCommand.KIND_COUNTS, age=3.0)
    rig.spin_for(0.5)
    assert rig.positions() == [0, 0, 0, 0]


# ------------------------------------------------------------------ faults and e-stop

def test_board_fault_disables_and_latches_until_clear(rig):
    rig.up()
    enable_and_move(rig)
    rig.board.driver_fault(1)
    rig.spin_until(lambda: rig.state() == 'FAULT', 5.0, 'FAULT')
    assert 'DRIVER on a1' in rig.node.safety.reason
    rig.spin_until(lambda: not any(rig.enabled()), 3.0, 'all motors disabled')
    assert not rig.enable().success
    res = rig.clear_fault()
    assert not res.success and 'DRIVER' in res.message, 'SF still asserted'
    rig.board.driver_fault(1, False)
    assert rig.clear_fault().success
    assert rig.state() == 'IDLE'
    assert not any(rig.enabled())
    here = rig.positions()
    assert rig.enable().success
    rig.spin_for(0.3)
    assert rig.positions() == pytest.approx(here, abs=3), 'moved without a new command'
    rig.cable(REST)
    rig.spin_until(lambda: at(rig, REST), 5.0, 'moves after clear, enable, command')


def test_stall_fault(rig):
    rig.up()
    assert rig.enable().success
    rig.board.stall(0)
    rig.cable({'a0': 0.29, 'a1': 0.30, 'a2': 0.30})
    rig.spin_until(lambda: rig.state() == 'FAULT', 4.0, 'stall FAULT')
    assert 'STALL on a0' in rig.node.safety.reason


def test_estop_latches(rig):
    rig.up()
    assert rig.enable().success
    rig.cable({'a0': 0.29, 'a1': 0.31, 'a2': 0.30})
    rig.spin_for(0.15)
    rig.estop(True)
    rig.spin_until(lambda: rig.state() == 'ESTOP', 3.0, 'ESTOP')
    rig.spin_until(lambda: not any(rig.enabled()), 3.0, 'motors off')
    rig.spin_for(0.15)  # let them coast to rest (tau 20 ms)
    stopped = rig.positions()
    rig.cable(GOAL)
    rig.spin_for(0.3)
    assert rig.positions() == pytest.approx(stopped, abs=2)
    assert not rig.enable().success
    assert not rig.clear_fault().success, 'clear while the e-stop is pressed'
    rig.estop(False)
    rig.spin_for(0.1)
    assert rig.state() == 'ESTOP', 'release alone does not clear'
    assert rig.clear_fault().success and rig.state() == 'IDLE'
    assert rig.enable().success
    rig.cable(GOAL)
    rig.spin_until(lambda: at(rig, GOAL), 5.0, 'moves again')


def test_host_silence_trips_board_watchdog(rig):
    rig.up()
    enable_and_move(rig)
    deadline = time.monotonic() + 10.0  # the rig's watchdog: 2 s
    while not rig.board.status().watchdog_tripped and time.monotonic() < deadline:
        time.sleep(0.05)  # the node does not spin: no frame reaches the board
    st = rig.board.status()
    assert st.watchdog_tripped
    assert all(not m.enabled and m.faults & p.FAULT_WATCHDOG for m in st.motors)
    rig.spin_until(lambda: rig.state() == 'FAULT', 5.0, 'FAULT after watchdog')
    assert 'WATCHDOG' in rig.node.safety.reason


# ------------------------------------------------------------------ link loss

def test_link_loss_reported_reconnects_and_stays_disabled(rig):
    rig.up()
    enable_and_move(rig)
    rig.statuses.clear()
    t0 = time.monotonic()
    rig.board.hangup(0.6)
    rig.spin_until(lambda: any(m.driver_state == 'DISCONNECTED' for _, m in rig.statuses),
                   2.0, 'DISCONNECTED reported')
    reported = next(t for t, m in rig.statuses if m.driver_state == 'DISCONNECTED')
    assert reported - t0 < 0.2, f'link loss reported after {reported - t0:.3f} s'
    rig.spin_until(lambda: rig.state() == 'IDLE', 5.0, 'reconnected')
    assert rig.node.link.reconnects == 1
    assert not any(rig.enabled())
    rig.cable(GOAL)  # not enabled: ignored
    rig.spin_for(0.3)
    assert rig.positions() == [0, 0, 0, 0], 'rebooted board must not move'
    assert rig.enable().success
    rig.spin_for(0.3)
    assert rig.positions() == [0, 0, 0, 0], 'moved before a new command'
    rig.cable(GOAL)
    rig.spin_until(lambda: at(rig, GOAL), 5.0, 'moves after enable and a new command')
    assert latest_status(rig).reconnects == 1


def test_silent_board_link_loss_and_watchdog_clear(rig):
    rig.up()
    enable_and_move(rig)
    rig.board.silence(1.5)  # beyond the rig's silence bound, 0.3 s x 3
    rig.spin_until(lambda: rig.state() == 'DISCONNECTED', 5.0, 'DISCONNECTED')
    rig.spin_until(lambda: rig.state() == 'IDLE', 5.0, 'reconnected to IDLE')
    st = rig.board.status()
    assert not any(m.enabled or m.faults for m in st.motors)
    assert rig.node.link.timeouts >= 3


def test_board_reboot_detected(rig):
    rig.up()
    enable_and_move(rig)
    rig.board.reboot()
    rig.spin_until(lambda: rig.state() == 'DISCONNECTED', 5.0, 'reset detected')
    rig.spin_until(lambda: rig.state() == 'IDLE', 5.0, 'reconnected')
    assert not any(rig.enabled())


def test_noisy_link_keeps_working(rig):
    rig.up()
    rig.board.set_byte_faults(drop=0.001, corrupt=0.001)
    enable_and_move(rig)


# ------------------------------------------------------------------ home

def test_home_zeroes_encoders_only_when_idle(rig):
    rig.up()
    enable_and_move(rig)
    res = rig.home()
    assert not res.success and 'IDLE' in res.message
    assert rig.enable(False).success
    rig.spin_for(0.2)  # coast to rest
    assert rig.positions() != [0, 0, 0, 0]
    assert rig.home().success
    rig.spin_for(0.05)
    assert rig.positions() == pytest.approx([0, 0, 0, 0], abs=1)
    js = rig.joints[-1]
    assert js.position[0] == pytest.approx(0.30, abs=2e-5), 'reference rest length at 0'


def test_status_keeps_its_rate_beside_slow_exchanges(tmp_path):
    """On a multi-threaded executor, publishing does not wait behind slow board replies."""
    from hedra_common.executors import HandOverExecutor
    rig = Rig(tmp_path, cycle_rate=20.0, status_rate=20.0, reply_timeout=0.5)
    try:
        rig.executor = HandOverExecutor(num_threads=3, context=rig.ctx)
        rig.executor.add_node(rig.node)
        rig.executor.add_node(rig.peer)
        rig.up()
        rig.spin_until(lambda: rig.joints, 5.0, 'first joint state')
        rig.board.set_reply_delay(0.2)  # each exchange now blocks its callback for 0.2 s
        rig.spin_for(0.5)
        start = len(rig.joints)
        rig.spin_for(2.0)
        # 20 Hz for 2 s is 40; behind 0.2 s exchanges in one callback group it would be
        # at most 10.
        assert len(rig.joints) - start >= 20
    finally:
        rig.board.set_reply_delay(0.0)
        rig.close()


# ------------------------------------------------------------------ split-phase serial I/O

def record_writes(rig):
    """Record (time, type, requests in flight) of every frame the driver writes."""
    writes = []
    link = rig.node.link
    link.on_write = lambda wire, t: writes.append((t, wire[3], link.in_flight))
    return writes


def board_targets(rig):
    return [m.target for m in rig.board.logic.motors]


def test_command_written_at_once_not_at_the_next_cycle(tmp_path):
    """A 1 Hz cycle: the command's SET_TARGETS goes out long before the next tick."""
    rig = Rig(tmp_path, cycle_rate=1.0, watchdog_ms=5000)
    try:
        rig.up()
        assert rig.enable().success
        # After one cycle (the rate limiter steps from the last send, not from nothing)
        rig.spin_until(lambda: rig.node.session.last_cycle is not None, 1.5, 'first cycle')
        rig.spin_for(0.05)
        writes = record_writes(rig)
        t0 = time.monotonic()
        rig.cable(GOAL)
        rig.spin_until(lambda: any(k == p.SET_TARGETS for _, k, _ in writes), 0.9,
                       'SET_TARGETS written before the next 1 Hz cycle')
        t_write = next(t for t, k, _ in writes if k == p.SET_TARGETS)
        assert t_write - t0 < 0.5
        # The board got it: its targets moved toward the goal (rate-limited step).
        rest = [rig.counts(n, REST[n]) for n in ('a0', 'a1', 'a2')]
        rig.spin_until(lambda: board_targets(rig)[:3] != rest, 0.5, 'board targets changed')
        assert rig.node.link.timeouts == 0
    finally:
        rig.close()


def test_command_does_not_wait_for_the_reply_in_flight(tmp_path):
    """With slow replies the command is written while the cycle's request is unanswered."""
    rig = Rig(tmp_path, cycle_rate=5.0, watchdog_ms=2000, reply_timeout=0.5, retries=0)
    try:
        rig.up()
        assert rig.enable().success
        rig.board.set_reply_delay(0.15)
        writes = record_writes(rig)
        rig.spin_until(lambda: rig.node.link.in_flight == 1, 2.0, 'a cycle request in flight')
        rig.cable(GOAL)
        rig.spin_until(lambda: any(k == p.SET_TARGETS for _, k, _ in writes), 1.0,
                       'SET_TARGETS written')
        _, _, in_flight = next(w for w in writes if w[1] == p.SET_TARGETS)
        assert in_flight == 2, 'written while the earlier request still waited for its reply'
        # Replies are still matched: both answered, none timed out, the motors get there.
        rig.spin_until(lambda: rig.node.link.in_flight == 0 or
                       rig.node.link.frames_received >= rig.node.link.frames_sent - 1,
                       1.0, 'replies matched')
        rig.spin_until(lambda: at(rig, GOAL, tol=5), 6.0, 'targets reached with slow replies')
        assert rig.node.link.timeouts == 0 and rig.node.link.reconnects == 0
        assert rig.state() == 'ENABLED'
    finally:
        rig.board.set_reply_delay(0.0)
        rig.close()


def test_link_loss_with_a_write_in_flight_reported_and_nothing_moves(tmp_path):
    """The node's own bounds (40 ms x 3): the loss is reported within 0.2 s of the write."""
    rig = Rig(tmp_path, **NODE_BOUNDS)
    try:
        link_loss_with_a_write_in_flight(rig)
    finally:
        rig.close()


def link_loss_with_a_write_in_flight(rig):
    rig.up()
    enable_and_move(rig)
    settled = rig.positions()
    writes = record_writes(rig)
    rig.statuses.clear()
    rig.board.silence(0.6)  # the board drops what it gets from now on and answers nothing
    far = {'a0': 0.305, 'a1': 0.295, 'a2': 0.305}
    rig.cable(far)
    rig.spin_until(lambda: any(k == p.SET_TARGETS for _, k, _ in writes), 1.0,
                   'SET_TARGETS written')
    t_write = next(t for t, k, _ in writes if k == p.SET_TARGETS)
    rig.spin_until(lambda: any(m.driver_state == 'DISCONNECTED' for _, m in rig.statuses),
                   1.0, 'DISCONNECTED reported')
    reported = next(t for t, m in rig.statuses if m.driver_state == 'DISCONNECTED')
    assert reported - t_write < 0.2, f'link loss reported {reported - t_write:.3f} s after'
    assert rig.positions() == pytest.approx(settled, abs=3), 'the lost targets moved a motor'
    lost_at = time.monotonic()
    rig.spin_until(lambda: rig.state() == 'IDLE', 5.0, 'reconnected')
    rig.spin_for(0.3)
    assert not any(rig.enabled())
    assert rig.positions() == pytest.approx(settled, abs=3)
    assert not [t for t, k, _ in writes if k == p.SET_TARGETS and t > lost_at], \
        'targets sent after the loss without ~/enable and a new command'


def test_silence_of_a_second_reconnects_to_idle_and_stays_there(tmp_path):
    """The reconnect clears the board's watchdog trip: IDLE, not FAULT (WATCHDOG)."""
    rig = Rig(tmp_path, watchdog_ms=500)
    try:
        silence_reconnects_to_idle(rig)
    finally:
        rig.close()


def silence_reconnects_to_idle(rig):
    rig.up()
    enable_and_move(rig)
    rig.board.silence(1.5)  # beyond the silence bound (0.9 s) and the watchdog (0.5 s)
    rig.spin_until(lambda: rig.state() == 'DISCONNECTED', 5.0, 'DISCONNECTED')
    rig.spin_until(lambda: rig.state() == 'IDLE', 10.0, 'reconnected to IDLE')
    rig.spin_for(0.5)
    assert rig.state() == 'IDLE', rig.node.safety.reason
    assert not latest_status(rig).watchdog_tripped


def test_status_fields_mean_what_board_status_msg_says(rig):
    """Fresh link: no watchdog trip; counters never go back; no board: LINK_DISCONNECTED."""
    rig.spin_for(0.4)  # the board's own watchdog runs out before the driver connects
    rig.up()
    rig.spin_for(0.3)
    first = latest_status(rig)
    assert first.link_state == BoardStatus.LINK_CONNECTED and not first.watchdog_tripped
    rig.board.set_byte_faults(corrupt=0.05)
    rig.spin_for(1.0)
    rig.board.set_byte_faults()
    assert rig.change_state(Transition.TRANSITION_DEACTIVATE)
    assert rig.change_state(Transition.TRANSITION_CLEANUP)
    before = rig.node.board_status()
    assert before.crc_errors > 0
    rig.up()
    rig.board.reboot()  # a reconnect: a new parser on the host
    rig.spin_until(lambda: latest_status(rig).reconnects >= 1 and rig.state() == 'IDLE', 10.0,
                   'reconnected')
    after = latest_status(rig)
    for field in ('frames_sent', 'frames_received', 'crc_errors', 'timeouts'):
        assert getattr(after, field) >= getattr(before, field), field
    rig.board.stop()
    rig.statuses.clear()
    rig.spin_until(lambda: any(m.link_state == BoardStatus.LINK_DISCONNECTED
                               for _, m in rig.statuses), 5.0, 'LINK_DISCONNECTED')
