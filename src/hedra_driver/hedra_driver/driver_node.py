"""
Lifecycle node ``driver_node``: the ROS face of a :class:`~hedra_driver.session.BoardSession`.

The node owns parameters, the lifecycle and messages; the session (plain Python) owns the
link, the calibration and the safety rules.  Transitions: configure loads the calibration and
sets the board up (:meth:`BoardSession.setup`, retried as a whole within ``connect_timeout``;
a failure fails the transition with the reason logged); activate allows motion but does not
enable the motors - the ``~/enable`` service does; deactivate disables the motors; cleanup
closes the port.  Each callback hands its message to the session with the time and logs and
publishes what the returned :class:`~hedra_driver.session.Outcome` says.  README.md lists
topics, services, parameters and the threads.
"""

import os
import signal
import sys
import threading
from typing import Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from hedra_common.executors import make_executor, spin
from hedra_common.qos import COMMAND_QOS, ESTOP_QOS
from hedra_driver import protocol as p
from hedra_driver import safety
from hedra_driver.link import CONNECTED, CONNECTING, DISCONNECTED
from hedra_driver.mapping import (Calibration, CalibrationError, default_calibration_path,
                                  load_calibration)
from hedra_driver.session import (BoardSession, ERROR, INFO, Outcome, SessionSettings,
                                  WARNING)
from hedra_msgs.msg import ActuatorCommand, BoardStatus, CableCommand
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

LINK_STATES = {CONNECTED: BoardStatus.LINK_CONNECTED, CONNECTING: BoardStatus.LINK_CONNECTING,
               DISCONNECTED: BoardStatus.LINK_DISCONNECTED}
KINDS = {ActuatorCommand.KIND_REST_LENGTH: 'rest_length', ActuatorCommand.KIND_COUNTS: 'counts'}
COUNTERS = ('frames_sent', 'frames_received', 'crc_errors', 'timeouts', 'reconnects')


def _float_param(default, lo, hi, description):
    return default, ParameterDescriptor(
        description=description,
        floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)])


def _int_param(default, lo, hi, description):
    return default, ParameterDescriptor(
        description=description,
        integer_range=[IntegerRange(from_value=lo, to_value=hi, step=1)])


PARAMETERS = {
    'port': ('/dev/ttyACM0', ParameterDescriptor(description='serial device of the board')),
    'baud': _int_param(115200, 9600, 2000000, 'serial baud rate, bit/s'),
    'calibration_file': ('', ParameterDescriptor(
        description='calibration YAML (empty: share/hedra_driver/config/calibration.yaml); '
                    'a relative path is looked up in the working directory, beside each '
                    '--params-file, then in share/hedra_driver/config')),
    'watchdog_ms': _int_param(250, 20, 5000, 'board watchdog: motors stop after this host '
                                             'silence, ms'),
    'cycle_rate': _float_param(100.0, 1.0, 1000.0, 'board request/reply cycles per second, '
                                                   'Hz (SET_TARGETS while moving, else '
                                                   'GET_STATUS)'),
    'status_rate': _float_param(50.0, 0.1, 1000.0, 'joint_states and board_status publish '
                                                   'rate, Hz'),
    'diagnostics_rate': _float_param(1.0, 0.1, 50.0, '/diagnostics publish rate, Hz'),
    'command_timeout': _float_param(0.5, 0.01, 10.0, 'a command whose header stamp is older '
                                                     'than this (or unset) is stale and '
                                                     'rejected, s'),
    'reply_timeout': _float_param(0.04, 0.002, 1.0, 'wait for one reply, s (per attempt)'),
    'retries': _int_param(2, 0, 10, 'the link is lost after reply_timeout * (retries + 1) '
                                    'without a byte; a request is asked again within that '
                                    'whenever its reply is overdue'),
    'garbled_timeout': _float_param(1.0, 0.01, 60.0, 'the link is lost after this long with '
                                                     'bytes but no valid frame arriving, s'),
    'reconnect_backoff_initial': _float_param(0.1, 0.001, 10.0, 'first reconnect delay, s'),
    'reconnect_backoff_max': _float_param(2.0, 0.001, 60.0, 'longest reconnect delay, s '
                                                            '(doubling)'),
    'settle_delay': _float_param(0.0, 0.0, 10.0, 'wait after opening the port before the '
                                                 'handshake (boards that reset on DTR: 2 s), s'),
    'connect_timeout': _float_param(3.0, 0.1, 60.0, 'configure fails when no handshake and '
                                                    'board setup succeed within this, s'),
    'autostart': (False, ParameterDescriptor(
        description='configure and activate at start (no lifecycle manager), retrying with '
                    'backoff until the board appears; the motors still need ~/enable')),
    'autostart_timeout': _float_param(0.0, 0.0, 86400.0, 'autostart gives up after this '
                                                         'long without a board, s (0: never)'),
    'kp': _float_param(0.01, 0.0, 10.0, 'board position loop proportional gain, duty/count'),
    'ki': _float_param(0.0, 0.0, 100.0, 'integral gain, duty/(count s)'),
    'kd': _float_param(0.0, 0.0, 1.0, 'derivative gain, duty s/count'),
    'i_limit': _float_param(0.3, 0.0, 1.0, 'bound of |ki integral|, duty'),
}


def params_file_dirs(argv: List[str]) -> List[str]:
    """Return the directories of the ``--params-file`` arguments in ``argv``."""
    return [os.path.dirname(os.path.abspath(argv[i + 1])) for i, a in enumerate(argv[:-1])
            if a == '--params-file']


def resolve_path(name: str, search: List[str]) -> Optional[str]:
    """Return ``name`` if it exists, else the first ``dir/name`` of ``search`` that does."""
    if os.path.isabs(name) or os.path.exists(name):
        return name if os.path.exists(name) else None
    for directory in search:
        candidate = os.path.join(directory, name)
        if os.path.exists(candidate):
            return candidate
    return None


class DriverNode(LifecycleNode):
    """Lifecycle node owning one :class:`BoardSession` while configured."""

    def __init__(self, argv: Optional[List[str]] = None, **kwargs):
        """
        Declare parameters; nothing is opened before configure.

        :param argv: the command line, for the ``--params-file`` directories (default
            ``sys.argv``).
        """
        super().__init__('driver_node', **kwargs)
        for name, (default, descriptor) in PARAMETERS.items():
            self.declare_parameter(name, default, descriptor)
        self.session: Optional[BoardSession] = None
        self._search = params_file_dirs(list(sys.argv if argv is None else argv))
        self._idle_safety = safety.SafetyMachine()  # reported while there is no session
        self._retired: Dict[str, int] = {k: 0 for k in COUNTERS}  # of closed sessions
        self._entities = []
        self._timers = []
        self.status_pub = self.joint_pub = self.diag_pub = None

    # ------------------------------------------------------------------ helpers

    def param(self, name):
        """Value of a parameter."""
        return self.get_parameter(name).value

    @property
    def safety(self) -> safety.SafetyMachine:
        """Return the session's safety machine (a disconnected one before configure)."""
        return self.session.safety if self.session is not None else self._idle_safety

    @property
    def link(self):
        """Return the session's SerialLink, None while unconfigured."""
        return self.session.link if self.session is not None else None

    @property
    def calibration(self) -> Optional[Calibration]:
        """Return the session's calibration, None while unconfigured."""
        return self.session.calibration if self.session is not None else None

    def now(self) -> float:
        """Return the node clock's time, s."""
        return self.get_clock().now().nanoseconds * 1e-9

    def settings(self) -> SessionSettings:
        """Return the session settings the parameters give."""
        return SessionSettings(**{n: self.param(n) for n in SessionSettings.names()})

    def calibration_path(self) -> str:
        """Return the calibration file to load ('' when none is found)."""
        name = self.param('calibration_file')
        if not name:
            return default_calibration_path() or ''
        share = os.path.dirname(default_calibration_path() or '')
        found = resolve_path(name, self._search + ([share] if share else []))
        return found or ''

    def report(self, out: Outcome) -> Outcome:
        """Log an outcome's lines and publish the status when it asks to."""
        if not self.context.ok():
            return out  # shutting down (SIGINT, SIGTERM): /rosout is gone
        log = self.get_logger()
        try:
            for event in out.events:
                # One call line per severity: rclpy's logger refuses a second severity from
                # the same call site.
                if event.level == ERROR:
                    log.error(event.text)
                elif event.level == WARNING:
                    log.warning(event.text)
                elif event.level == INFO:
                    log.info(event.text)
                else:
                    log.debug(event.text)
        except Exception:  # noqa: B902 - the context shut down between the check and the log
            if self.context.ok():
                raise
            return out
        if out.publish:
            self.publish_status()
        return out

    # ------------------------------------------------------------------ lifecycle

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load the calibration, open the port, handshake and set the board up."""
        try:
            return self._configure()
        except Exception as exc:  # noqa: B902 - rclpy would turn it into ERROR silently
            self.get_logger().error(f'configure failed: {type(exc).__name__}: {exc}')
            self.release()
            return TransitionCallbackReturn.FAILURE

    def _configure(self) -> TransitionCallbackReturn:
        settings = self.settings()
        problems = settings.problems()
        name = self.param('calibration_file')
        path = self.calibration_path()
        if not path:
            places = ', '.join(['the working directory'] + self._search
                               + ['share/hedra_driver/config'])
            problems.append(f'calibration_file {name!r}: no such file (looked in {places})'
                            if name else 'no calibration_file given and no installed '
                                         'config/calibration.yaml')
        if problems:
            self.get_logger().error(f'configure failed: {"; ".join(problems)}')
            return TransitionCallbackReturn.FAILURE
        try:
            calibration = load_calibration(path)
        except CalibrationError as exc:
            self.get_logger().error(f'configure failed: invalid calibration {path}: {exc}')
            return TransitionCallbackReturn.FAILURE
        self.session = BoardSession(settings, calibration)
        out = self.report(self.session.setup(self.now()))
        if not out.ok:
            self.get_logger().error(f'configure failed: {out.message}')
            self.release()
            return TransitionCallbackReturn.FAILURE
        hello = self.session.link.hello
        self.get_logger().info(
            f'board on {settings.port}: protocol {hello.protocol}, firmware '
            f'{hello.firmware_version}, {hello.motor_count} motors, loop {hello.loop_hz} Hz; '
            f'actuators {", ".join(calibration.names)}')
        self._create_interfaces()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Allow motion (the motors stay off until ~/enable)."""
        self.session.activate()
        self.get_logger().info('active: call ~/enable to enable the motors')
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Disable the motors."""
        self.report(self.session.stop('deactivate', self.now()))
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Disable the motors and close the port."""
        self.release('cleanup')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Disable the motors and close the port."""
        self.release('shutdown')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop everything after an error in a transition."""
        self.release('error')
        return TransitionCallbackReturn.SUCCESS

    def release(self, why: str = 'release') -> None:
        """Disable the motors, close the port, destroy the configured interfaces."""
        for timer in self._timers:
            self.destroy_timer(timer)
        self._timers = []
        for kind, entity in self._entities:
            getattr(self, f'destroy_{kind}')(entity)
        self._entities = []
        self.status_pub = self.joint_pub = self.diag_pub = None
        session, self.session = self.session, None
        if session is not None:
            try:
                self.report(session.stop(why, self.now()))
            finally:
                session.close()
                counters = session.counters()
                for key in COUNTERS:
                    self._retired[key] += counters[key]

    def _create_interfaces(self) -> None:
        def keep(kind, entity):
            self._entities.append((kind, entity))
            return entity

        self.status_pub = keep('publisher', self.create_publisher(
            BoardStatus, '/hedra/board_status', 10))
        self.joint_pub = keep('publisher', self.create_publisher(
            JointState, '/hedra/joint_states', 10))
        self.diag_pub = keep('publisher', self.create_publisher(
            DiagnosticArray, '/diagnostics', 10))
        keep('subscription', self.create_subscription(
            CableCommand, '/hedra/cable_command', self.on_cable_command, COMMAND_QOS))
        keep('subscription', self.create_subscription(
            ActuatorCommand, '/hedra/actuator_command', self.on_actuator_command,
            COMMAND_QOS))
        keep('subscription', self.create_subscription(
            Bool, '/hedra/estop', self.on_estop, ESTOP_QOS))
        keep('service', self.create_service(SetBool, '~/enable', self._on_enable))
        keep('service', self.create_service(Trigger, '~/clear_fault', self._on_clear_fault))
        keep('service', self.create_service(Trigger, '~/home', self._on_home))
        # Publishing only reads snapshots, so on a multi-threaded executor it runs beside a
        # slow board exchange instead of waiting behind it.
        publishing = MutuallyExclusiveCallbackGroup()
        self._timers = [
            self.create_timer(1.0 / self.param('cycle_rate'), self.on_cycle),
            self.create_timer(1.0 / self.param('status_rate'), self.publish_status,
                              callback_group=publishing),
            self.create_timer(1.0 / self.param('diagnostics_rate'), self.publish_diagnostics,
                              callback_group=publishing),
        ]

    # ------------------------------------------------------------------ callbacks

    def on_cycle(self) -> None:
        """Timer: one session cycle (reconnect, or replies in and one request out)."""
        if self.session is not None:
            self.report(self.session.tick(self.now()))

    def _age(self, header) -> Optional[float]:
        stamp = header.stamp.sec + header.stamp.nanosec * 1e-9
        return None if stamp == 0.0 else self.now() - stamp

    def on_cable_command(self, msg: CableCommand) -> None:
        """Hand a CableCommand to the session."""
        if self.session is None:
            return
        refused = '' if msg.status == CableCommand.OK else f'status {msg.status} ({msg.message})'
        self.report(self.session.cable_command(msg.actuator_names, msg.actuator_rest_lengths,
                                               self._age(msg.header), self.now(), refused))

    def on_actuator_command(self, msg: ActuatorCommand) -> None:
        """Hand an ActuatorCommand to the session."""
        if self.session is None:
            return
        self.report(self.session.actuator_command(
            msg.names, msg.targets, KINDS.get(msg.kind, str(msg.kind)), msg.max_speeds,
            msg.max_currents, self._age(msg.header), self.now()))

    def on_estop(self, msg: Bool) -> None:
        """Latch or release the e-stop."""
        if self.session is not None:
            self.report(self.session.estop(bool(msg.data), self.now()))

    def _answer(self, response, out: Outcome):
        self.report(out)
        response.success, response.message = out.ok, out.message
        return response

    def _on_enable(self, request, response):
        return self._answer(response, self.session.enable(bool(request.data), self.now()))

    def _on_clear_fault(self, request, response):
        return self._answer(response, self.session.clear_fault(self.now()))

    def _on_home(self, request, response):
        return self._answer(response, self.session.home(self.now()))

    # ------------------------------------------------------------------ publishing

    def _publishing(self) -> bool:
        # A timer may still fire while the context shuts down (Ctrl-C): publishing then
        # raises, and the executor logs it as FATAL.
        return self.session is not None and self.status_pub is not None and \
            self.context.ok()

    def publish_status(self) -> None:
        """Publish /hedra/board_status and, with a link, /hedra/joint_states."""
        if not self._publishing():
            return
        msg = self.board_status()
        try:
            self.status_pub.publish(msg)
            st = self.session.snapshot().status
            if st is not None:
                self.joint_pub.publish(self.joint_state(st, msg.header.stamp))
        except Exception:  # noqa: B902 - only while shutting down, see _publishing
            if self.context.ok():
                raise

    def board_status(self) -> BoardStatus:
        """Build the BoardStatus message of the current state."""
        msg = BoardStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        if self.session is None:
            msg.link_state = BoardStatus.LINK_DISCONNECTED
            msg.driver_state = self.safety.state
            msg.port = self.param('port')
            for key in COUNTERS:
                setattr(msg, key, min(0xFFFFFFFF, self._retired[key]))
            return msg
        snap = self.session.snapshot()
        msg.link_state = LINK_STATES[snap.link_state]
        msg.driver_state = snap.driver_state
        msg.fault_reason = snap.fault_reason
        msg.port = snap.port
        if snap.hello is not None:
            msg.protocol_version = snap.hello.protocol
            msg.firmware_version = snap.hello.firmware_version
        st = snap.status
        if st is not None:
            msg.motor_names = list(snap.motor_names)
            msg.positions = [m.position for m in st.motors]
            msg.velocities = [float(m.velocity) for m in st.motors]
            msg.currents = [m.current_ma / 1000.0 for m in st.motors]
            msg.fault_flags = [m.faults for m in st.motors]
            msg.enabled = [m.enabled for m in st.motors]
            # BoardStatus.msg: the board stopped its motors on host silence (its flag alone
            # also trips while no motor runs, e.g. before the driver connected).
            msg.watchdog_tripped = any(m.faults & p.FAULT_WATCHDOG for m in st.motors)
            msg.board_uptime = st.uptime_ms
        for key in COUNTERS:
            setattr(msg, key, min(0xFFFFFFFF, self._retired[key] + snap.counters[key]))
        return msg

    def joint_state(self, st: p.Status, stamp) -> JointState:
        """Build the JointState of every calibrated actuator from a STATUS."""
        msg = JointState()
        msg.header.stamp = stamp
        for name, length, speed, tension in self.session.joints(st):
            msg.name.append(name)
            msg.position.append(length)
            msg.velocity.append(speed)
            msg.effort.append(tension)
        return msg

    def publish_diagnostics(self) -> None:
        """Publish /diagnostics: the driver state, link counters and per-motor faults."""
        if not self._publishing():
            return
        status = self.board_status()
        d = DiagnosticStatus()
        d.name = 'hedra_driver: board'
        d.hardware_id = status.port
        state = status.driver_state
        d.level = {safety.ENABLED: DiagnosticStatus.OK, safety.IDLE: DiagnosticStatus.OK,
                   safety.DISCONNECTED: DiagnosticStatus.ERROR,
                   safety.FAULT: DiagnosticStatus.ERROR,
                   safety.ESTOP: DiagnosticStatus.WARN}[state]
        d.message = state + (f': {status.fault_reason}' if status.fault_reason else '')
        last_error = self.session.snapshot().last_error
        if state == safety.DISCONNECTED and last_error:
            d.message += f': {last_error}'
        values = {
            'link_state': str(status.link_state), 'firmware': status.firmware_version,
            'protocol': str(status.protocol_version), 'frames_sent': str(status.frames_sent),
            'frames_received': str(status.frames_received),
            'crc_errors': str(status.crc_errors), 'timeouts': str(status.timeouts),
            'reconnects': str(status.reconnects), 'uptime_ms': str(status.board_uptime),
            'watchdog_tripped': str(status.watchdog_tripped),
        }
        for name, faults in zip(status.motor_names, status.fault_flags):
            values[f'{name}.faults'] = ','.join(p.fault_names(faults)) or 'none'
        d.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = status.header.stamp
        arr.status = [d]
        try:
            self.diag_pub.publish(arr)
        except Exception:  # noqa: B902 - only while shutting down, see _publishing
            if self.context.ok():
                raise


class Autostart:
    """Configure and activate at start, retrying with backoff until the board appears."""

    def __init__(self, node: DriverNode):
        """Try at once; on failure schedule the next try (see :meth:`attempt`)."""
        self.node = node
        self.delay = node.param('reconnect_backoff_initial')
        self.started = node.get_clock().now().nanoseconds * 1e-9
        self.timer = None
        self.gave_up = False
        self.attempt()

    def attempt(self) -> None:
        """Configure; on failure try again after the backoff (doubling), within the bound."""
        node = self.node
        if self.timer is not None:
            node.destroy_timer(self.timer)
            self.timer = None
        if node.trigger_configure() == TransitionCallbackReturn.SUCCESS:
            node.trigger_activate()
            return
        limit = node.param('autostart_timeout')
        waited = node.get_clock().now().nanoseconds * 1e-9 - self.started
        if limit > 0 and waited + self.delay > limit:
            node.get_logger().error(f'autostart: no board after {waited:.1f} s '
                                    f'(autostart_timeout {limit:g} s); giving up')
            self.gave_up = True
            node.context.try_shutdown()  # main ends with status 1
            return
        node.get_logger().warning(f'autostart: configure again in {self.delay:g} s')
        self.timer = node.create_timer(self.delay, self.attempt)
        self.delay = min(node.param('reconnect_backoff_max'), self.delay * 2.0)


def main(args=None):
    """Run the driver node (configure/activate through its lifecycle services or autostart)."""
    # SIGINT and SIGTERM only ask the spin to end: rclpy's own handling raises
    # KeyboardInterrupt inside whatever callback runs, which the EventsExecutor reports as
    # '[FATAL] Exception in timers callback', or shuts the context down under it.
    stop = threading.Event()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        executor = make_executor()
        node = DriverNode()
    except (ValueError, ParameterException) as exc:
        rclpy.try_shutdown()
        print(f'driver_node: {exc}', file=sys.stderr)
        raise SystemExit(2)
    autostart = None
    try:
        if node.param('autostart'):
            node.get_logger().info('autostart: configuring and activating')
            autostart = Autostart(node)
        else:
            node.get_logger().info(
                'unconfigured: waiting for configure and activate on /driver_node/change_state '
                '(or run with -p autostart:=true)')
        executor.add_node(node)
        spin(executor, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        try:
            node.release('exit')
        except Exception:  # noqa: B902 - best effort on the way out
            pass
        node.destroy_node()
        rclpy.try_shutdown()
    if autostart is not None and autostart.gave_up:
        raise SystemExit(1)
