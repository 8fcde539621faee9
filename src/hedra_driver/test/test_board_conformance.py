"""
Board conformance over a real pty: any board executable must pass these (see conftest.py).

Run against another board with ``HEDRA_BOARD_CMD="<command printing PTY <path>>"``.
"""

import json
import os
import time

from hedra_driver import protocol as p
import pytest

VECTORS = os.path.join(os.path.dirname(__file__), 'protocol_vectors.json')


def all_mask(c):
    return (1 << c.hello.motor_count) - 1


def status(c):
    reply = c.request(p.GetStatus())
    assert isinstance(reply, p.Status), reply
    return reply


def wait_for(c, predicate, timeout=5.0, period=0.02):
    """Poll STATUS (which also feeds the watchdog) until ``predicate(status)``."""
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = status(c)
        if predicate(last):
            return last
        time.sleep(period)
    raise AssertionError(f'condition not met within {timeout} s; last STATUS {last}')


def board_sleep(board_process, seconds, wall_limit=30.0):
    """
    Let ``seconds`` of the board's own time pass without a frame to it.

    A board that answers ``stats`` on stdin with ``STATS sim_ms=..`` (the simulated
    firmware, which falls behind the wall clock on a loaded machine) is waited for in its
    time; any other board runs on the wall clock.
    """
    def sim_ms():
        try:
            line = board_process.ask('stats', 'STATS', 'ERR', timeout=5.0)
        except Exception:  # noqa: B902 - no stdin protocol: the wall clock it is
            return None
        fields = dict(w.split('=', 1) for w in line.split()[1:] if '=' in w)
        return int(fields['sim_ms']) if 'sim_ms' in fields else None

    start = sim_ms()
    time.sleep(seconds)
    if start is None:
        return
    deadline = time.monotonic() + wall_limit
    while time.monotonic() < deadline:
        now = sim_ms()
        if now is None or now - start >= seconds * 1000.0:
            return
        time.sleep(max(0.01, (seconds * 1000.0 - (now - start)) / 1000.0))
    raise AssertionError(f'the board did not run {seconds} s of its time in {wall_limit} s')


def targets_frame(c, targets):
    return p.SetTargets(tuple(targets))


def zero_all(c):
    assert c.request(p.Zero(all_mask(c))) == p.Ack(p.ZERO)


def test_handshake(client):
    hello = client.hello
    assert hello.protocol == p.PROTOCOL_VERSION
    assert 1 <= hello.motor_count <= 64
    assert hello.counts_per_rev > 0 and hello.loop_hz > 0
    assert hello.watchdog_ms == p.DEFAULT_WATCHDOG_MS


def test_reply_carries_request_seq(client):
    for seq in (1, 2, 127, 254, 255, 0):
        reply = client.request(p.GetStatus(), seq=seq)
        assert isinstance(reply, p.Status), seq


def test_status_layout_and_uptime(client):
    first = status(client)
    time.sleep(0.1)
    second = status(client)
    assert len(first.motors) == client.hello.motor_count
    assert second.uptime_ms - first.uptime_ms >= 50
    assert not any(m.enabled for m in second.motors)


def test_disabled_motor_stores_target_but_does_not_move(client):
    zero_all(client)
    n = client.hello.motor_count
    reply = client.request(targets_frame(client, [500] * n))
    assert isinstance(reply, p.Status)
    time.sleep(0.2)
    st = status(client)
    assert all(abs(m.position) <= 2 and not m.enabled for m in st.motors)


def test_enable_holds_position_then_tracks_target(client):
    zero_all(client)
    n = client.hello.motor_count
    client.request(targets_frame(client, [400] * n))  # stored while disabled
    assert client.request(p.Enable(all_mask(client))) == p.Ack(p.ENABLE)
    # Enabling sets the target to the current position: no jump toward the stored 400.
    time.sleep(0.15)
    st = status(client)
    assert all(m.enabled and abs(m.position) <= 2 for m in st.motors), st
    targets = [300 * (i + 1) * (-1) ** i for i in range(n)]
    assert isinstance(client.request(targets_frame(client, targets)), p.Status)
    st = wait_for(client, lambda s: all(m.at_target for m in s.motors))
    for m, t in zip(st.motors, targets):
        assert abs(m.position - t) <= p.AT_TARGET_COUNTS
    client.request(p.Disable(all_mask(client)))


def test_request_vectors(client):
    if client.hello.motor_count != 4:
        pytest.skip('request vectors are for a 4-motor board')
    with open(VECTORS, encoding='utf-8') as f:
        vectors = json.load(f)['requests']
    for vec in vectors:
        frame = p.FrameParser().feed(bytes.fromhex(vec['hex']))[0]
        reply = client.request_frame(frame.type, frame.payload, seq=frame.seq)
        expect = vec['expect']
        assert reply is not None, vec['name']
        assert p.TYPE_NAMES[reply.TYPE] == expect['type_name'], (vec['name'], reply)
        if 'reason' in expect:
            assert p.NACK_NAMES[reply.reason] == expect['reason'], vec['name']
            assert reply.rejected_type == frame.type
        if 'acked_type' in expect:
            assert p.TYPE_NAMES[reply.acked_type] == expect['acked_type'], vec['name']
        # back to the reset defaults for the next vector
        client.request(p.Disable(0xF))
        client.request(p.SetLimits())
        client.request(p.SetGains())
        client.request(p.SetWatchdog(p.DEFAULT_WATCHDOG_MS))


def test_rejected_request_changes_nothing(client):
    zero_all(client)
    n = client.hello.motor_count
    client.request(p.SetLimits(p.ALL_MOTORS, -100, 100, 3000, 2000))
    assert client.request(p.Enable(all_mask(client))) == p.Ack(p.ENABLE)
    reply = client.request(targets_frame(client, [50] * (n - 1) + [101]))
    assert reply == p.Nack(p.SET_TARGETS, p.NACK_OUT_OF_RANGE)
    time.sleep(0.2)
    st = status(client)
    assert all(abs(m.position) <= 2 for m in st.motors), 'a rejected frame moved a motor'
    client.request(p.Disable(all_mask(client)))


def test_enable_bad_motor_enables_nothing(client):
    n = client.hello.motor_count
    if n == 64:
        pytest.skip('no bad motor index on a 64-motor board')
    reply = client.request(p.Enable(all_mask(client) | 1 << n))
    assert reply == p.Nack(p.ENABLE, p.NACK_BAD_MOTOR)
    assert not any(m.enabled for m in status(client).motors)


def test_zero_refused_while_enabled(client):
    assert client.request(p.Enable(1)) == p.Ack(p.ENABLE)
    assert client.request(p.Zero(1)) == p.Nack(p.ZERO, p.NACK_OUT_OF_RANGE)
    client.request(p.Disable(1))
    assert client.request(p.Zero(1)) == p.Ack(p.ZERO)
    assert status(client).motors[0].position == 0


def test_bad_crc_is_not_answered_and_counted(client):
    before = status(client).rx_errors
    wire = bytearray(p.encode(p.GetStatus(), 77))
    wire[-1] ^= 0xFF
    client.send(bytes(wire))
    frames = client.frames(0.3)
    assert not [f for f in frames if f.seq == 77], 'board answered a frame with a bad CRC'
    after = status(client).rx_errors
    assert after == before + 1


def test_bad_crc_enable_is_not_acted_on(client):
    wire = bytearray(p.encode(p.Enable(all_mask(client)), 78))
    wire[8] ^= 0x01  # corrupt the mask: a board acting on it would enable something
    client.send(bytes(wire))
    client.frames(0.2)
    assert not any(m.enabled for m in status(client).motors)


def test_resync_after_garbage(client):
    garbage = bytes.fromhex('00ffa5a5a5') + bytes.fromhex('a50300') + b'\x13\x37'
    client.send(garbage + p.encode(p.GetStatus(), 90) + b'\xa5\x00' +
                p.encode(p.HelloReq(), 91))
    frames = client.frames(0.5)
    seqs = [f.seq for f in frames]
    assert 90 in seqs and 91 in seqs, frames
    # a partial frame left behind is discarded after 50 ms without a byte
    time.sleep(0.1)
    assert isinstance(client.request(p.GetStatus()), p.Status)


def test_byte_by_byte_frame(client):
    wire = p.encode(p.GetStatus(), 95)
    for b in wire:
        client.send(bytes((b,)))
        time.sleep(0.002)
    assert any(f.seq == 95 and f.type == p.STATUS for f in client.frames(0.5))


def test_watchdog_stops_motors_and_latches(client, board_process):
    zero_all(client)
    n = client.hello.motor_count
    assert client.request(p.Enable(all_mask(client))) == p.Ack(p.ENABLE)
    client.request(targets_frame(client, [3000] * n))
    time.sleep(0.1)
    client.request(p.GetStatus())
    board_sleep(board_process, 0.6)  # host silent beyond watchdog_ms (250)
    st = status(client)
    assert st.watchdog_tripped
    moved = [m.position for m in st.motors]
    assert all(not m.enabled and m.faults & p.FAULT_WATCHDOG for m in st.motors), st
    board_sleep(board_process, 0.3)
    st2 = status(client)
    assert [m.position for m in st2.motors] == pytest.approx(moved, abs=30), \
        'motors kept running after the watchdog'
    # latched: ENABLE is refused until CLEAR_FAULTS
    assert client.request(p.Enable(1)) == p.Nack(p.ENABLE, p.NACK_FAULT_LATCHED)
    assert client.request(p.ClearFaults(all_mask(client))) == p.Ack(p.CLEAR_FAULTS)
    st3 = status(client)
    assert not any(m.faults for m in st3.motors) and not st3.watchdog_tripped
    assert not any(m.enabled for m in st3.motors), 'CLEAR_FAULTS must not re-enable'
    assert client.request(p.Enable(1)) == p.Ack(p.ENABLE)
    client.request(p.Disable(all_mask(client)))


def test_watchdog_rearms_without_clear(client, board_process):
    """A tripped watchdog (flag still set) trips again for a motor enabled afterwards."""
    board_sleep(board_process, 0.4)
    assert status(client).watchdog_tripped  # tripped with no motor enabled: nothing latched
    assert client.request(p.Enable(1)) == p.Ack(p.ENABLE)
    board_sleep(board_process, 0.5)
    st = status(client)
    assert not st.motors[0].enabled and st.motors[0].faults & p.FAULT_WATCHDOG
    client.request(p.ClearFaults(all_mask(client)))


def test_longer_watchdog(client):
    assert client.request(p.SetWatchdog(1000)) == p.Ack(p.SET_WATCHDOG)
    assert client.request(p.Enable(1)) == p.Ack(p.ENABLE)
    time.sleep(0.5)
    st = status(client)
    assert st.motors[0].enabled and not st.motors[0].faults
    client.request(p.Disable(all_mask(client)))


def test_driver_fault_latches_until_cause_gone_and_cleared(client, board_process):
    if not board_process.command('driver-fault 0'):
        pytest.skip('board cannot inject a driver fault')
    try:
        st = wait_for(client, lambda s: s.motors[0].faults & p.FAULT_DRIVER, timeout=2.0)
        assert st.fault_latched and not st.motors[0].enabled
        assert client.request(p.Enable(1)) == p.Nack(p.ENABLE, p.NACK_FAULT_LATCHED)
        client.request(p.ClearFaults(1))
        assert status(client).motors[0].faults & p.FAULT_DRIVER, 'SF still asserted'
    finally:
        assert board_process.command('driver-ok 0')
    client.request(p.ClearFaults(1))
    assert not status(client).motors[0].faults
    assert client.request(p.Enable(1)) == p.Ack(p.ENABLE)
    client.request(p.Disable(1))
