"""
``hedra``: operate a running HEDRA graph from any terminal, over DDS, without a system ROS.

The verbs (``hedra --help``): run, estop, enable, disable, clear-fault, home, status, echo,
move, record, view.  Each joins the graph on the environment's ROS_DOMAIN_ID as a short-lived
node, waits for its peer (the driver's services and subscriptions, the MoveTo server, a topic)
at most ``--timeout`` s, and exits 0 when the peer confirmed, 1 with one line naming what did
not answer or what was refused, 2 for a bad command line.  The text it prints is built in
:mod:`hedra_bringup.console` (plain Python).
"""

import importlib
import math
import os
import signal
import sys
import time

from hedra_bringup import console
from hedra_bringup.console import EXIT_FAILURE, EXIT_OK, EXIT_USAGE

LIVE_PERIOD = 0.2   # s between redraws of hedra status on a terminal
PIPED_PERIOD = 1.0  # s between tables of hedra status into a pipe or file
ESTOP_REPEAT = 0.5  # s between publications of the e-stop until the driver shows it


class Failed(Exception):
    """A verb failed: the message is the one line printed after ``hedra VERB:``."""


def hint():
    """Return the hint appended when nothing answered."""
    domain = os.environ.get('ROS_DOMAIN_ID', '0 (unset)')
    return (f'is the graph running on this ROS_DOMAIN_ID ({domain}), and was '
            'scripts/env.sh sourced?')


class Session:
    """One rclpy context, node and executor for one verb; closed by :meth:`close`."""

    def __init__(self):
        """Join the graph (rclpy.init in a context of its own)."""
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        # Ctrl-C is noted here and raised as KeyboardInterrupt between spins: raised inside
        # rclpy's message conversion it came out as a RuntimeError traceback (exit 1).
        self._interrupted = False
        self._sigint = signal.signal(signal.SIGINT, self._on_sigint)
        self.node = rclpy.create_node(f'hedra_cli_{os.getpid()}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_sigint(self, signum, frame):
        if self._interrupted:  # a second Ctrl-C before the next spin: at once
            raise KeyboardInterrupt
        self._interrupted = True

    def spin_once(self, timeout):
        """Spin once (at most ``timeout`` s); KeyboardInterrupt once after a Ctrl-C."""
        self.executor.spin_once(timeout_sec=timeout)
        if self._interrupted:
            self._interrupted = False
            raise KeyboardInterrupt

    def spin_until(self, predicate, timeout):
        """Spin until ``predicate()`` is true or ``timeout`` s pass; return ``predicate()``."""
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            self.spin_once(0.05)
        return predicate()

    def call(self, service_type, name, request, timeout):
        """Call a service; return its response (:class:`Failed` when nobody answers)."""
        client = self.node.create_client(service_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise Failed(f'no service {name} within {timeout:g} s: {hint()}')
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout):
            raise Failed(f'{name} did not answer within {timeout:g} s')
        return future.result()

    def close(self):
        """Leave the graph."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)
        signal.signal(signal.SIGINT, self._sigint)


def driver_service(args):
    """enable, disable, clear-fault, home: one driver service call."""
    from std_srvs.srv import SetBool, Trigger
    name = f'/{args.node}/' + {'enable': 'enable', 'disable': 'enable',
                               'clear-fault': 'clear_fault', 'home': 'home'}[args.verb]
    if args.verb in ('enable', 'disable'):
        kind, request = SetBool, SetBool.Request(data=args.verb == 'enable')
    else:
        kind, request = Trigger, Trigger.Request()
    session = Session()
    try:
        response = session.call(kind, name, request, args.timeout)
    finally:
        session.close()
    if not response.success:
        raise Failed(f'refused: {response.message}')
    print(f'hedra {args.verb}: {response.message or "done"}')


def estop(args):
    """Publish the e-stop (or its release) and wait for the driver to confirm it."""
    from hedra_common.qos import ESTOP_QOS
    from hedra_msgs.msg import BoardStatus
    from std_msgs.msg import Bool
    session = Session()
    try:
        statuses = []
        session.node.create_subscription(BoardStatus, '/hedra/board_status', statuses.append,
                                         10)
        pub = session.node.create_publisher(Bool, '/hedra/estop', ESTOP_QOS)
        if not session.spin_until(lambda: pub.get_subscription_count() > 0, args.timeout):
            raise Failed(f'no driver subscribed to /hedra/estop within {args.timeout:g} s: '
                         f'{hint()}')
        if args.release:
            def confirmed():
                return any('e-stop pressed' not in s.fault_reason for s in statuses)
        else:
            def confirmed():
                return any(s.driver_state == 'ESTOP' and 'e-stop pressed' in s.fault_reason
                           for s in statuses)
        # The button is a level, not an event: published again until a status shows it.
        # One message can be lost for good: the subscription counted above may be another
        # node's (motion_node, gripper_node listen too) while the driver's reader has not
        # matched this writer yet, and a volatile sample never reaches a late reader.
        statuses.clear()
        deadline = time.monotonic() + args.timeout
        while not confirmed() and time.monotonic() < deadline:
            pub.publish(Bool(data=not args.release))
            session.spin_until(confirmed, min(ESTOP_REPEAT, deadline - time.monotonic()))
        if not confirmed():
            raise Failed('published, but no board status confirmed it within '
                         f'{args.timeout:g} s')
        state = statuses[-1].driver_state
    finally:
        session.close()
    if args.release:
        print(f'hedra estop: released (driver {state}; clear-fault, then enable)')
    else:
        print(f'hedra estop: driver {state}, motors disabled (release with --release)')


def status(args):
    """Print the board status once (``--once``) or redraw it on every new one."""
    from hedra_msgs.msg import BoardStatus
    session = Session()
    latest = []
    try:
        session.node.create_subscription(BoardStatus, '/hedra/board_status', latest.append,
                                         10)
        if not session.spin_until(lambda: bool(latest), args.timeout):
            raise Failed(f'no /hedra/board_status within {args.timeout:g} s: {hint()}')
        if args.once:
            print(console.status_table(latest[-1]))
            return
        live = sys.stdout.isatty()
        # The driver publishes at 50 Hz: a terminal redraws at most 5 times a second, a pipe
        # gets one table a second (the newest status each time; none while nothing is new).
        period = LIVE_PERIOD if live else PIPED_PERIOD
        shown, drawn = None, -math.inf
        while True:
            msg = latest[-1]
            del latest[:-1]
            if msg is not shown and time.monotonic() - drawn >= period:
                if live:
                    sys.stdout.write('\x1b[H\x1b[2J')  # home, clear: redraw in place
                stamp = time.strftime('%H:%M:%S')
                print(f'{stamp}  /hedra/board_status (Ctrl-C ends)\n'
                      f'{console.status_table(msg)}\n', flush=True)
                shown, drawn = msg, time.monotonic()
            session.spin_once(0.25 if live else 1.0)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()


def resolve_type(session, topic, timeout):
    """Wait for ``topic`` to appear; return its message class."""
    types = []

    def seen():
        types[:] = [t for name, ts in session.node.get_topic_names_and_types()
                    if name == topic for t in ts]
        return bool(types)

    if not session.spin_until(seen, timeout):
        raise Failed(f'no topic {topic} within {timeout:g} s: {hint()}')
    module, name = console.type_module(types[0])
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        raise Failed(f'{topic} has type {types[0]}, which is not installed here') from None


def echo(args):
    """Print every message of a topic (its type found on the graph)."""
    from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
    topic = args.topic if args.topic.startswith('/') else '/' + args.topic
    count = 1 if args.once else args.count
    session = Session()
    try:
        kind = resolve_type(session, topic, args.timeout)
        # Match what the publishers offer: reliable when every one of them is.
        infos = session.node.get_publishers_info_by_topic(topic)
        reliable = infos and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                                 for i in infos)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE) if reliable \
            else qos_profile_sensor_data
        seen = []

        def show(msg):
            seen.append(1)
            print(console.echo_text(msg), flush=True)

        session.node.create_subscription(kind, topic, show, qos)
        while not count or len(seen) < count:
            session.spin_once(0.25)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()


def move(args):
    """Send a MoveTo goal, show its progress, print its result (exit 1 unless REACHED)."""
    try:
        from hedra_msgs.action import MoveTo
    except ImportError:
        raise Failed('this build of hedra_msgs has no MoveTo action (rebuild the '
                     'workspace)') from None
    from rclpy.action import ActionClient
    try:
        quat = console.goal_orientation(args.quat, args.rpy)
    except ValueError as exc:
        raise Failed(str(exc)) from None
    session = Session()
    bar = None
    try:
        client = ActionClient(session.node, MoveTo, args.action)
        if not client.wait_for_server(timeout_sec=args.timeout):
            raise Failed(f'no MoveTo server {args.action} within {args.timeout:g} s: '
                         f'{hint()}')
        goal = MoveTo.Goal()
        goal.target.header.frame_id = 'hedra_base'
        goal.target.header.stamp = session.node.get_clock().now().to_msg()
        p, o = goal.target.pose.position, goal.target.pose.orientation
        p.x, p.y, p.z = args.x, args.y, args.z
        o.x, o.y, o.z, o.w = quat
        goal.mode = console.MOVE_MODES[args.mode]
        goal.position_tolerance = args.position_tolerance
        goal.angle_tolerance = math.radians(args.angle_tolerance)
        goal.speed_scale = args.speed
        goal.timeout = args.move_timeout
        from tqdm import tqdm
        bar = tqdm(total=100, unit='%', desc='hedra move', leave=True, file=sys.stderr,
                   bar_format='{desc}: {percentage:3.0f}%|{bar}| {elapsed} {postfix}')

        def on_feedback(msg):
            fb = msg.feedback
            bar.n = round(100 * min(max(fb.path_fraction, 0.0), 1.0))
            bar.set_postfix_str(console.move_feedback_text(fb), refresh=False)
            bar.refresh()

        sent = client.send_goal_async(goal, feedback_callback=on_feedback)
        if not session.spin_until(sent.done, args.timeout):
            raise Failed(f'{args.action} did not answer the goal within {args.timeout:g} s')
        handle = sent.result()
        if not handle.accepted:
            raise Failed('goal rejected by the MoveTo server')
        result_future = handle.get_result_async()
        try:
            while not result_future.done():
                session.spin_once(0.1)
        except KeyboardInterrupt:
            cancel = handle.cancel_goal_async()
            session.spin_until(cancel.done, 5.0)
            session.spin_until(result_future.done, 5.0)
            if not result_future.done():
                raise Failed('interrupted; cancel sent, no result within 5 s') from None
        result = result_future.result().result
        if result.code == 0:
            bar.n = 100
            bar.refresh()
        else:
            bar.leave = False  # the result line says it all
        bar.close()
        bar = None
        line = console.move_result_line(result)
        if result.code != 0:
            raise Failed(line)
        print(f'hedra move: {line}')
    finally:
        if bar is not None:
            bar.close()
        session.close()


def run(args):
    """Replace this process with a package's executable (what ``ros2 run`` does)."""
    from ament_index_python.packages import get_package_prefix
    try:
        path = console.find_executable(args.package, args.executable, get_package_prefix)
    except console.LookupFailed as exc:
        raise Failed(str(exc)) from None
    sys.stdout.flush()
    os.execv(path, [path] + list(args.args))


def record(args):
    """Record topics to MCAP until Ctrl-C or ``--duration``."""
    from hedra_bringup import recording
    return recording.record_main(args)


def view(args):
    """Serve the live view until Ctrl-C."""
    from hedra_bringup import live_view
    return live_view.view_main(args)


VERBS = {'run': run, 'estop': estop, 'enable': driver_service, 'disable': driver_service,
         'clear-fault': driver_service, 'home': driver_service, 'status': status,
         'echo': echo, 'move': move, 'record': record, 'view': view}


def main(argv=None):
    """Run one verb; return its exit code."""
    parser = console.build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return EXIT_USAGE if exc.code else EXIT_OK
    try:
        code = VERBS[args.verb](args)
    except Failed as exc:
        print(f'hedra {args.verb}: {exc}', file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        return EXIT_OK
    except BrokenPipeError:
        # the reader went away (`hedra echo ... | head`): stop quietly, as Unix tools do;
        # stdout points at /dev/null so that the interpreter's final flush cannot fail
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    return EXIT_OK if code is None else code


if __name__ == '__main__':
    sys.exit(main())
