"""SerialLink against the in-process mock board over a real pty."""

import time

from hedra_driver import protocol as p
from hedra_driver.link import CONNECTED, DISCONNECTED, LinkLost, SerialLink
from hedra_driver.mock_board import MockBoard
import pytest


@pytest.fixture
def board(tmp_path):
    b = MockBoard(link=str(tmp_path / 'board')).start()
    yield b
    b.stop()


def connect(link, timeout=5.0):
    assert link.connect(timeout), link.last_error
    return link


def poll_until(link, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if link.poll():
            return True
        time.sleep(0.01)
    return False


def test_handshake_and_request(board):
    link = connect(SerialLink(board.link))
    assert link.state == CONNECTED
    assert link.hello.motor_count == 4 and link.hello.protocol == 1
    reply = link.request(p.SetTargets((0, 0, 0, 0)))
    assert isinstance(reply, p.Status)
    assert link.request(p.Enable(0x10)) == p.Nack(p.ENABLE, p.NACK_BAD_MOTOR)
    assert link.nacks == 1
    assert link.frames_sent >= 4 and link.frames_received >= 4
    assert link.reconnects == 0
    link.close()


def test_wrong_protocol_refused_with_reason(tmp_path):
    with MockBoard(link=str(tmp_path / 'b'), protocol_version=2) as board:
        link = SerialLink(board.link)
        assert not link.connect(0.5)
        assert 'protocol version 2' in link.last_error and 'needs 1' in link.last_error
        assert link.state == DISCONNECTED


def test_open_failure_backs_off_exponentially(tmp_path):
    t = [0.0]
    link = SerialLink(str(tmp_path / 'nothing'), backoff_initial=0.1, backoff_max=0.4,
                      clock=lambda: t[0])
    delays = []
    for _ in range(5):
        t[0] = link.next_attempt
        assert not link.poll()
        delays.append(round(link.next_attempt - t[0], 6))
    assert delays == [0.1, 0.2, 0.4, 0.4, 0.4]
    assert 'cannot open' in link.last_error


def test_settle_delay_does_not_block(board):
    link = SerialLink(board.link, settle_delay=0.3)
    start = time.monotonic()
    assert not link.poll()  # opens, then returns at once
    assert time.monotonic() - start < 0.1
    assert link.state == 'CONNECTING'
    assert poll_until(link)
    assert time.monotonic() - start >= 0.3


def test_silence_times_out_and_loses_link(board):
    link = connect(SerialLink(board.link, timeout=0.03, retries=2))
    board.silence(0.5)
    start = time.monotonic()
    with pytest.raises(LinkLost):
        link.request(p.GetStatus())
    assert time.monotonic() - start < 0.2, 'loss must be detected within 200 ms'
    assert link.timeouts >= 3 and link.state == DISCONNECTED  # an attempt per overdue reply
    assert poll_until(link, 3.0)
    assert link.reconnects == 1


def test_hangup_and_come_back(board):
    link = connect(SerialLink(board.link, backoff_initial=0.05, backoff_max=0.2))
    board.hangup(0.5)
    with pytest.raises(LinkLost):
        for _ in range(20):
            link.request(p.GetStatus())
            time.sleep(0.01)
    assert poll_until(link, 5.0), link.last_error
    assert link.reconnects == 1
    assert isinstance(link.request(p.GetStatus()), p.Status)


def test_reboot_detected(board):
    link = connect(SerialLink(board.link))
    link.request(p.GetStatus())
    time.sleep(0.05)
    board.reboot()
    time.sleep(0.05)
    with pytest.raises(LinkLost, match='board reset'):
        for _ in range(5):
            link.request(p.GetStatus())
    assert link.board_resets == 1
    assert poll_until(link)


def test_uptime_backwards_detected(board):
    link = connect(SerialLink(board.link))
    link.request(p.GetStatus())
    link.last_status = p.Status(uptime_ms=10 ** 8, motors=link.last_status.motors)
    with pytest.raises(LinkLost, match='uptime'):
        link.request(p.GetStatus())


def test_survives_corrupted_bytes(board):
    link = connect(SerialLink(board.link, timeout=0.05, retries=4))
    board.set_byte_faults(drop=0.002, corrupt=0.002)
    ok = 0
    for _ in range(100):
        try:
            if isinstance(link.request(p.GetStatus()), p.Status):
                ok += 1
        except LinkLost:
            assert poll_until(link)
    assert ok >= 90
    assert link.crc_errors + link.timeouts > 0, 'the faults were not injected'


# ------------------------------------------------------------------ split-phase I/O

def reader_threads():
    import threading
    return [t for t in threading.enumerate() if t.name.startswith('hedra-link-reader')]


def test_send_returns_before_the_reply_and_replies_are_matched_by_seq(board):
    link = connect(SerialLink(board.link, timeout=0.5))
    board.set_reply_delay(0.2)
    start = time.monotonic()
    seq_a = link.send(p.SetTargets((1, 2, 3, 4)))
    seq_b = link.send(p.Enable(0x10))  # NACK BAD_MOTOR
    assert time.monotonic() - start < 0.1, 'send must not wait for the reply'
    assert seq_a != seq_b and link.in_flight == 2
    deadline = time.monotonic() + 3.0
    done = []
    while len(done) < 2 and time.monotonic() < deadline:
        link.check()
        done += link.take_completed()
        time.sleep(0.01)
    assert [type(req) for req, _ in done] == [p.SetTargets, p.Enable]
    assert isinstance(done[0][1], p.Status)
    assert done[1][1] == p.Nack(p.ENABLE, p.NACK_BAD_MOTOR)
    assert link.in_flight == 0 and link.timeouts == 0 and link.nacks == 1
    assert link.last_status is done[0][1]
    board.set_reply_delay(0.0)
    link.close()


def test_blocking_request_beside_a_sent_request(board):
    link = connect(SerialLink(board.link))
    link.send(p.GetStatus())
    assert link.request(p.Enable(0x1)) == p.Ack(p.ENABLE)
    assert [type(r) for _, r in link.take_completed()] == [p.Status]
    link.close()


def test_silence_after_send_loses_the_link_within_200_ms(board):
    link = connect(SerialLink(board.link, timeout=0.03, retries=2))
    board.silence(0.5)
    start = time.monotonic()
    link.send(p.SetTargets((0, 0, 0, 0)))
    with pytest.raises(LinkLost, match='no reply'):
        while time.monotonic() - start < 1.0:
            link.check()
            time.sleep(0.005)
    assert time.monotonic() - start < 0.2, 'loss must be detected within 200 ms'
    assert link.state == DISCONNECTED and link.timeouts >= 1
    assert not reader_threads(), 'the reader thread must be joined when the link closes'
    assert poll_until(link, 3.0)


def test_a_board_answering_late_is_slow_not_lost(board):
    """Replies later than ``timeout`` time their requests out, but the link stays up."""
    link = connect(SerialLink(board.link, timeout=0.05, retries=2))
    board.set_reply_delay(0.08)  # every reply after its request's 50 ms
    start = time.monotonic()
    while time.monotonic() - start < 0.8:  # far beyond timeout * (retries + 1) = 150 ms
        if link.in_flight < 2:
            link.send(p.GetStatus())
        link.check()  # raises LinkLost if the link were declared lost
        time.sleep(0.02)
    assert link.timeouts >= 3 and link.frames_received >= 3
    assert link.state == CONNECTED
    board.set_reply_delay(0.0)
    link.close()


def test_read_error_in_the_reader_is_a_link_loss_not_a_crash(board):
    link = connect(SerialLink(board.link))
    assert len(reader_threads()) == 1
    board.hangup(0.3)
    with pytest.raises(LinkLost):
        for _ in range(100):
            link.send(p.GetStatus())
            time.sleep(0.01)
    assert not reader_threads()
    assert poll_until(link, 5.0), link.last_error
    assert isinstance(link.request(p.GetStatus()), p.Status)
    link.close()
    assert not reader_threads()


def test_a_reader_failure_on_a_frame_is_a_link_loss(board, monkeypatch):
    link = connect(SerialLink(board.link))

    def broken(frame, now):
        raise struct_error('unpack requires a buffer of 48 bytes')
    monkeypatch.setattr(link, '_dispatch', broken)
    with pytest.raises(LinkLost, match='reader failed'):
        link.request(p.GetStatus())
    assert link.state == DISCONNECTED and not reader_threads()
    monkeypatch.undo()
    assert poll_until(link, 3.0)
    link.close()


def struct_error(message):
    import struct
    return struct.error(message)


def _pty_port(write_timeout):
    """Return (pyserial port on a pty's slave end, master fd)."""
    import os
    import pty
    import serial
    master, slave = pty.openpty()
    port = serial.Serial(os.ttyname(slave), 115200, timeout=0.05, write_timeout=write_timeout)
    os.close(slave)
    return port, master


def test_write_all_does_not_time_out_after_writing_everything():
    """
    A frame written in full is not a timeout, however late the writer got back the CPU.

    pyserial's own write raises 'Write timeout' once its deadline has passed even after an
    os.write that wrote every byte (here: a deadline that has passed at once), which made
    the link drop on a loaded host.
    """
    import os
    from hedra_driver.link import write_all
    port, master = _pty_port(write_timeout=1e-9)
    try:
        frame = p.encode_frame(p.SET_TARGETS, 1, p.SetTargets((1, 2, 3, 4)).pack())
        write_all(port, frame, 1e-9)
        got = b''
        deadline = time.monotonic() + 2.0
        while len(got) < len(frame) and time.monotonic() < deadline:
            got += os.read(master, 4096)
        assert got == frame
    finally:
        port.close()
        os.close(master)


def test_write_all_times_out_when_bytes_stay_unwritten():
    import os
    import serial
    from hedra_driver.link import write_all
    port, master = _pty_port(write_timeout=0.2)
    try:
        data = bytes(1 << 20)  # far more than a pty buffers, and nobody reads the master
        t0 = time.monotonic()
        with pytest.raises(serial.SerialTimeoutException, match='bytes written'):
            write_all(port, data, 0.2)
        assert 0.15 < time.monotonic() - t0 < 2.0
    finally:
        port.close()
        os.close(master)
