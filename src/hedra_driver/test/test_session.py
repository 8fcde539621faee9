"""
BoardSession without ROS: setup, cycle, reconnect, counters and command checks.

Against the mock board on a real pty (in this process, or in its own for the long noisy-line
run), driven through the session's public methods with the wall clock as ``now``.
"""

import os
import sys
import time

from hedra_common.board_process import BoardProcess
from hedra_driver import protocol as p
from hedra_driver import safety
from hedra_driver.link import DISCONNECTED, SerialLink
from hedra_driver.mapping import load_calibration
from hedra_driver.mock_board import MockBoard
from hedra_driver.session import BoardSession, SessionSettings
from node_rig import CALIBRATION
import pytest
import yaml

CABLES = ['a0', 'a1', 'a2']


@pytest.fixture
def calibration(tmp_path):
    path = tmp_path / 'calibration.yaml'
    path.write_text(yaml.safe_dump(CALIBRATION))
    return load_calibration(str(path))


@pytest.fixture
def board(tmp_path):
    b = MockBoard(link=str(tmp_path / 'board')).start()
    yield b
    b.stop()


def make_session(calibration, port, **settings):
    settings = dict(dict(port=port, connect_timeout=5.0, reconnect_backoff_initial=0.05,
                         reconnect_backoff_max=0.2), **settings)
    return BoardSession(SessionSettings(**settings), calibration)


def run(session, seconds, until=None, period=0.01):
    """Tick every ``period`` s for ``seconds`` or until ``until()``; return the outcomes."""
    outs = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        outs.append(session.tick(time.monotonic()))
        if until is not None and until():
            break
        time.sleep(period)
    return outs


def lengths_for(calibration, counts):
    by_name = calibration.by_name()
    return [by_name[n].counts_to_length(c) for n, c in zip(CABLES, counts)]


def enable(session):
    out = session.enable(True, time.monotonic())
    assert out.ok, out.message
    assert session.safety.state == safety.ENABLED


def test_reconnect_after_host_silence_ends_idle(calibration, board):
    """The board's watchdog trip from the link loss is cleared: IDLE, not FAULT (WATCHDOG)."""
    s = make_session(calibration, board.link)
    assert s.setup(time.monotonic()).ok
    s.activate()
    enable(s)
    board.silence(1.0)
    run(s, 5.0, until=lambda: s.safety.state == safety.DISCONNECTED)
    assert s.safety.state == safety.DISCONNECTED
    outs = run(s, 10.0, until=lambda: s.connected)
    assert s.connected, [e.text for o in outs for e in o.events]
    run(s, 0.3)  # the next STATUS replies go through the fault checks too
    assert s.safety.state == safety.IDLE, s.safety.reason
    assert not any(m.faults for m in s.snapshot().status.motors)
    assert s.link.reconnects == 1
    s.close()


def test_a_fresh_healthy_link_reports_no_watchdog_trip(calibration, board):
    """A board idle since boot tripped its watchdog on the host's absence, not on motors."""
    time.sleep(0.4)
    assert board.status().watchdog_tripped, 'precondition: tripped before the host came'
    s = make_session(calibration, board.link)
    assert s.setup(time.monotonic()).ok
    snap = s.snapshot()  # the STATUS read last by the setup
    assert not snap.status.watchdog_tripped and snap.driver_state == safety.IDLE
    s.close()


def test_crc_errors_count_for_the_link_s_life(calibration, board):
    s = make_session(calibration, board.link)
    assert s.setup(time.monotonic()).ok
    board.set_byte_faults(corrupt=0.05)
    run(s, 1.0)
    board.set_byte_faults()
    before = s.counters()
    assert before['crc_errors'] > 0
    board.reboot()  # a reset: link lost, then a new handshake and a new parser
    run(s, 10.0, until=lambda: s.link.reconnects >= 1 and s.connected)
    after = s.counters()
    assert s.link.reconnects >= 1
    assert all(after[k] >= before[k] for k in before), (before, after)
    s.close()


def test_no_board_is_disconnected_with_a_hint_at_once(calibration, tmp_path):
    s = make_session(calibration, str(tmp_path / 'nothing'), connect_timeout=10.0)
    t0 = time.monotonic()
    out = s.setup(t0)
    assert not out.ok and time.monotonic() - t0 < 1.0, 'at once, not after connect_timeout'
    assert 'no serial device' in out.message and 'ls /dev/ttyACM*' in out.message
    assert s.snapshot().link_state == DISCONNECTED


def test_forbidden_port_hints_the_dialout_group(calibration, board, monkeypatch):
    monkeypatch.setattr(os, 'access', lambda path, mode: False)
    out = make_session(calibration, board.link).setup(time.monotonic())
    assert not out.ok and 'dialout' in out.message, out.message


def test_a_board_of_another_protocol_fails_setup_at_once(calibration, tmp_path):
    b = MockBoard(link=str(tmp_path / 'board'), protocol_version=2).start()
    try:
        t0 = time.monotonic()
        out = make_session(calibration, b.link, connect_timeout=10.0).setup(t0)
        assert not out.ok and 'protocol version 2' in out.message
        assert time.monotonic() - t0 < 5.0
    finally:
        b.stop()


class FakeBoardPort:
    """A serial port whose board answers HELLO_REQ with a HELLO claiming ``motors`` motors."""

    def __init__(self, motors):
        self.motors = motors
        self.parser = p.FrameParser()
        self.out = b''

    def __call__(self, *args, **kwargs):
        return self

    in_waiting = property(lambda self: len(self.out))

    def read(self, n=1):
        if not self.out:
            time.sleep(0.005)
        data, self.out = self.out[:n], self.out[n:]
        return data

    def write(self, data):
        for frame in self.parser.feed(data):
            if frame.type == p.HELLO_REQ:
                payload = bytes([1, 0, 1, 0, self.motors & 0xFF]) + bytes(6)
                self.out += p.encode_frame(p.HELLO, frame.seq, payload)

    def reset_input_buffer(self):
        pass

    def close(self):
        pass


@pytest.mark.parametrize('motors', [65, 103, 255])
def test_a_hello_claiming_more_than_64_motors_is_refused(motors):
    link = SerialLink('fake', serial_factory=FakeBoardPort(motors), timeout=0.2)
    assert not link.connect(2.0)
    assert f'claims {motors} motors' in link.refused
    assert link.parser.max_payload <= p.MAX_PAYLOAD


def test_command_checks_and_rate_limit_without_ros(calibration, board):
    s = make_session(calibration, board.link)
    assert s.setup(time.monotonic()).ok
    now = time.monotonic()
    out = s.cable_command(CABLES, [0.30] * 3, 0.0, now)
    assert not out.ok and 'driver IDLE (inactive)' in out.message
    s.activate()
    enable(s)
    sent = s.link.frames_sent
    for names, lengths, age, why in [
            (CABLES, [0.30] * 3, None, 'header.stamp not set'),
            (CABLES, [0.30] * 3, 2.0, 'stale'),
            (CABLES[:2], [0.30] * 2, 0.0, "missing actuators ['a2']"),
            (CABLES, [0.30, float('nan'), 0.30], 0.0, 'non-finite'),
            (CABLES, [0.30] * 2, 0.0, '3 names, 2 rest lengths')]:
        out = s.cable_command(names, lengths, age, time.monotonic())
        assert not out.ok and why in out.message, (why, out.message)
    assert s.link.frames_sent == sent and not s.safety.may_move, 'nothing written or armed'
    out = s.actuator_command(['gripper'], [100.0], 'furlongs', [], [], 0.0, time.monotonic())
    assert not out.ok and 'unknown kind furlongs' in out.message
    # A valid command is written at once, rate-limited to max_cable_speed.
    goal = [c + 300 for c in (0, 0, 0)]
    out = s.cable_command(CABLES, lengths_for(calibration, goal), 0.0, time.monotonic())
    assert out.ok and out.frames_written >= 1 and s.safety.may_move
    speed = calibration.by_name()['a0'].speed_to_counts(0.03)
    t0 = time.monotonic()
    run(s, 0.25)
    moved = board.status().motors[0].position
    assert 0 < moved <= speed * (time.monotonic() - t0) + 20
    s.close()


def test_requests_lost_on_their_way_do_not_hold_the_next_one_back(calibration, board):
    """
    Twelve requests in a row fail their CRC at the board (no reply at all): the link holds.

    The host must keep asking at its cycle rather than wait for each lost request to time
    out: twelve unanswered requests at 0.2 s each would leave the board silent far longer
    than the 0.6 s silence bound.  Bounds of 0.2 s per reply and a 2 s watchdog leave a
    loaded machine its stalls.
    """
    s = make_session(calibration, board.link, reply_timeout=0.2, watchdog_ms=2000)
    assert s.setup(time.monotonic()).ok
    s.activate()
    enable(s)
    run(s, 0.3)
    errors = board.status().rx_errors
    board.garble_requests(12)
    outs = run(s, 10.0, until=lambda: board.status().rx_errors >= errors + 12)
    assert board.status().rx_errors >= errors + 12, 'the board saw the twelve requests'
    outs += run(s, 0.5)
    lost = [e.text for o in outs for e in o.events if 'link lost' in e.text]
    assert s.link_losses == 0 and not lost, lost
    assert s.connected and s.safety.state == safety.ENABLED, s.safety.reason
    s.close()


def test_noisy_line_at_1_percent_keeps_the_link_and_reaches_the_last_target(calibration,
                                                                            tmp_path):
    """
    At 1 % corrupted bytes both ways: no link loss, the motors at the last target.

    Corrupted from the board's start, with a fixed seed (the same bytes of each direction's
    stream are hit on every run): setup succeeds; 30 s of 20 Hz commands never lose the
    link, and the motors end within 3 counts of the last command.  (60 s with the node's
    default bounds: bench/driver_noise_bench.py.)
    """
    link = str(tmp_path / 'board')
    board = BoardProcess([sys.executable, '-m', 'hedra_driver.mock_board', '--link', link,
                          '--corrupt', '0.01', '--seed', '1'])
    try:
        # Bounds for a loaded 2-core machine, where the mock board (a Python process) and the
        # host go unscheduled for 0.3 s at times: silence 0.6 s, watchdog 1 s (as the sim's
        # closed-loop test).
        s = make_session(calibration, link, connect_timeout=20.0, reply_timeout=0.2,
                         watchdog_ms=1000)
        assert s.setup(time.monotonic()).ok
        s.activate()
        enable_deadline = time.monotonic() + 10.0
        while not s.enable(True, time.monotonic()).ok:  # a NoReply is retried, no loss
            assert time.monotonic() < enable_deadline
        by_name = calibration.by_name()
        lo, hi = by_name['a0'].count_limits
        t_end = time.monotonic() + 30.0
        k = 0
        next_command = time.monotonic()
        goal, outs = None, []
        while time.monotonic() < t_end:
            now = time.monotonic()
            if now >= next_command:
                k += 1
                goal = [int(lo + (hi - lo) * (0.5 + 0.4 * ((k * 7 + i * 3) % 11 - 5) / 5))
                        for i in range(3)]
                outs.append(s.cable_command(CABLES, lengths_for(calibration, goal), 0.0, now))
                next_command += 0.05
            outs.append(s.tick(now))
            time.sleep(0.005)
        outs += run(s, 3.0)  # settle on the last target
        lost = [e.text for o in outs for e in o.events if 'link lost' in e.text]
        assert s.link_losses == 0 and s.link.reconnects == 0, (lost, s.counters())
        assert s.safety.state == safety.ENABLED
        st = s.snapshot().status
        want = [by_name[n].clamp_counts(c)[0] for n, c in zip(CABLES, goal)]
        error = [abs(st.motors[i].position - want[i]) for i in range(3)]
        assert max(error) <= 3, (error, s.counters())
        assert s.link.crc_errors > 100, 'the line was noisy'
        s.close()
    finally:
        board.stop()
