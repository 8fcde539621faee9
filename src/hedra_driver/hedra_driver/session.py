"""
BoardSession: one board's link, calibration and safety, without ROS.

The driver's core.  It owns a :class:`~hedra_driver.link.SerialLink`, the calibration and the
:class:`~hedra_driver.safety.SafetyMachine`, and does what the node's callbacks ask: set the
board up after every handshake (:meth:`BoardSession.setup`, retried as a whole), run one
cycle (:meth:`BoardSession.tick`: reconnect, or handle the replies that arrived and write
one request), check and follow commands, e-stop, enable, clear faults, home, stop, close.
Every method takes the time (``now``, seconds of one monotonic clock) and returns an
:class:`Outcome`: accepted or not, a message, the log lines (:class:`Event`, already
throttled), whether the status is worth publishing at once, and the frames written.  The
session never calls back into its owner and imports nothing of ROS, so the rules (rate
limiting, fault checks, setup sequence, command checks) are tested with a mock board alone.
"""

from dataclasses import dataclass, field, fields
import math
import os
from typing import Dict, List, Optional, Sequence, Tuple

from hedra_driver import protocol as p
from hedra_driver import safety
from hedra_driver.link import CONNECTED, LinkError, LinkLost, NoReply, SerialLink
from hedra_driver.mapping import ActuatorCalibration, Calibration

# Requests written whose replies are still due, not overdue (each STATUS takes 4.8 ms on the
# wire at 115200 baud: these bound the reply backlog well inside reply_timeout).  A cycle tick
# writes only below CYCLE_IN_FLIGHT; an accepted command is written at once below
# COMMAND_IN_FLIGHT, else the next tick sends its targets.  Overdue requests (most likely
# corrupted on their way to the board) do not count: on a noisy line the host keeps asking
# every cycle instead of waiting out reply_timeout, so the board is heard.
CYCLE_IN_FLIGHT = 2
COMMAND_IN_FLIGHT = 4

DEBUG, INFO, WARNING, ERROR = 'debug', 'info', 'warning', 'error'

PORT_HINT = 'is the board plugged in? (ls /dev/ttyACM* /dev/ttyUSB*)'
PERMISSION_HINT = 'add the user to the dialout group (sudo usermod -aG dialout $USER, then ' \
                  'log in again)'


@dataclass(frozen=True)
class SessionSettings:
    """What a session needs to know, with the node's parameter defaults (units in names)."""

    port: str = '/dev/ttyACM0'
    baud: int = 115200
    watchdog_ms: int = 250
    cycle_rate: float = 100.0  # Hz
    command_timeout: float = 0.5  # s
    reply_timeout: float = 0.04  # s per attempt
    retries: int = 2
    garbled_timeout: float = 1.0  # s of bytes without a valid frame before the link is lost
    reconnect_backoff_initial: float = 0.1  # s
    reconnect_backoff_max: float = 2.0  # s
    settle_delay: float = 0.0  # s
    connect_timeout: float = 3.0  # s
    kp: float = p.DEFAULT_KP
    ki: float = p.DEFAULT_KI
    kd: float = p.DEFAULT_KD
    i_limit: float = p.DEFAULT_I_LIMIT

    @classmethod
    def names(cls) -> Tuple[str, ...]:
        """List the fields; the node declares a parameter for each."""
        return tuple(f.name for f in fields(cls))

    def problems(self) -> List[str]:
        """Return what is inconsistent between fields (ranges are the node's descriptors)."""
        out = []
        if self.reconnect_backoff_max < self.reconnect_backoff_initial:
            out.append(f'reconnect_backoff_max ({self.reconnect_backoff_max}) < '
                       f'reconnect_backoff_initial ({self.reconnect_backoff_initial})')
        return out


@dataclass(frozen=True)
class Event:
    """One line for the owner's log."""

    level: str
    text: str


@dataclass
class Outcome:
    """What a session call did."""

    ok: bool = True
    message: str = ''
    events: List[Event] = field(default_factory=list)
    publish: bool = False  # the state changed in a way worth publishing at once
    frames_written: int = 0


@dataclass(frozen=True)
class Snapshot:
    """The session's state for a status message (read-only copies)."""

    link_state: str  # link.DISCONNECTED / CONNECTING / CONNECTED
    driver_state: str
    fault_reason: str
    port: str
    hello: Optional[p.Hello]
    status: Optional[p.Status]
    motor_names: Tuple[str, ...]
    counters: Dict[str, int]
    last_error: str


class BoardSession:
    """One board: link, calibration, safety; see the module docstring."""

    COUNTERS = ('frames_sent', 'frames_received', 'crc_errors', 'timeouts', 'reconnects',
                'bad_replies')

    def __init__(self, settings: SessionSettings, calibration: Calibration,
                 link: Optional[SerialLink] = None):
        """
        Prepare a session (nothing is opened before :meth:`setup`).

        :param link: the link to use (tests pass one with their own serial factory);
            default a :class:`SerialLink` built from ``settings``.
        """
        self.settings = settings
        self.calibration = calibration
        self.safety = safety.SafetyMachine()
        self.link = link or SerialLink(
            settings.port, settings.baud, timeout=settings.reply_timeout,
            retries=settings.retries, settle_delay=settings.settle_delay,
            backoff_initial=settings.reconnect_backoff_initial,
            backoff_max=settings.reconnect_backoff_max,
            garbled_timeout=settings.garbled_timeout)
        self.goals: Dict[int, int] = {}  # motor -> target counts (travel-clamped)
        self.sent: Dict[int, float] = {}  # motor -> rate-limited target last sent
        self.speed_limits: Dict[int, float] = {}  # motor -> counts/s
        self.current_limits: Dict[int, int] = {}  # motor -> mA
        self.last_cycle: Optional[float] = None  # when the last cycle request was written
        self.lost_at: Optional[float] = None
        self.link_losses = 0  # times a connected link was lost (a setup retry is not one)
        self.commands_written_at_once = 0
        self.commands_left_to_the_cycle = 0
        self._checked: Optional[p.Status] = None  # the last STATUS given to the fault checks
        self._said: Dict[str, float] = {}  # throttle key -> when last said

    # ------------------------------------------------------------------ helpers

    def _say(self, out: Outcome, level: str, text: str, now: Optional[float] = None,
             key: str = '', every: float = 0.0) -> None:
        """Add a log line; with ``every`` > 0, at most once per ``every`` s per ``key``."""
        if every > 0.0 and now is not None:
            key = key or text
            last = self._said.get(key)
            if last is not None and now - last < every:
                return
            self._said[key] = now
        out.events.append(Event(level, text))

    def _everything(self) -> int:
        return (1 << self.link.hello.motor_count) - 1

    @property
    def connected(self) -> bool:
        """Whether the link is up (handshake and setup done, no loss since)."""
        return self.link.connected

    def counters(self) -> Dict[str, int]:
        """Count frames, CRC errors, timeouts, reconnects, bad replies and losses."""
        counts = {name: getattr(self.link, name) for name in self.COUNTERS}
        counts['link_losses'] = self.link_losses
        return counts

    # ------------------------------------------------------------------ setup

    def port_problem(self) -> str:
        """Say why the port cannot be opened now (missing, forbidden), or ''."""
        port = self.settings.port
        if '://' in port:
            return ''  # a pyserial URL, not a device file
        if not os.path.exists(port):
            return f'no serial device {port}: {PORT_HINT}'
        if not os.access(port, os.R_OK | os.W_OK):
            return f'no permission to open {port}: {PERMISSION_HINT}'
        return ''

    def setup(self, now: float, clock=None) -> Outcome:
        """
        Open the port, handshake and set the board up; retried as a whole until it works.

        Blocking, for a lifecycle configure: at most ``connect_timeout`` s (``clock`` gives
        the time while waiting; default the link's).  A missing or forbidden port and a
        board of another protocol fail at once.
        """
        out = Outcome()
        clock = clock or self.link.clock
        problem = self.port_problem()
        if problem:
            out.ok, out.message = False, problem
            return out
        before = self.link.frames_sent
        deadline = clock() + self.settings.connect_timeout
        attempts = 0
        while True:
            left = deadline - clock()
            if left > 0 and self.link.connect(left):
                attempts += 1
                if self._board_setup(now, out):
                    out.frames_written = self.link.frames_sent - before
                    return out
            if self.link.refused or clock() >= deadline:
                break
        out.ok = False
        why = self.link.refused or self.link.last_error or 'no answer'
        out.message = f'no board on {self.settings.port} within ' \
                      f'{self.settings.connect_timeout:g} s ({attempts} setups tried): {why}'
        out.frames_written = self.link.frames_sent - before
        return out

    def _board_setup(self, now: float, out: Outcome) -> bool:
        """Set the board up after a handshake; False (link closed for a retry) on failure."""
        link, cal, st = self.link, self.calibration, self.settings
        hello = link.hello
        if cal.motor_count > hello.motor_count:
            why = f'calibration uses motor {cal.motor_count - 1} but the board has ' \
                  f'{hello.motor_count} motors'
            self._say(out, ERROR, why)
            link.lose(why)
            link.refused = why
            return False
        requests = [p.Disable(self._everything()), p.SetWatchdog(st.watchdog_ms),
                    p.SetGains(p.ALL_MOTORS, st.kp, st.ki, st.kd, st.i_limit)]
        for act in cal.actuators:
            lo, hi = act.count_limits
            requests.append(p.SetLimits(
                act.motor, lo, hi, int(min(65535, act.speed_to_counts(act.max_cable_speed))),
                int(round(act.max_current * 1000))))
        try:
            for req in requests:
                reply = link.request(req)
                if not isinstance(reply, p.Ack):
                    why = f'board refused {req}: {reply}'
                    self._say(out, ERROR, why)
                    link.lose(why)
                    link.refused = why
                    return False
            status = link.request(p.GetStatus())
            watchdog_only = [i for i, m in enumerate(status.motors)
                             if m.faults and not m.faults & ~p.FAULT_WATCHDOG]
            if watchdog_only or status.watchdog_tripped:
                # The trip is the board's answer to the host's own silence (before it
                # connected, or the link loss it went through): the driver is IDLE and needs
                # ~/enable and a new command anyway.  CLEAR_FAULTS (mask 0 if no motor
                # tripped) also clears the board flag.
                link.request(p.ClearFaults(p.mask_of(watchdog_only)))
                if watchdog_only:
                    self._say(out, INFO, f'cleared the watchdog trip on motors '
                                         f'{watchdog_only} left by the host silence')
                status = link.request(p.GetStatus())
        except NoReply as exc:
            self._say(out, WARNING, f'board setup failed, retrying it: {exc}')
            link.restart(f'board setup failed: {exc}')
            return False
        except LinkError as exc:
            self._say(out, ERROR, f'board setup failed: {exc}')
            return False
        self.safety.connected()
        self._clear_motion()
        self.lost_at = None
        self._checked = None
        self._check_status(status, now, out)
        self._checked = status
        return True

    # ------------------------------------------------------------------ the cycle

    def tick(self, now: float) -> Outcome:
        """
        Run one cycle: reconnect, or handle what arrived and write one request.

        Reconnecting is a handshake and the board setup.  The request is SET_TARGETS while
        moving, else GET_STATUS (the board's keep-alive); none when one went less than half
        a cycle ago or replies are late.
        """
        out = Outcome()
        before = self.link.frames_sent
        link = self.link
        if not link.connected:
            if link.poll():
                if self._board_setup(now, out):
                    self._say(out, INFO, f'reconnected to {link.port} (reconnect '
                                         f'{link.reconnects}); motors disabled until '
                                         '~/enable and a new command')
                    out.publish = True
            out.frames_written = link.frames_sent - before
            return out
        if self._service_link(now, out):
            if self.last_cycle is None or now - self.last_cycle >= 0.5 / self.settings.cycle_rate:
                if link.awaiting() < CYCLE_IN_FLIGHT:
                    self._send_cycle(now, out)
        out.frames_written = link.frames_sent - before
        return out

    def _service_link(self, now: float, out: Outcome) -> bool:
        """Expire requests, handle replies that arrived (NACK, faults); False if lost."""
        link = self.link
        try:
            link.check()
        except LinkError as exc:
            self._lost(str(exc), now, out)
            return False
        for request, reply in link.take_completed():
            if request.TYPE == p.SET_TARGETS and isinstance(reply, p.Nack):
                self._say(out, ERROR, f'board refused targets ({reply.reason_name}); disabling')
                self.safety.board_fault(f'board refused SET_TARGETS: {reply.reason_name}')
                self._stop_motors('targets refused', now, out)
                out.publish = True
        st = link.last_status
        if st is not None and st is not self._checked:
            self._checked = st
            self._check_status(st, now, out)
        return link.connected

    def _send_cycle(self, now: float, out: Outcome) -> None:
        """Write one request without waiting: SET_TARGETS while moving, else GET_STATUS."""
        dt = 0.0 if self.last_cycle is None else min(0.1, max(0.0, now - self.last_cycle))
        self.last_cycle = now
        link = self.link
        try:
            if not self.safety.motors_on and self._board_has_enabled_motor():
                link.send(p.Disable(self._everything()))
            if self.safety.may_move and self.goals and link.last_status is not None:
                link.send(self._targets_frame(dt))
            else:
                link.send(p.GetStatus())
        except LinkError as exc:
            self._lost(str(exc), now, out)

    def _board_has_enabled_motor(self) -> bool:
        st = self.link.last_status
        return st is None or any(m.enabled for m in st.motors)

    def _targets_frame(self, dt: float) -> p.SetTargets:
        """Targets rate-limited to each actuator's speed, from the last sent toward the goal."""
        st = self.link.last_status
        by_motor = self.calibration.by_motor()
        targets, speeds, currents = [], [], []
        for i in range(self.link.hello.motor_count):
            position = st.motors[i].position
            act = by_motor.get(i)
            if act is None:
                targets.append(position)
                speeds.append(0)
                currents.append(0)
                continue
            speed = self.speed_limits.get(i, act.speed_to_counts(act.max_cable_speed))
            sent = self.sent.setdefault(i, float(position))
            goal = self.goals.get(i)
            if goal is not None:
                step = speed * dt
                sent += max(-step, min(step, goal - sent))
                self.sent[i] = sent
            target, _ = act.clamp_counts(int(round(sent)))
            targets.append(target)
            speeds.append(int(max(1, min(65535, round(speed)))))
            currents.append(self.current_limits.get(i, 0))
        return p.SetTargets(tuple(targets), tuple(speeds), tuple(currents))

    def _check_status(self, st: p.Status, now: float, out: Outcome) -> None:
        """Latch FAULT for board faults or a motor the board disabled; keep motors off."""
        reasons = []
        for act in self.calibration.actuators:
            m = st.motors[act.motor]
            if m.faults:
                reasons.append(f'{"+".join(p.fault_names(m.faults))} on {act.name}')
            elif self.safety.state == safety.ENABLED and not m.enabled:
                reasons.append(f'{act.name} disabled by the board')
        if reasons and self.safety.state != safety.ESTOP:
            if self.safety.state != safety.FAULT:
                self._say(out, ERROR, f'board fault: {"; ".join(reasons)}; motors disabled, '
                                      'call ~/clear_fault')
                out.publish = True
            self.safety.board_fault('; '.join(reasons))
        if not self.safety.motors_on and any(m.enabled for m in st.motors) and \
                self.link.connected:
            try:
                self.link.send(p.Disable((1 << len(st.motors)) - 1))
            except LinkError as exc:
                self._lost(str(exc), now, out)

    def _lost(self, why: str, now: float, out: Outcome) -> None:
        result = self.safety.link_lost(why)
        self.link_losses += 1
        self._clear_motion()
        self.lost_at = now
        self._say(out, ERROR, f'link lost ({why}); was {result.before}; reconnecting with '
                              'backoff, motors stay disabled until ~/enable')
        out.publish = True

    def _clear_motion(self) -> None:
        self.goals.clear()
        self.sent.clear()

    def _stop_motors(self, why: str, now: float, out: Outcome) -> None:
        """Forget the goals and DISABLE every motor (blocking, bounded)."""
        self._clear_motion()
        link = self.link
        if not link.connected:
            return
        try:
            link.request(p.Disable(self._everything()))
        except NoReply as exc:
            # The next cycle sends DISABLE again while a board motor is on.
            self._say(out, WARNING, f'{why}: DISABLE unanswered ({exc}); the cycle repeats it')
        except LinkError as exc:
            self._lost(str(exc), now, out)

    # ------------------------------------------------------------------ commands

    def _fresh(self, age: Optional[float], what: str, now: float, out: Outcome) -> bool:
        limit = self.settings.command_timeout
        if age is None:
            out.message = f'{what} rejected: header.stamp not set'
        elif abs(age) > limit:
            out.message = f'{what} rejected: stale ({age:.3f} s old, limit {limit} s)'
        else:
            return True
        out.ok = False
        self._say(out, WARNING, out.message, now, key=what + ' stale', every=1.0)
        return False

    def _accepting(self, what: str, now: float, out: Outcome) -> bool:
        if self.safety.state == safety.ENABLED and self.safety.active:
            return True
        out.ok = False
        out.message = f'{what} ignored: driver {self.safety.state}' \
                      f'{"" if self.safety.active else " (inactive)"}'
        self._say(out, WARNING, out.message, now, key=what + ' ignored', every=2.0)
        return False

    def _reject(self, what: str, why: str, now: float, out: Outcome) -> Outcome:
        out.ok, out.message = False, f'{what} rejected: {why}'
        self._say(out, WARNING, out.message, now, key=what + ' rejected', every=1.0)
        return out

    def _set_goal(self, act: ActuatorCalibration, counts: int, what: str, now: float,
                  out: Outcome) -> None:
        clamped, was = act.clamp_counts(counts)
        if was:
            self._say(out, WARNING, f'{what}: {act.name} target clamped to travel limits '
                                    f'[{act.min_rest_length:.4f}, {act.max_rest_length:.4f}] m',
                      now, key=f'{what} clamp {act.name}', every=1.0)
        self.goals[act.motor] = clamped

    def _unknown(self, what: str, names: Sequence[str], now: float, out: Outcome) -> None:
        by_name = self.calibration.by_name()
        unknown = [n for n in names if n not in by_name]
        if unknown:
            self._say(out, WARNING, f'{what}: unknown actuators ignored: {unknown}', now,
                      key=what + ' unknown', every=5.0)

    def cable_command(self, names: Sequence[str], lengths: Sequence[float],
                      age: Optional[float], now: float, refused: str = '') -> Outcome:
        """
        Follow rest lengths (m) for every ``command: cable`` actuator, if fresh and ENABLED.

        :param age: seconds since the command's stamp (None: no stamp).
        :param refused: why the command's producer marked it not to follow ('' = OK).
        """
        what = 'cable command'
        out = Outcome()
        if refused:
            out.ok, out.message = False, f'{what} not followed: {refused}'
            self._say(out, WARNING, out.message, now, key=what + ' refused', every=1.0)
            return out
        if not self._fresh(age, what, now, out) or not self._accepting(what, now, out):
            return out
        names, lengths = list(names), list(lengths)
        if len(names) != len(lengths):
            return self._reject(what, f'{len(names)} names, {len(lengths)} rest lengths',
                                now, out)
        by_name = self.calibration.by_name()
        self._unknown(what, names, now, out)
        given = {n: v for n, v in zip(names, lengths) if n in by_name}
        missing = [a.name for a in self.calibration.cable_actuators() if a.name not in given]
        if missing:
            return self._reject(what, f'missing actuators {missing}', now, out)
        if not all(math.isfinite(v) for v in given.values()):
            return self._reject(what, 'non-finite rest length', now, out)
        for name, length in given.items():
            act = by_name[name]
            self._set_goal(act, act.length_to_counts(length), what, now, out)
        self.safety.command()
        self._write_now(now, out)
        return out

    def actuator_command(self, names: Sequence[str], targets: Sequence[float], kind: str,
                         max_speeds: Sequence[float], max_currents: Sequence[float],
                         age: Optional[float], now: float) -> Outcome:
        """
        Move named actuators to rest lengths (``kind`` ``rest_length``, m) or ``counts``.

        ``max_speeds`` (m/s or counts/s) and ``max_currents`` (A) are empty or one per name;
        each only lowers the calibration's limit.
        """
        what = 'actuator command'
        out = Outcome()
        if not self._fresh(age, what, now, out) or not self._accepting(what, now, out):
            return out
        names, targets = list(names), list(targets)
        max_speeds, max_currents = list(max_speeds), list(max_currents)
        n = len(names)
        problems = []
        if len(targets) != n or n == 0:
            problems.append(f'{n} names, {len(targets)} targets')
        if kind not in ('rest_length', 'counts'):
            problems.append(f'unknown kind {kind}')
        for label, values in (('max_speeds', max_speeds), ('max_currents', max_currents)):
            if values and len(values) != n:
                problems.append(f'{label} has {len(values)} values for {n} names')
            if any(not math.isfinite(v) or v < 0 for v in values):
                problems.append(f'{label} not finite and >= 0')
        if not all(math.isfinite(t) for t in targets):
            problems.append('non-finite target')
        by_name = self.calibration.by_name()
        known = [i for i, name in enumerate(names) if name in by_name]
        if not problems and not known:
            problems.append(f'no known actuator in {names}')
        if problems:
            return self._reject(what, '; '.join(problems), now, out)
        self._unknown(what, names, now, out)
        for i in known:
            act = by_name[names[i]]
            if kind == 'counts':
                counts = int(round(targets[i]))
                speed = max_speeds[i] if max_speeds else None
            else:
                counts = act.length_to_counts(targets[i])
                speed = act.speed_to_counts(max_speeds[i]) if max_speeds else None
            limit = act.speed_to_counts(act.max_cable_speed)
            self.speed_limits[act.motor] = min(limit, speed) if speed else limit
            if max_currents:
                self.current_limits[act.motor] = int(round(
                    min(act.max_current, max_currents[i]) * 1000))
            else:
                self.current_limits.pop(act.motor, None)
            self._set_goal(act, counts, what, now, out)
        self.safety.command()
        self._write_now(now, out)
        return out

    def _write_now(self, now: float, out: Outcome) -> None:
        """After an accepted command: write its targets at once (split-phase, no wait)."""
        before = self.link.frames_sent
        if self.link.connected and self._service_link(now, out) and self.safety.may_move \
                and self.link.awaiting() < COMMAND_IN_FLIGHT:
            self._send_cycle(now, out)
        written = self.link.frames_sent - before
        if written:
            self.commands_written_at_once += 1
        else:
            self.commands_left_to_the_cycle += 1
        out.frames_written += written

    # ------------------------------------------------------------------ operator actions

    def estop(self, pressed: bool, now: float) -> Outcome:
        """Latch the e-stop and DISABLE at once (pressed), or release the button."""
        out = Outcome()
        before = self.safety.state
        self.safety.estop(bool(pressed))
        if pressed:
            self._stop_motors('e-stop', now, out)
            if before != safety.ESTOP:
                self._say(out, ERROR, 'E-STOP: motors disabled; latched until released and '
                                      '~/clear_fault')
            out.publish = True
        else:
            self._say(out, INFO, 'e-stop released (still latched until ~/clear_fault)')
        return out

    def enable(self, on: bool, now: float) -> Outcome:
        """Enable the motors (IDLE, active): each target = its position; or disable them."""
        out = Outcome()
        if not on:
            self.safety.disable()
            self._stop_motors('disable', now, out)
            out.message = 'motors disabled'
            return out
        result = self.safety.enable()
        if not result.accepted:
            out.ok, out.message = False, result.message
            return out
        if result.before == safety.ENABLED:
            out.message = 'already enabled'
            return out
        mask = p.mask_of(a.motor for a in self.calibration.actuators)
        try:
            reply = self.link.request(p.Enable(mask))
            if isinstance(reply, p.Nack):
                self.safety.disable()
                if reply.reason == p.NACK_FAULT_LATCHED:
                    self.safety.board_fault('ENABLE refused: a fault is latched on the board')
                out.ok, out.message = False, f'board refused ENABLE: {reply.reason_name}'
                return out
            status = self.link.request(p.GetStatus())
        except NoReply as exc:
            self.safety.disable()
            out.ok, out.message = False, f'ENABLE unanswered, motors stay disabled: {exc}'
            return out
        except LinkError as exc:
            self._lost(str(exc), now, out)
            out.ok, out.message = False, f'link lost: {exc}'
            return out
        self.goals.clear()
        self.sent = {i: float(m.position) for i, m in enumerate(status.motors)}
        self.speed_limits.clear()
        self.current_limits.clear()
        self._say(out, INFO, 'motors enabled; waiting for a new command before moving')
        out.message = 'enabled; send a new command to move'
        return out

    def clear_fault(self, now: float) -> Outcome:
        """Clear the latches and the board's faults; a cause still present re-latches."""
        out = Outcome()
        result = self.safety.clear_fault()
        if not result.accepted:
            out.ok, out.message = False, result.message
            return out
        link = self.link
        if not link.connected:
            out.message = 'latches cleared; no link to the board'
            return out
        try:
            link.request(p.ClearFaults(self._everything()))
            st = link.request(p.GetStatus())
        except NoReply as exc:
            out.ok, out.message = False, f'CLEAR_FAULTS unanswered: {exc}'
            return out
        except LinkError as exc:
            self._lost(str(exc), now, out)
            out.ok, out.message = False, f'link lost: {exc}'
            return out
        self._checked = st
        self._check_status(st, now, out)
        if self.safety.state == safety.FAULT:
            out.ok, out.message = False, f'fault still present: {self.safety.reason}'
        else:
            out.message = f'cleared; driver {self.safety.state}'
            self._say(out, INFO, 'faults cleared')
        out.publish = True
        return out

    def home(self, now: float) -> Outcome:
        """ZERO the encoders with the robot in its reference configuration (IDLE only)."""
        out = Outcome(ok=False)
        if self.safety.state != safety.IDLE:
            out.message = f'home needs IDLE (motors disabled), driver is {self.safety.state}'
            return out
        offsets = [a.name for a in self.calibration.actuators if a.zero_offset != 0]
        if offsets:
            out.message = f'home needs zero_offset 0 in the calibration ({offsets})'
            return out
        mask = p.mask_of(a.motor for a in self.calibration.actuators)
        try:
            reply = self.link.request(p.Zero(mask))
            self.link.request(p.GetStatus())
        except NoReply as exc:
            out.message = f'ZERO unanswered: {exc}'
            return out
        except LinkError as exc:
            self._lost(str(exc), now, out)
            out.message = f'link lost: {exc}'
            return out
        out.ok = isinstance(reply, p.Ack)
        out.message = 'encoders zeroed at the reference configuration' if out.ok \
            else f'board refused ZERO: {reply}'
        return out

    def activate(self) -> None:
        """Allow motion (the motors stay off until :meth:`enable`)."""
        self.safety.activate()

    def stop(self, why: str, now: float) -> Outcome:
        """Deactivate: motors off, DISABLE sent (bounded wait)."""
        out = Outcome()
        self.safety.deactivate()
        self._stop_motors(why, now, out)
        return out

    def close(self) -> None:
        """Close the port (the session can :meth:`setup` again)."""
        self.link.close()
        self.safety.link_lost('port closed')
        self._clear_motion()

    # ------------------------------------------------------------------ state

    def snapshot(self) -> Snapshot:
        """Return the state a status message reports."""
        link = self.link
        st = link.last_status if link.connected else None
        names = {a.motor: a.name for a in self.calibration.actuators}
        count = len(st.motors) if st is not None else 0
        return Snapshot(
            link_state=link.state, driver_state=self.safety.state,
            fault_reason=self.safety.reason, port=link.port, hello=link.hello, status=st,
            motor_names=tuple(names.get(i, f'motor{i}') for i in range(count)),
            counters=self.counters(), last_error=link.last_error)

    def joints(self, st: p.Status) -> List[Tuple[str, float, float, float]]:
        """Return (name, rest length m, speed m/s, tension N) per actuator from a STATUS."""
        out = []
        for act in self.calibration.actuators:
            m = st.motors[act.motor]
            out.append((act.name, act.counts_to_length(m.position),
                        act.counts_speed_to_length(m.velocity),
                        act.tension(m.current_ma / 1000.0)))
        return out

    def is_lost(self) -> bool:
        """Whether the link is down."""
        return self.link.state != CONNECTED


__all__ = ['BoardSession', 'Event', 'LinkLost', 'Outcome', 'SessionSettings', 'Snapshot']
