"""
Board logic of protocol v1 without any I/O: what the firmware does, in Python.

:class:`BoardLogic` answers request frames (``handle(frame, now) -> reply bytes``) and runs
the position loops, fault detection and the watchdog (``advance(now)``) over a list of
motor plants (see :mod:`hedra_driver.plant`).  Time is passed in explicitly (seconds, any
monotonic origin), so it runs under a wall clock (the mock board) or a simulated one.
The behaviour follows PROTOCOL.md's "Board behaviour" section.
"""

from dataclasses import dataclass, field
import math
from typing import Callable, List, Optional, Sequence

from hedra_driver import protocol as p


# The setpoint slows into its target: at most APPROACH_RATE x the distance left per second
# (a first-order approach, time constant 50 ms, well below the position loop's own), so the
# motor arrives without the overshoot of a setpoint that stops dead at full speed.
APPROACH_RATE = 20.0  # 1/s
SNAP_COUNTS = 0.5  # the setpoint jumps onto the target from closer than this


def next_setpoint(setpoint: float, target: int, position: int, max_speed: float, kp: float,
                  dt: float) -> float:
    """
    Return the setpoint one loop period on: toward ``target``, never past it.

    It moves at most ``max_speed`` counts/s and ``APPROACH_RATE`` x the distance left, and
    stays within ``1 / kp`` counts of ``position`` (the error at which the duty saturates): a
    setpoint that ran ahead of a motor that cannot follow would be reached at full speed.
    """
    to_go = target - setpoint
    step = min(max_speed * dt, abs(to_go) * APPROACH_RATE * dt)
    if abs(to_go) <= max(step, SNAP_COUNTS):
        setpoint = float(target)
    else:
        setpoint += math.copysign(step, to_go)
    if kp > 0.0:
        lead = 1.0 / kp
        setpoint = max(position - lead, min(position + lead, setpoint))
    return setpoint


@dataclass
class MotorState:
    """Firmware-side state of one motor."""

    enabled: bool = False
    target: int = 0
    setpoint: float = 0.0
    integral: float = 0.0
    prev_error: float = 0.0
    faults: int = 0
    offset: float = 0.0  # plant position that reads as encoder 0
    position: int = 0
    raw: float = 0.0
    velocity: float = 0.0
    current: float = 0.0  # A
    duty: float = 0.0
    kp: float = p.DEFAULT_KP
    ki: float = p.DEFAULT_KI
    kd: float = p.DEFAULT_KD
    i_limit: float = p.DEFAULT_I_LIMIT
    min_pos: int = p.DEFAULT_MIN_POS
    max_pos: int = p.DEFAULT_MAX_POS
    max_speed: int = p.DEFAULT_MAX_SPEED
    max_current: int = p.DEFAULT_MAX_CURRENT
    cmd_speed: int = 0  # per-frame override from SET_TARGETS, 0 = max_speed
    cmd_current: int = 0
    over_current_s: float = 0.0
    saturated_s: float = 0.0
    saturated_from: int = 0
    loop_output: float = 0.0  # position loop output before the current limit
    current_scale: float = 1.0
    encoder_glitch: int = 0  # counts added once at the next loop (fault injection)
    history: List[int] = field(default_factory=list)


class BoardLogic:
    """Protocol v1 board over ``plants`` (one per motor)."""

    def __init__(self, plants: Sequence, counts_per_rev: int = 20, loop_hz: int = 1000,
                 firmware=(0, 1, 0), protocol_version: int = p.PROTOCOL_VERSION,
                 now: float = 0.0, tick_hook: Optional[Callable[[float], None]] = None):
        """
        Create a board in its reset state.

        :param plants: motor plants, ``step(dt, duty) -> (counts, amps)``; 1 ... 64.
        :param counts_per_rev: reported in HELLO.
        :param loop_hz: position loop rate (reported in HELLO).
        :param protocol_version: reported in HELLO (change it to test a host's check).
        :param tick_hook: called with ``dt`` once per loop period before the motors step
            (a physics-backed board steps its world there).
        """
        if not 1 <= len(plants) <= p.MAX_MOTORS:
            raise ValueError(f'a board has 1 ... {p.MAX_MOTORS} motors, got {len(plants)}')
        self.plants = list(plants)
        self.n = len(self.plants)
        self.counts_per_rev = int(counts_per_rev)
        self.loop_hz = int(loop_hz)
        self.dt = 1.0 / self.loop_hz
        self.firmware = tuple(firmware)
        self.protocol_version = int(protocol_version)
        self.tick_hook = tick_hook
        self.reset(now)

    # ------------------------------------------------------------------ state

    def reset(self, now: float) -> bytes:
        """Reset as power-up/DTR does; return the boot HELLO frame to send."""
        self.boot_time = now
        self.time = now
        self.last_rx = now
        self.watchdog_ms = p.DEFAULT_WATCHDOG_MS
        self.watchdog_tripped = False
        self.watchdog_armed = True
        self.rx_errors = 0
        self.motors = []
        for plant in self.plants:
            raw = float(getattr(plant, 'position', 0.0))
            self.motors.append(MotorState(offset=raw, raw=raw))
        return self.hello_frame(0)

    def hello(self) -> p.Hello:
        """Return the HELLO this board sends."""
        major, minor, patch = self.firmware
        return p.Hello(self.protocol_version, major, minor, patch, self.n, self.counts_per_rev,
                       self.loop_hz, self.watchdog_ms)

    def hello_frame(self, seq: int) -> bytes:
        """HELLO frame bytes."""
        return p.encode(self.hello(), seq)

    def status(self, now: float) -> p.Status:
        """Return the STATUS at ``now``."""
        flags = (p.BOARD_WATCHDOG_TRIPPED if self.watchdog_tripped else 0) | \
            (p.BOARD_FAULT_LATCHED if any(m.faults for m in self.motors) else 0)
        motors = tuple(
            p.MotorStatus(
                m.position, int(max(-32767, min(32767, round(m.velocity)))),
                int(max(0, min(65535, round(abs(m.current) * 1000.0)))), m.faults & 0xFF,
                (p.STATE_ENABLED if m.enabled else 0)
                | (p.STATE_AT_TARGET if abs(m.target - m.position) <= p.AT_TARGET_COUNTS
                   else 0))
            for m in self.motors)
        uptime = int((now - self.boot_time) * 1000.0) & 0xFFFFFFFF
        return p.Status(uptime, flags, min(self.rx_errors, 0xFFFF), motors)

    def count_rx_error(self, count: int = 1) -> None:
        """Count frames dropped for bad length or CRC (the parser's errors)."""
        self.rx_errors = min(0xFFFF, self.rx_errors + count)

    # ------------------------------------------------------------------ requests

    def handle(self, frame: p.Frame, now: float) -> bytes:
        """Act on one valid request frame and return the reply frame's bytes."""
        self.advance(now)
        self.last_rx = now
        self.watchdog_armed = True
        seq = frame.seq

        def nack(reason):
            return p.encode(p.Nack(frame.type, reason), seq)

        if frame.type not in p.REQUEST_TYPES:
            return nack(p.NACK_UNKNOWN_TYPE)
        try:
            msg = p.decode(frame)
        except p.DecodeError as exc:
            return nack(exc.reason)
        handler = getattr(self, '_on_' + type(msg).__name__)
        reason = handler(msg)
        if reason == 'status':
            return p.encode(self.status(now), seq)
        if reason == 'hello':
            return self.hello_frame(seq)
        if reason:
            return nack(reason)
        return p.encode(p.Ack(frame.type), seq)

    def _mask_ok(self, mask: int) -> bool:
        return mask >> self.n == 0

    def _index_ok(self, motor: int) -> bool:
        return motor == p.ALL_MOTORS or motor < self.n

    def _selected(self, motor: int) -> List[MotorState]:
        return self.motors if motor == p.ALL_MOTORS else [self.motors[motor]]

    def _on_HelloReq(self, msg):
        return 'hello'

    def _on_GetStatus(self, msg):
        return 'status'

    def _on_SetTargets(self, msg: p.SetTargets):
        if len(msg.targets) != self.n:
            return p.NACK_BAD_LENGTH
        for m, t in zip(self.motors, msg.targets):
            if not m.min_pos <= t <= m.max_pos:
                return p.NACK_OUT_OF_RANGE
        for i, (m, t) in enumerate(zip(self.motors, msg.targets)):
            m.target = t
            m.cmd_speed = msg.max_speeds[i] if msg.max_speeds else 0
            m.cmd_current = msg.max_currents[i] if msg.max_currents else 0
        return 'status'

    def _on_Enable(self, msg: p.Enable):
        if not self._mask_ok(msg.mask):
            return p.NACK_BAD_MOTOR
        selected = [self.motors[i] for i in msg.motors()]
        if any(m.faults for m in selected):
            return p.NACK_FAULT_LATCHED
        for m in selected:
            if not m.enabled:
                m.target = m.position
                m.setpoint = float(m.position)
                m.integral = 0.0
                m.prev_error = 0.0
                m.saturated_s = m.over_current_s = 0.0
                m.current_scale = 1.0
                m.enabled = True
        return None

    def _on_Disable(self, msg: p.Disable):
        # A stop is never refused: bits of motors the board does not have are ignored.
        for i in msg.motors():
            if i < self.n:
                self._disable(self.motors[i])
        return None

    def _on_Zero(self, msg: p.Zero):
        if not self._mask_ok(msg.mask):
            return p.NACK_BAD_MOTOR
        selected = [self.motors[i] for i in msg.motors()]
        if any(m.enabled for m in selected):
            return p.NACK_OUT_OF_RANGE
        for m in selected:
            m.offset = m.raw
            m.position = 0
            m.target = 0
            m.setpoint = 0.0
            m.history.clear()
        return None

    def _on_SetGains(self, msg: p.SetGains):
        if not self._index_ok(msg.motor):
            return p.NACK_BAD_MOTOR
        values = (msg.kp, msg.ki, msg.kd, msg.i_limit)
        if any(not math.isfinite(v) or v < 0 for v in values):
            return p.NACK_OUT_OF_RANGE
        for m in self._selected(msg.motor):
            m.kp, m.ki, m.kd, m.i_limit = values
        return None

    def _on_SetLimits(self, msg: p.SetLimits):
        if not self._index_ok(msg.motor):
            return p.NACK_BAD_MOTOR
        if msg.min_pos > msg.max_pos:
            return p.NACK_OUT_OF_RANGE
        for m in self._selected(msg.motor):
            m.min_pos, m.max_pos = msg.min_pos, msg.max_pos
            m.max_speed, m.max_current = msg.max_speed, msg.max_current
        return None

    def _on_ClearFaults(self, msg: p.ClearFaults):
        if not self._mask_ok(msg.mask):
            return p.NACK_BAD_MOTOR
        for i in msg.motors():
            m, plant = self.motors[i], self.plants[i]
            keep = 0
            if getattr(plant, 'driver_fault', False):
                keep |= p.FAULT_DRIVER
            if not m.min_pos - 50 <= m.position <= m.max_pos + 50:
                keep |= p.FAULT_TRAVEL_LIMIT
            m.faults &= keep
        self.watchdog_tripped = False
        return None

    def _on_SetWatchdog(self, msg: p.SetWatchdog):
        if not p.WATCHDOG_MIN_MS <= msg.watchdog_ms <= p.WATCHDOG_MAX_MS:
            return p.NACK_OUT_OF_RANGE
        self.watchdog_ms = msg.watchdog_ms
        return None

    # ------------------------------------------------------------------ loop

    def _disable(self, m: MotorState) -> None:
        m.enabled = False
        m.duty = 0.0
        m.integral = 0.0

    def _fault(self, m: MotorState, bit: int) -> None:
        m.faults |= bit
        self._disable(m)

    def advance(self, now: float, max_steps: int = 2000, watchdog: bool = True) -> None:
        """
        Run the loop periods between the last call and ``now`` (at most ``max_steps``).

        ``watchdog=False`` replays them without the watchdog check: for a host process that
        could not run the board for a while and has not read the bytes that came meanwhile.
        """
        steps = int((now - self.time) / self.dt)
        if steps <= 0:
            return
        if steps > max_steps:  # far behind (a stalled process): do not replay it all
            self.time = now - max_steps * self.dt
            steps = max_steps
        for _ in range(steps):
            self.time += self.dt
            self._tick(self.time, watchdog)

    def _tick(self, now: float, watchdog: bool = True) -> None:
        dt = self.dt
        if not watchdog:
            self.last_rx = max(self.last_rx, now - self.watchdog_ms / 1000.0)
        if self.watchdog_armed and (now - self.last_rx) * 1000.0 > self.watchdog_ms:
            self.watchdog_armed = False  # re-armed by the next valid frame
            self.watchdog_tripped = True  # board flag bit 0, sticky until CLEAR_FAULTS
            for m in self.motors:
                if m.enabled:
                    self._fault(m, p.FAULT_WATCHDOG)
        if self.tick_hook is not None:
            self.tick_hook(dt)
        for m, plant in zip(self.motors, self.plants):
            self._motor_tick(m, plant, dt)

    def _motor_tick(self, m: MotorState, plant, dt: float) -> None:
        duty = self._control(m, dt) if m.enabled else 0.0
        m.duty = duty
        raw, current = plant.step(dt, duty)
        raw = float(raw)
        if m.encoder_glitch:  # a miscount: the counter jumps and stays off
            m.offset -= m.encoder_glitch
            m.encoder_glitch = 0
        prev = m.position
        m.raw = raw
        m.position = int(round(raw - m.offset))
        m.current = float(current)
        step = m.position - prev
        m.history.append(m.position)
        if len(m.history) > 20:
            del m.history[0]
        window = (len(m.history) - 1) * dt
        if window > 0:
            m.velocity = (m.history[-1] - m.history[0]) / window
        possible = 4 * max(getattr(plant, 'no_load_speed', 4000.0), 1.0) * dt + 4
        if abs(step) > possible:
            self._fault(m, p.FAULT_ENCODER)
        if getattr(plant, 'driver_fault', False):
            self._fault(m, p.FAULT_DRIVER)
        if not m.min_pos - 50 <= m.position <= m.max_pos + 50:
            self._fault(m, p.FAULT_TRAVEL_LIMIT)
        limit = m.cmd_current or m.max_current
        if m.enabled and m.current * 1000.0 > limit:
            m.over_current_s += dt
            if m.over_current_s >= 0.1:
                self._fault(m, p.FAULT_OVERCURRENT)
        else:
            m.over_current_s = 0.0
        if m.enabled and abs(m.loop_output) >= 0.99:  # the loop output, before current limit
            if m.saturated_s == 0.0:
                m.saturated_from = m.position
            m.saturated_s += dt
            if m.saturated_s >= 0.5 and abs(m.position - m.saturated_from) < 2:
                self._fault(m, p.FAULT_STALL)
            elif m.saturated_s >= 0.5:
                m.saturated_s = 0.0
        else:
            m.saturated_s = 0.0

    def _control(self, m: MotorState, dt: float) -> float:
        m.setpoint = next_setpoint(m.setpoint, m.target, m.position, m.cmd_speed or m.max_speed,
                                   m.kp, dt)
        error = m.setpoint - m.position
        if m.setpoint == m.target:  # integrate while holding, not while moving (windup)
            m.integral += error * dt
        if m.ki > 0:
            bound = m.i_limit / m.ki
            m.integral = max(-bound, min(bound, m.integral))
        else:
            m.integral = 0.0
        derivative = (error - m.prev_error) / dt
        m.prev_error = error
        duty = m.kp * error + m.ki * m.integral + m.kd * derivative
        duty = max(-1.0, min(1.0, duty))
        m.loop_output = duty
        # Current limit: scale the duty down while the current is above the limit and let
        # the scale recover (at 2 /s) while it is below.
        limit_a = (m.cmd_current or m.max_current) / 1000.0
        if limit_a <= 0:
            m.current_scale = 0.0
        elif abs(m.current) > limit_a:
            m.current_scale = max(0.0, m.current_scale * limit_a / abs(m.current))
        else:
            m.current_scale = min(1.0, m.current_scale + 2.0 * dt)
        return duty * m.current_scale
