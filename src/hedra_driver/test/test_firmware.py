"""
The board firmware (``firmware/``) built with the AVR toolchain and run in simavr.

The firmware's simulated-plant build runs in ``hedra_simavr`` (libsimavr, an ATmega2560 at
16 MHz) behind a pty, paced to the wall clock; these tests talk to it with pyserial and the
driver's protocol codec.  They build the firmware first (``make``, which rebuilds only what
is stale) and skip only when the AVR toolchain or libsimavr is not installed.
"""

import fcntl
import json
import os
import re
import shutil
import subprocess
import sys
import time

from hedra_common.board_process import BoardProcess
from hedra_driver import protocol as p
import pytest
import serial

HERE = os.path.dirname(os.path.abspath(__file__))
FIRMWARE = os.path.join(os.path.dirname(HERE), 'firmware')
SIM_ELF = os.path.join(FIRMWARE, 'build-sim', 'hedra_board.elf')
REAL_ELF = os.path.join(FIRMWARE, 'build-mega', 'hedra_board.elf')
RUNNER = os.path.join(FIRMWARE, 'simrunner', 'hedra_simavr')
VECTORS = os.path.join(HERE, 'protocol_vectors.json')
ALL = 0xF


def toolchain_missing():
    """Why the firmware cannot be built here, or None."""
    needs = {
        'avr-gcc (Debian gcc-avr)': shutil.which('avr-gcc'),
        'avr-size (binutils-avr)': shutil.which('avr-size'),
        'arduino-mk': os.path.exists('/usr/share/arduino/Arduino.mk'),
        'arduino-core-avr': os.path.isdir('/usr/share/arduino/hardware/arduino/avr/cores'),
        'avr-libc': os.path.exists('/usr/lib/avr/include/avr/io.h'),
        'libsimavr-dev': os.path.exists('/usr/include/simavr/sim_avr.h'),
        'make': shutil.which('make'),
        'cc': shutil.which('cc'),
    }
    missing = [name for name, ok in needs.items() if not ok]
    if missing:
        return ('AVR toolchain not installed (missing: ' + ', '.join(missing) +
                '); scripts/apt_deps.sh installs it')
    return None


_BUILD = {}


def build_firmware():
    """Run ``make`` in firmware/ once per session; return its output."""
    if 'out' not in _BUILD:
        why = toolchain_missing()
        if why:
            _BUILD['skip'] = why
            _BUILD['out'] = ''
        else:
            # one build at a time: several test sessions may share this checkout
            with open(os.path.join(FIRMWARE, '.build.lock'), 'w') as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                run = subprocess.run(['make', '-C', FIRMWARE], capture_output=True, text=True,
                                     timeout=600)
            _BUILD['out'] = run.stdout + run.stderr
            _BUILD['rc'] = run.returncode
    if 'skip' in _BUILD:
        pytest.skip(_BUILD['skip'])
    assert _BUILD['rc'] == 0, 'make -C firmware failed:\n' + _BUILD['out'][-4000:]
    return _BUILD['out']


@pytest.fixture(scope='session')
def firmware():
    """Build the firmware and the runner (once per session)."""
    return build_firmware()


def runner_command(*extra, elf=SIM_ELF):
    """Command line of the simavr runner with ``extra`` options."""
    return [RUNNER, '--quiet', '--control', '-', *extra, elf]


class SimBoard(BoardProcess):
    """The runner process: its pty path, its stdout lines, commands on its stdin."""

    def __init__(self, *extra, elf=SIM_ELF):
        """Start the runner with ``extra`` options and read its ``PTY`` line."""
        super().__init__(runner_command(*extra, elf=elf))

    def _wait_line(self, prefix, timeout=5.0):
        return self.expect(prefix, timeout=timeout)

    def command(self, line):
        """Send a control line and wait for its ``OK`` answer."""
        self.proc.stdin.write(line + '\n')
        self.proc.stdin.flush()
        assert self._wait_line('OK ' + line) == 'OK ' + line

    def stats(self):
        """Return the runner's loop measurements as a dict of floats."""
        self.proc.stdin.write('stats\n')
        self.proc.stdin.flush()
        line = self._wait_line('STATS ')
        return {k: float(v) for k, v in re.findall(r'(\w+)=([0-9.]+)', line)}

    def outputs(self):
        """Read the bridge pins and PWM registers (real-pin build), per motor a dict."""
        self.proc.stdin.write('outputs\n')
        self.proc.stdin.flush()
        line = self._wait_line('OUTPUTS ')
        return {int(m): {k: int(v) for k, v in re.findall(r'(\w+):(\d+)', fields)}
                for m, fields in re.findall(r'm(\d)=(\S+)', line)}


class Link:
    """A host on the pty: numbered requests, replies matched by SEQ."""

    def __init__(self, path):
        """Open the port (which resets the simulated MCU)."""
        self.ser = serial.Serial(path, 115200, timeout=0.01, write_timeout=2.0)
        self.parser = p.FrameParser()
        self.seq = 0
        self.other = []

    def close(self):
        """Close the port."""
        self.ser.close()

    def frames(self, duration):
        """Every frame arriving within ``duration`` s."""
        out = []
        deadline = time.monotonic() + duration
        while time.monotonic() < deadline:
            out += self.parser.feed(self.ser.read(max(1, self.ser.in_waiting)))
        return out

    def request(self, msg, timeout=2.0):
        """Send ``msg``; return the decoded reply (or None)."""
        self.seq = self.seq % 255 + 1
        self.ser.write(p.encode(msg, self.seq))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for frame in self.parser.feed(self.ser.read(max(1, self.ser.in_waiting))):
                if frame.seq == self.seq and (frame.type != p.HELLO or msg.TYPE == p.HELLO_REQ):
                    return p.decode(frame)
                self.other.append(frame)
        return None

    def status(self):
        """GET_STATUS."""
        st = self.request(p.GetStatus())
        assert isinstance(st, p.Status), st
        return st

    def wait_for(self, predicate, timeout=5.0):
        """Poll STATUS (feeding the watchdog) until ``predicate(status)``; return it."""
        deadline = time.monotonic() + timeout
        st = None
        while time.monotonic() < deadline:
            st = self.status()
            if predicate(st):
                return st
            time.sleep(0.02)
        raise AssertionError(f'not reached in {timeout} s; last {st}')


@pytest.fixture
def board(firmware):
    """Start a fresh runner (real-time paced)."""
    b = SimBoard()
    yield b
    b.close()


@pytest.fixture
def link(board):
    """Connect a host to ``board`` and do the handshake."""
    c = Link(board.path)
    hello = c.request(p.HelloReq(), timeout=5.0)
    assert isinstance(hello, p.Hello), hello
    c.hello = hello
    yield c
    c.close()


# ------------------------------------------------------------------ build


def test_build_fits_the_mega(firmware):
    """Both builds link for the ATmega2560 and leave at least 30 % of its 8 KiB RAM."""
    for elf in (REAL_ELF, SIM_ELF):
        assert os.path.exists(elf)
        sections = subprocess.run(['avr-size', '-A', elf], capture_output=True, text=True,
                                  check=True).stdout
        size = {m.group(1): int(m.group(2))
                for m in re.finditer(r'^(\.\w+)\s+(\d+)', sections, re.M)}
        ram = size.get('.data', 0) + size.get('.bss', 0) + size.get('.noinit', 0)
        flash = size.get('.text', 0) + size.get('.data', 0)
        assert ram <= 0.7 * 8192, f'{elf}: {ram} B of static RAM'
        assert flash < 256 * 1024 - 8192, f'{elf}: {flash} B of flash (bootloader needs 8 KiB)'
    assert os.path.exists(os.path.join(FIRMWARE, 'build-mega', 'hedra_board.hex'))
    assert 'RAM free:' in subprocess.run(['make', '-s', '-C', FIRMWARE, 'size'],
                                         capture_output=True, text=True, check=True).stdout


def test_real_build_has_no_plant_and_sim_build_has_one(firmware):
    """The HAL seam: the plant exists only in the simulator build; no heap in either."""
    def symbols(elf):
        return subprocess.run(['avr-nm', '-C', elf], capture_output=True, text=True,
                              check=True).stdout
    sim = symbols(SIM_ELF)
    assert 's_plant' in sim
    real = symbols(REAL_ELF)
    assert 's_plant' not in real and '__vector_' in real
    # no dynamic allocation linked in (malloc, free, operator new/delete)
    for table in (sim, real):
        assert not re.search(r' (malloc|free|realloc|operator new|operator delete)\b', table)


# ------------------------------------------------------------------ runner


def test_handshake_and_reset_on_open(board):
    """HELLO reports the firmware; each open of the port resets the MCU (like DTR)."""
    c = Link(board.path)
    try:
        hello = c.request(p.HelloReq(), timeout=5.0)
        assert hello == p.Hello(1, 0, 1, 0, 4, 3120, 500, 250)
        # the boot HELLO (SEQ 0) arrived after the open, as it does from a real Mega
        assert any(f.type == p.HELLO and f.seq == 0 for f in c.other)
        assert c.request(p.Enable(ALL)) == p.Ack(p.ENABLE)
        c.request(p.SetTargets((200, 200, 200, 200)))
        c.wait_for(lambda s: all(m.at_target for m in s.motors))
        time.sleep(0.5)
        before = c.status()
    finally:
        c.close()
    time.sleep(0.1)
    c = Link(board.path)
    try:
        deadline = time.monotonic() + 2.0
        boot = []
        while not boot and time.monotonic() < deadline:
            boot = [f for f in c.frames(0.02) if f.type == p.HELLO]
        assert boot and boot[0].seq == 0, 'no boot HELLO after the reopen'
        after = c.status()
        assert after.uptime_ms < 200 < before.uptime_ms
        assert all(m.position == 0 and not m.enabled and not m.faults for m in after.motors)
    finally:
        c.close()


def test_loop_rate_measured_in_the_simulator(link, board):
    """
    Check 500 loop steps per simulated second, each under 2 ms, and the RAM left.

    D13 is high during each step; the runner times it and paints the SRAM at reset to find
    the stack's peak.
    """
    assert link.request(p.Enable(ALL)) == p.Ack(p.ENABLE)
    board.stats()  # the counters run from the reset at the open
    st = link.status()
    # moving motors and a busy link: the worst case; 1.5 s of simulated time
    while st.uptime_ms < 1600:
        st = link.request(p.SetTargets((4000, -4000, 4000, -4000)))
    stats = board.stats()
    assert stats['sim_ms'] >= 1400
    assert stats['loop_hz'] == pytest.approx(500.0, abs=2.0)
    assert stats['busy_max_us'] < 2000.0, stats
    # static RAM + the stack's high-water mark (the runner paints the SRAM at reset)
    assert 0 < stats['stack_peak'] < 1024 and stats['static_ram'] > 500, stats
    assert stats['ram_free'] >= 0.3 * 8192, stats
    link.request(p.Disable(ALL))


def test_real_build_runs_and_stalls_without_motors(firmware):
    """The real-pin build in simavr: 500 Hz loop; with no motor turning, STALL after 0.5 s."""
    b = SimBoard(elf=REAL_ELF)
    try:
        c = Link(b.path)
        assert isinstance(c.request(p.HelloReq(), timeout=5.0), p.Hello)
        assert c.request(p.Enable(ALL)) == p.Ack(p.ENABLE)
        b.stats()
        t0 = time.monotonic()
        c.request(p.SetTargets((1000, -1000, 1000, -1000)))
        stats = b.stats()
        st = c.wait_for(lambda s: all(m.faults for m in s.motors), timeout=3.0)
        assert time.monotonic() - t0 >= 0.45
        assert all(m.faults == p.FAULT_STALL and m.position == 0 for m in st.motors), st
        stats = b.stats()
        assert stats['loop_hz'] == pytest.approx(500.0, abs=2.0)
        assert 0 < stats['busy_max_us'] < 2000.0, stats
        c.close()
    finally:
        b.close()


def test_real_build_reads_sf_only_with_outputs_on(firmware):
    """
    The MC33926 pulls SF low whenever D2 is low; the real build must not take that for a fault.

    The runner models that (``--sf-follows-d2``); the real build reads SF of enabled motors,
    and of disabled ones through its periodic brake probe (D2 high for one loop period).
    """
    b = SimBoard('--sf-follows-d2', elf=REAL_ELF)
    try:
        c = Link(b.path)
        assert isinstance(c.request(p.HelloReq(), timeout=5.0), p.Hello)
        c.wait_for(lambda s: s.uptime_ms > 400)  # every disabled motor probed a few times
        assert not any(m.faults for m in c.status().motors)
        assert c.request(p.Enable(0b0011)) == p.Ack(p.ENABLE)  # targets = positions: no stall
        c.wait_for(lambda s: s.uptime_ms > 600)
        assert not any(m.faults for m in c.status().motors)
        b.command('driver-fault 1')  # enabled motor
        b.command('driver-fault 2')  # disabled motor: found by the probe
        st = c.wait_for(lambda s: s.motors[1].faults and s.motors[2].faults, timeout=1.0)
        assert st.motors[1].faults == st.motors[2].faults == p.FAULT_DRIVER
        assert not st.motors[1].enabled and st.motors[0].enabled and not st.motors[3].faults
        assert c.request(p.ClearFaults(0b0110)) == p.Ack(p.CLEAR_FAULTS)
        assert [m.faults for m in c.status().motors][1:3] == [p.FAULT_DRIVER] * 2
        b.command('driver-ok 1')
        b.command('driver-ok 2')
        assert c.request(p.ClearFaults(0b0110)) == p.Ack(p.CLEAR_FAULTS)
        assert not any(m.faults for m in c.status().motors)
        assert c.request(p.Enable(0b0110)) == p.Ack(p.ENABLE)
        t_enable = c.status().uptime_ms
        st = c.wait_for(lambda s: s.uptime_ms > t_enable + 100)
        # just enabled: SF still low from the disabled state must not count during settling
        assert all(m.enabled and not m.faults for m in st.motors[:3]), st
        c.close()
    finally:
        b.close()


def test_real_build_decodes_quadrature_encoders(firmware):
    """
    The real build's PCINT2 decoder, fed quadrature edges by the runner on port K.

    Counts and velocity follow exactly; edges far faster than any motor turns are an ENCODER
    fault (and are miscounted: the ISR cannot follow 100 000 edges/s).
    """
    b = SimBoard(elf=REAL_ELF)
    try:
        c = Link(b.path)
        assert isinstance(c.request(p.HelloReq(), timeout=5.0), p.Hello)
        b.command('quad 0 1000 5000')
        b.command('quad 1 -600 3000')
        st = c.wait_for(lambda s: 300 < s.motors[0].position < 700)
        assert st.motors[0].velocity == pytest.approx(5000, abs=60)
        assert st.motors[1].velocity == pytest.approx(-3000, abs=60)
        st = c.wait_for(lambda s: s.motors[0].position == 1000 and s.motors[1].position == -600,
                        timeout=2.0)
        assert not any(m.faults for m in st.motors)
        b.command('quad 2 300 100000')
        st = c.wait_for(lambda s: s.motors[2].faults, timeout=2.0)
        assert st.motors[2].faults == p.FAULT_ENCODER
        assert [m.position for m in st.motors][:2] == [1000, -600]
        assert not (st.motors[0].faults or st.motors[1].faults or st.motors[3].faults)
        c.close()
    finally:
        b.close()


def test_real_build_current_sense_and_overcurrent(firmware):
    """The real build reads FB (0.525 V/A) on the ADC; above max_current for 100 ms latches."""
    b = SimBoard(elf=REAL_ELF)
    try:
        c = Link(b.path)
        assert isinstance(c.request(p.HelloReq(), timeout=5.0), p.Hello)
        for m, mv in enumerate((525, 1050, 0, 2100)):
            b.command(f'fb {m} {mv}')
        c.wait_for(lambda s: all(s.motors[m].current_ma > 0 for m in (0, 1, 3)))
        st = c.status()
        for m, amps in enumerate((1.0, 2.0, 0.0, 4.0)):
            # 10-bit ADC on 5 V: 9.3 mA per LSB
            assert st.motors[m].current_ma == pytest.approx(amps * 1000, abs=10), st.motors[m]
        assert not any(m.faults for m in st.motors)  # disabled motors: no OVERCURRENT
        assert c.request(p.SetLimits(1, -1000, 1000, 3000, 1500)) == p.Ack(p.SET_LIMITS)
        assert c.request(p.Enable(0b0011)) == p.Ack(p.ENABLE)
        t0 = c.status().uptime_ms
        st = c.wait_for(lambda s: s.motors[1].faults, timeout=1.0)
        assert st.motors[1].faults == p.FAULT_OVERCURRENT and not st.motors[1].enabled
        assert st.uptime_ms - t0 >= 95
        assert st.motors[0].enabled and not st.motors[0].faults  # 1 A under its 2 A limit
        b.command('fb 1 0')
        c.wait_for(lambda s: s.motors[1].current_ma == 0)
        assert c.request(p.ClearFaults(2)) == p.Ack(p.CLEAR_FAULTS)
        assert not c.status().motors[1].faults
        c.close()
    finally:
        b.close()


def test_real_build_drives_the_bridges_as_documented(firmware):
    """
    PWM on IN1, direction on IN2 (duty inverted in reverse), D2 = outputs on, EN held high.

    The loop is P only (kp 0.01/count): a 30-count error is a duty of 0.3 = 120 of TOP 400.
    """
    b = SimBoard(elf=REAL_ELF)
    try:
        c = Link(b.path)
        assert isinstance(c.request(p.HelloReq(), timeout=5.0), p.Hello)
        out = b.outputs()
        assert all(o['en'] == 1 and o['top'] == 400 and o['pwm'] == 0 and o['dir'] == 0
                   for o in out.values()), out
        assert c.request(p.Enable(0b0011)) == p.Ack(p.ENABLE)
        c.request(p.SetTargets((30, -30, 0, 0)))
        t0 = c.status().uptime_ms
        # setpoints there: they slow into the target, within 0.5 count after ~0.2 s
        c.wait_for(lambda s: s.uptime_ms > t0 + 400)
        out = b.outputs()
        assert out[0] == {'dir': 0, 'd2': 1, 'en': 1, 'pwm': 120, 'top': 400}, out
        assert out[1] == {'dir': 1, 'd2': 1, 'en': 1, 'pwm': 400 - 120, 'top': 400}, out
        # disabled motors: no drive (D2 is high only for a brief SF probe, in brake)
        assert all(out[m]['pwm'] == 0 and out[m]['dir'] == 0 for m in (2, 3)), out
        assert c.request(p.Disable(0b0011)) == p.Ack(p.DISABLE)
        out = b.outputs()
        assert all(out[m]['pwm'] == 0 and out[m]['dir'] == 0 for m in range(4)), out
        c.close()
    finally:
        b.close()


def test_runner_follows_wall_clock(link):
    """With --realtime (the default) simulated time never runs ahead of the wall clock."""
    t0, a = time.monotonic(), link.status().uptime_ms
    time.sleep(1.0)
    t1, b = time.monotonic(), link.status().uptime_ms
    wall_ms = (t1 - t0) * 1000.0
    # unpaced, the simulator runs 2-5x faster than real time on this kind of machine; it can
    # fall behind only when the machine is short of CPU
    assert 0.6 * wall_ms <= b - a <= 1.05 * wall_ms + 20


def test_runner_exits_with_its_parent_and_removes_link(firmware, tmp_path):
    """The runner dies with its parent; its --link symlink goes with it."""
    link_path = str(tmp_path / 'board')
    code = ('import subprocess, sys; '
            'r = subprocess.Popen(sys.argv[1:], stdout=subprocess.PIPE, text=True); '
            'print(r.pid, r.stdout.readline().strip(), flush=True)')
    parent = subprocess.Popen([sys.executable, '-c', code, RUNNER, '--quiet', '--link',
                               link_path, SIM_ELF], stdout=subprocess.PIPE, text=True)
    pid_text, _, pty_line = parent.stdout.readline().strip().partition(' ')
    parent.wait(timeout=10)
    pid = int(pid_text)
    assert pty_line.startswith('PTY /dev/')
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        try:
            with open(f'/proc/{pid}/stat') as f:
                alive = f.read().split(') ')[1][0] not in 'ZX'
        except FileNotFoundError:
            alive = False
        if not alive:
            break
        time.sleep(0.05)
    assert not alive, 'runner still running after its parent exited'
    assert not os.path.lexists(link_path)


# ------------------------------------------------------------------ protocol vectors


def _streams():
    with open(VECTORS, encoding='utf-8') as f:
        return json.load(f)['streams']


@pytest.mark.parametrize('bytewise', [False, True], ids=['whole', 'bytewise'])
def test_stream_vectors(link, board, bytewise):
    """Every parser stream vector: one reply per valid frame, errors counted, partials expire."""
    for vec in _streams():
        assert vec['min_receiver_max_len'] <= 64  # the firmware accepts LEN <= 64
        board.command('reset')
        boot = link.frames(0.3)
        assert any(f.type == p.HELLO and f.seq == 0 for f in boot), vec['name']
        errors0 = link.status().rx_errors
        data = bytes.fromhex(vec['hex'])
        if bytewise:
            for b in data:
                link.ser.write(bytes((b,)))
                time.sleep(0.001)
        else:
            link.ser.write(data)
        replies = link.frames(0.4 + len(vec['frames']) * 0.02)
        assert [f.seq for f in replies] == [f['seq'] for f in vec['frames']], vec['name']
        for got, sent in zip(replies, vec['frames']):
            if sent['type'] >= 0x80:  # a board -> host type sent to the board
                assert p.decode(got) == p.Nack(sent['type'], p.NACK_UNKNOWN_TYPE), vec['name']
            else:
                assert got.type in (p.ACK, p.STATUS, p.HELLO, p.NACK), vec['name']
        # a pending partial frame is dropped after 50 ms: the next frame is not swallowed
        st = link.status()
        assert st.rx_errors - errors0 == vec['len_errors'] + vec['crc_errors'], vec['name']


def test_request_vectors_against_fresh_board(link, board):
    """Each request vector, sent to a freshly reset board, gets the expected reply."""
    with open(VECTORS, encoding='utf-8') as f:
        vectors = json.load(f)['requests']
    assert vectors
    for vec in vectors:
        assert vec['board_motor_count'] == 4
        board.command('reset')
        link.frames(0.15)
        frame = p.FrameParser().feed(bytes.fromhex(vec['hex']))[0]
        link.ser.write(bytes.fromhex(vec['hex']))
        deadline = time.monotonic() + 2.0
        reply = None
        while reply is None and time.monotonic() < deadline:
            for got in link.parser.feed(link.ser.read(max(1, link.ser.in_waiting))):
                if got.seq == frame.seq and not (got.type == p.HELLO and
                                                 frame.type != p.HELLO_REQ):
                    reply = p.decode(got)
        expect = vec['expect']
        assert reply is not None, vec['name']
        assert p.TYPE_NAMES[reply.TYPE] == expect['type_name'], (vec['name'], reply)
        if 'reason' in expect:
            assert p.NACK_NAMES[reply.reason] == expect['reason'], vec['name']
        if 'acked_type' in expect:
            assert p.TYPE_NAMES[reply.acked_type] == expect['acked_type'], vec['name']


# ------------------------------------------------------------------ control and faults


def test_speed_limit_and_tracking(link):
    """The setpoint slews at max_speed; the motor follows it and settles on the target."""
    assert link.request(p.SetLimits(p.ALL_MOTORS, -50000, 50000, 1500, 2000)) == \
        p.Ack(p.SET_LIMITS)
    assert link.request(p.Enable(ALL)) == p.Ack(p.ENABLE)
    # motor 1 gets a lower per-frame speed limit than the others
    link.request(p.SetTargets((3000, 3000, -3000, 3000), max_speeds=(0, 800, 0, 0)))
    st = link.status()
    t_end, deadline = st.uptime_ms + 800, time.monotonic() + 30.0
    while st.uptime_ms < t_end and time.monotonic() < deadline:  # 0.8 s of board time
        time.sleep(0.02)
        st = link.status()  # keeps the watchdog fed
    v = [m.velocity for m in st.motors]
    assert v[0] == pytest.approx(1500, rel=0.1) and v[3] == pytest.approx(1500, rel=0.1), v
    assert v[2] == pytest.approx(-1500, rel=0.1), v
    assert v[1] == pytest.approx(800, rel=0.1), v
    assert all(m.current_ma > 0 for m in st.motors)
    st = link.wait_for(lambda s: all(m.at_target for m in s.motors), timeout=6.0)
    assert [m.position for m in st.motors] == pytest.approx([3000, 3000, -3000, 3000], abs=2)


def test_full_speed_moves_slow_into_targets_and_limits(link):
    """
    At full speed every motor stops within 3 counts of its target, never past a limit.

    Motor 0 goes to its max_pos, 1 to a mid-range target, 2 to its min_pos.  A guard, not a
    defect's test: the firmware from before the setpoint slowed into its targets passes it
    too (it stopped 1 count short); BoardLogic overshot by 11-14 counts
    (test_board_motion.py).
    """
    assert link.request(p.SetLimits(p.ALL_MOTORS, -1500, 2500, 3000, 2000)) == \
        p.Ack(p.SET_LIMITS)
    assert link.request(p.Enable(ALL)) == p.Ack(p.ENABLE)
    targets = (2500, 1200, -1500, 0)
    link.request(p.SetTargets(targets))
    peak = [0, 0, 0, 0]
    st = link.status()
    t_end, deadline = st.uptime_ms + 2500, time.monotonic() + 60.0
    while st.uptime_ms < t_end and time.monotonic() < deadline:  # 2.5 s of board time
        st = link.status()  # as fast as the link answers: the peak is caught
        for i, (m, t) in enumerate(zip(st.motors, targets)):
            peak[i] = max(peak[i], (m.position - t) if t >= 0 else (t - m.position))
    assert peak[0] <= 0 and peak[2] <= 0, f'past a travel limit by {peak} counts'
    assert peak[1] <= 3, f'{peak[1]} counts past the target'
    assert [m.position for m in st.motors] == pytest.approx(list(targets), abs=2)
    assert not any(m.faults for m in st.motors)


def test_out_of_range_target_and_travel_limit_fault(link):
    """A target past a limit is refused; a position past limit + 50 latches TRAVEL_LIMIT."""
    assert link.request(p.Enable(1)) == p.Ack(p.ENABLE)
    link.request(p.SetTargets((400, 0, 0, 0)))
    link.wait_for(lambda s: s.motors[0].at_target)
    assert link.request(p.SetLimits(0, -100, 100, 3000, 2000)) == p.Ack(p.SET_LIMITS)
    assert link.request(p.SetTargets((101, 0, 0, 0))) == \
        p.Nack(p.SET_TARGETS, p.NACK_OUT_OF_RANGE)
    st = link.wait_for(lambda s: s.motors[0].faults & p.FAULT_TRAVEL_LIMIT, timeout=1.0)
    assert not st.motors[0].enabled and st.fault_latched
    assert link.request(p.ClearFaults(1)) == p.Ack(p.CLEAR_FAULTS)
    assert link.status().motors[0].faults & p.FAULT_TRAVEL_LIMIT, 'cause still there'
    assert link.request(p.Enable(1)) == p.Nack(p.ENABLE, p.NACK_FAULT_LATCHED)
    link.request(p.SetLimits(0, -1000, 1000, 3000, 2000))
    link.request(p.ClearFaults(1))
    assert not link.status().motors[0].faults


def test_stall_fault_and_current_limit(link, board):
    """A jammed shaft: the current limit holds the current near max_current, STALL latches."""
    board.command('jam 2 1')
    assert link.request(p.SetLimits(2, -50000, 50000, 3000, 600)) == p.Ack(p.SET_LIMITS)
    assert link.request(p.Enable(1 << 2)) == p.Ack(p.ENABLE)
    link.request(p.SetTargets((0, 0, 2000, 0)))
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end:
        st = link.status()
        time.sleep(0.02)
    assert st.motors[2].enabled and st.motors[2].position == 0
    # the loop output saturates; the stall current (1.6 A) is held near the 600 mA limit
    assert 400 <= st.motors[2].current_ma <= 700, st.motors[2]
    st = link.wait_for(lambda s: s.motors[2].faults, timeout=1.5)
    assert st.motors[2].faults == p.FAULT_STALL and not st.motors[2].enabled
    time.sleep(0.01)
    assert link.status().motors[2].current_ma == 0
    board.command('jam 2 0')
    link.request(p.ClearFaults(1 << 2))
    assert link.request(p.Enable(1 << 2)) == p.Ack(p.ENABLE)


def test_overcurrent_when_back_driven(link, board):
    """
    A load back-driving the shaft: no duty keeps the current under the limit, OVERCURRENT.

    (Driven by the loop alone, the limiter keeps the current under max_current.)
    """
    assert link.request(p.SetLimits(0, -50000, 50000, 3000, 1000)) == p.Ack(p.SET_LIMITS)
    assert link.request(p.Enable(1)) == p.Ack(p.ENABLE)
    board.command('overload 0 1')
    st = link.wait_for(lambda s: s.motors[0].faults, timeout=1.5)
    # Once the bridge is off nothing brakes the shaft: the load spins it beyond any speed the
    # motor could reach, which may add ENCODER before this STATUS.
    assert st.motors[0].faults & p.FAULT_OVERCURRENT and not st.motors[0].enabled, st
    assert not st.motors[0].faults & ~(p.FAULT_OVERCURRENT | p.FAULT_ENCODER), st
    assert st.motors[0].position < -50  # pushed back against the loop
    board.command('overload 0 0')
    link.wait_for(lambda s: s.motors[0].velocity == 0, timeout=2.0)
    assert link.request(p.ClearFaults(1)) == p.Ack(p.CLEAR_FAULTS)
    assert not link.status().motors[0].faults  # disabled: no current, the cause is gone


def test_sf_fault_from_command_line(firmware):
    """--sf-fault M@T[:D]: the runner pulls motor M's SF line low at T ms for D ms."""
    b = SimBoard('--sf-fault', '1@600:300')
    try:
        c = Link(b.path)
        assert isinstance(c.request(p.HelloReq(), timeout=5.0), p.Hello)
        assert c.request(p.Enable(ALL)) == p.Ack(p.ENABLE)
        st = c.wait_for(lambda s: s.motors[1].faults, timeout=3.0)
        assert st.motors[1].faults == p.FAULT_DRIVER and not st.motors[1].enabled
        assert st.uptime_ms >= 600
        assert all(m.enabled for i, m in enumerate(st.motors) if i != 1)
        c.request(p.ClearFaults(2))
        assert c.status().motors[1].faults == p.FAULT_DRIVER  # SF still low
        c.wait_for(lambda s: s.uptime_ms > 950)
        assert c.request(p.ClearFaults(2)) == p.Ack(p.CLEAR_FAULTS)
        assert not c.status().motors[1].faults
        c.close()
    finally:
        b.close()


def test_watchdog_in_real_milliseconds(link):
    """SET_WATCHDOG 100: silence of 50 ms is fine, 300 ms trips it."""
    assert link.request(p.SetWatchdog(100)) == p.Ack(p.SET_WATCHDOG)
    assert link.request(p.Enable(1)) == p.Ack(p.ENABLE)
    time.sleep(0.05)
    assert link.status().motors[0].enabled
    time.sleep(0.3)
    st = link.status()
    assert st.watchdog_tripped and st.motors[0].faults == p.FAULT_WATCHDOG
