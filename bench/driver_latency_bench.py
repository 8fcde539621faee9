#!/usr/bin/env python3
"""
Latency from a PoseStamped on /hedra/goal_pose to the SET_TARGETS bytes written, planner in loop.

A topic goal is a MoveTo goal of motion_node (its own action client): it is planned (the
motion planner in motion_node's child process) and streamed; this measures the time from
the publish to the first SET_TARGETS the driver writes for the plan's first command.

A split deployment, every part in its own process: the mock board (``hedra-mock-board`` on a
pty at ``--baud``), hedra_driver's ``DriverNode`` (on its own executor, as its ``main``
runs it), hedra_ik's ``MotionNode`` and ``EstimateNode`` on the prototype (on hedra_common's
HandOverExecutor, as motion_node's ``main`` runs it; its planner process a child), and this
bench's publisher.  Times are
``time.monotonic()`` (CLOCK_MONOTONIC, one clock for all processes on Linux): just before
``publish`` in the bench, in the motion process when its goal_pose callback starts and when
it publishes the goal's first planned CableCommand, and in the driver process at
``SerialLink.on_write`` right after the frame is written to the port.

The driver process spins ``--executor``: ``events`` (rclpy.experimental.EventsExecutor, what
the node's ``main`` runs; the default) or ``single`` (rclpy's SingleThreadedExecutor), both
in ``spin_once`` steps; ``single,events`` measures every driver on both, alternating in every
round.

``--deployment graph`` (or ``split,graph``, alternating in every round) measures the
project's main deployment, one process: :class:`hedra_bringup.graph.HedraGraph` as
``hedra-bringup --hardware mock --profile prototype`` builds it (ik_node, driver_node,
gripper_node, estimate_node and motion_node, the prototype calibration with the gripper on
motor 3, hedra-mock-board with 4 motors as its child), the same hooks installed before its
executors spin; ``--graph-executor`` picks HedraGraph's executor(s): ``events``
(hedra-bringup's default), ``single``, ``handover``, ``multi`` or a comma-separated list.  The
split deployment keeps this bench's own 3-actuator calibration and mock board.

Goals alternate every ``--period`` s between the upright reference pose and a pose of rest
lengths (-4, +2, +2) mm off it (forward statics); 2 s lets each plan end and settle.  Each
goal is followed by its ``header.stamp`` (motion_node's callback, the CableCommand's ``goal``
and the driver callback that handles it).  Two latencies per goal: *matched*, from its
publish to the first SET_TARGETS written once the driver's callback has this goal's first
planned CableCommand (not the hold a preempting goal sends first), and *first differing*:
to the first SET_TARGETS after the publish whose targets differ from the last ones before it.
Reported in the same run:

- ``motion hop``: publish -> the goal's first planned CableCommand received by a subscriber
  in the bench process (motion_node's action round trip, the plan, two DDS hops: the floor
  any driver sees);
- ``driver``: publish -> SET_TARGETS written, with this checkout's driver;
- ``baseline`` (``--baseline-rev REV``, default the commit before split-phase I/O): the same
  measurement with the driver code of ``REV`` (``git archive`` into a temporary directory),
  so the ratio compares both drivers on the same machine at the same time; the two drivers
  alternate ``--rounds`` times (fresh processes each time) so that drifting load hits both.
- a breakdown per hop: to motion_node's goal_pose callback, from it to the first planned
  CableCommand published (goal round trip and plan), and the driver process's command
  callback start.

Run: ``source scripts/env.sh && python bench/driver_latency_bench.py --goals 40
[--executor single,events] [--deployment split,graph --graph-executor multi,events]
[--no-motion-hop]`` (under ``flock /tmp/bench.lock``)
"""

import argparse
import bisect
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time

from hedra_common.board_process import BoardProcess
from hedra_common.executors import make_executor
from hedra_common.qos import COMMAND_QOS

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BASELINE_REV = '28c8db8~1'  # the last driver with blocking request/reply on the cycle path


# ---------------------------------------------------------------------- goals

def goal_poses():
    """Return the reference rest length and two prototype poses (position, quaternion)."""
    import numpy as np
    from hedra_ik.ik_interface import solver_for
    uik = solver_for('prototype')
    bent = uik.fs.solve_vectors(uik.passive_l0, uik.reference_l0 + np.array([-0.004, 0.002,
                                                                             0.002]),
                                uik.reference_eq)
    return float(uik.reference_l0[0]), [
        (tuple(float(v) for v in eq.ee_position), tuple(float(v) for v in eq.ee_quat))
        for eq in (uik.reference_eq, bent)]


def stamp_ns(stamp):
    """Return a builtin_interfaces/Time as integer nanoseconds (the goal's identity)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def choice_list(allowed, unique=False):
    """Return an argparse type: a comma-separated list of ``allowed`` names (once each)."""
    def parse(text):
        kinds = [k.strip() for k in text.split(',') if k.strip()]
        if not kinds or any(k not in allowed for k in kinds) or \
                (unique and len(set(kinds)) != len(kinds)):
            raise argparse.ArgumentTypeError(
                f'{text!r}: one of {", ".join(allowed)} or a comma-separated list of them'
                + (' (each once)' if unique else ''))
        return kinds
    return parse


executor_list = choice_list(('single', 'events'))  # --executor
deployment_list = choice_list(('split', 'graph'), unique=True)  # --deployment
graph_executor_list = choice_list(('multi', 'handover', 'events', 'single'))


def wait_for_stdin_eof():
    """Return an Event set when stdin closes (the parent says stop)."""
    done = threading.Event()

    def reader():
        sys.stdin.read()
        done.set()
    threading.Thread(target=reader, daemon=True).start()
    return done


# ---------------------------------------------------------------------- roles

def is_planned(msg):
    """Tell a planned CableCommand of motion_node from its hold commands."""
    return msg.message.startswith('MoveTo ')


def instrument_motion(node):
    """Time MotionNode's goal_pose callback and each goal's first planned command."""
    calls, first = [], {}
    for sub in node.subscriptions:
        if sub.topic_name == '/hedra/goal_pose':
            on_goal = sub.callback

            def timed(msg, on_goal=on_goal):
                calls.append((time.monotonic(), stamp_ns(msg.header.stamp)))
                on_goal(msg)
            sub.callback = timed
    for pub in node.publishers:
        if pub.topic_name == '/hedra/cable_command':
            publish = pub.publish

            def timed_publish(msg, publish=publish):
                stamp = stamp_ns(msg.goal.header.stamp)
                if is_planned(msg) and stamp not in first:
                    first[stamp] = time.monotonic()
                publish(msg)
            pub.publish = timed_publish
    return calls, first


def motion_record(hooks):
    calls, first = hooks
    return [(t, stamp, first.get(stamp)) for t, stamp in calls]


def role_motion(args):
    """Motion process: MotionNode and EstimateNode on the prototype, until stdin closes."""
    import rclpy
    from hedra_common.executors import HandOverExecutor
    from hedra_ik.estimate_node import EstimateNode
    from hedra_ik.motion_node import MotionNode
    from rclpy.parameter import Parameter
    rclpy.init()
    node = MotionNode(parameter_overrides=[Parameter('profile', value='prototype'),
                                           Parameter('calibration_file',
                                                     value=args.calibration)])
    estimate = EstimateNode(parameter_overrides=[Parameter('profile', value='prototype')])
    hooks = instrument_motion(node)
    ex = HandOverExecutor(num_threads=4)
    ex.add_node(node)
    ex.add_node(estimate)
    done = wait_for_stdin_eof()
    print(f'READY motion {node.model.name} {type(ex).__name__}', flush=True)
    thread = threading.Thread(target=ex.spin, daemon=True)
    thread.start()
    done.wait()
    ex.shutdown()
    node.destroy_node()
    estimate.destroy_node()
    rclpy.try_shutdown()
    with open(args.out, 'w') as f:
        json.dump(motion_record(hooks), f)


def instrument_driver(drv):
    """
    Instrument the active DriverNode: SET_TARGETS writes, command callback starts, deferrals.

    Prints ``COMMAND`` on stdout once the first command has been handled (the bench starts
    measuring after it).  Returns ``(writes, entered, deferred)``, the lists the hooks fill.
    """
    from hedra_driver import protocol as p
    writes, entered, deferred = [], [], []

    def hook(wire, t):
        if wire[3] == p.SET_TARGETS:
            writes.append((t, wire[5:-2].hex()))
    drv.link.on_write = hook
    session = drv.session
    cable_command = session.cable_command

    def counted(*args, **kwargs):
        out = cable_command(*args, **kwargs)
        deferred.append(out.ok and out.frames_written == 0)
        if len(deferred) == 1:
            print('COMMAND', flush=True)
        return out
    session.cable_command = counted  # the node calls the session's public method
    for sub in drv.subscriptions:
        if sub.topic_name == '/hedra/cable_command':
            on_command = sub.callback

            def timed(msg, on_command=on_command):
                if msg.message.startswith('MoveTo '):  # a planned command, not a hold
                    entered.append((time.monotonic(), stamp_ns(msg.goal.header.stamp)))
                on_command(msg)
            sub.callback = timed
    return writes, entered, deferred


def driver_counters(drv, deferred):
    """Return the link's counters, the safety state and the command deferral counts."""
    counters = {k: getattr(drv.link, k) for k in (
        'frames_sent', 'frames_received', 'timeouts', 'reconnects', 'crc_errors')}
    counters['state'] = drv.safety.state
    counters['commands_deferred_to_the_cycle'] = sum(deferred)
    counters['commands'] = len(deferred)
    return counters


def switch_interval():
    """Apply ``BENCH_SWITCH_INTERVAL`` (s) as the interpreter's thread switch interval."""
    if os.environ.get('BENCH_SWITCH_INTERVAL'):
        sys.setswitchinterval(float(os.environ['BENCH_SWITCH_INTERVAL']))


def role_driver(args):
    """Driver process: DriverNode configured and active; SET_TARGETS writes to ``--out``."""
    import rclpy
    from hedra_driver.driver_node import DriverNode
    from rclpy.parameter import Parameter
    switch_interval()
    rclpy.init()
    drv = DriverNode(parameter_overrides=[
        Parameter('port', value=args.port), Parameter('baud', value=args.baud),
        Parameter('calibration_file', value=args.calibration)])
    try:
        from rclpy.lifecycle import TransitionCallbackReturn
        if drv.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            print('ERR configure failed', flush=True)
            raise SystemExit(1)
        drv.trigger_activate()
        writes, entered, deferred = instrument_driver(drv)
        ex = make_executor(args.executor)
        ex.add_node(drv)
        done = wait_for_stdin_eof()
        import hedra_driver
        print(f'READY driver {os.path.dirname(hedra_driver.__file__)} {type(ex).__name__}',
              flush=True)
        while not done.is_set():
            ex.spin_once(timeout_sec=0.05)
        counters = driver_counters(drv, deferred)
    finally:
        try:
            drv.release('bench end')
        except Exception:  # noqa: B902 - best effort on the way out
            pass
        drv.destroy_node()
        rclpy.try_shutdown()
    with open(args.out, 'w') as f:
        json.dump({'writes': writes, 'counters': counters, 'entered': entered}, f)


def role_graph(args):
    """
    One-process deployment: HedraGraph as ``hedra-bringup --hardware mock`` builds it.

    The bringup config ``prototype`` with its calibration and the mock board as a child
    process, on the ``--graph-executor``; the motion and driver hooks are installed before
    the executors spin.  Writes the driver's record to ``--out`` and motion_node's to
    ``--motion-out``.
    """
    from hedra_bringup.graph import HedraGraph
    switch_interval()
    hooks = {}

    class BenchGraph(HedraGraph):
        def _start_executors(self):
            hooks['motion'] = instrument_motion(self.nodes['motion_node'])
            hooks['driver'] = instrument_driver(self.nodes['driver_node'])
            super()._start_executors()

    graph = BenchGraph('prototype', 'mock', baud=args.baud, executor=args.graph_executor,
                       log_dir=os.path.dirname(args.out))
    try:
        graph.start()
        done = wait_for_stdin_eof()
        drv = graph.nodes['driver_node']
        spun = graph.io_executor or graph.executor
        print(f'READY graph {args.graph_executor} ({type(spun).__name__} for ik_node and '
              f'driver_node) board {graph.port} calibration '
              f'{os.path.basename(graph.calibration_file)}', flush=True)
        while not done.wait(0.2):
            ok, reason = graph.healthy()
            if not ok:
                print(f'ERR graph: {reason}', file=sys.stderr, flush=True)
                break
        writes, entered, deferred = hooks['driver']
        counters = driver_counters(drv, deferred)
    finally:
        graph.stop()
    with open(args.out, 'w') as f:
        json.dump({'writes': writes, 'counters': counters, 'entered': entered}, f)
    with open(args.motion_out, 'w') as f:
        json.dump(motion_record(hooks['motion']), f)


# ---------------------------------------------------------------------- the bench

def calibration(path, rest):
    import yaml
    acts = {name: {'motor': i, 'pulley_radius': 0.006, 'rest_length_at_zero': rest,
                   'min_rest_length': rest - 0.05, 'max_rest_length': rest + 0.05,
                   'max_cable_speed': 0.03}
            for i, name in enumerate(['a0', 'a1', 'a2'])}
    with open(path, 'w') as f:
        yaml.safe_dump({'schema': 'hedra.calibration/1', 'actuators': acts}, f)


def start(cmd, env=None, what='process', stderr=None):
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env=env, stderr=stderr)
    line = proc.stdout.readline()
    if not line.startswith(('PTY ', 'READY')):
        proc.kill()
        raise SystemExit(f'{what} printed {line!r}')
    return proc, line.strip()


def stop(proc):
    try:
        proc.stdin.close()
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def percentiles(values_ms):
    got = sorted(values_ms)
    if not got:
        return None
    return {'n': len(got), 'p50': statistics.median(got),
            'p90': got[int(0.9 * (len(got) - 1))], 'p99': got[int(0.99 * (len(got) - 1))],
            'max': got[-1]}


def run_pass(args, tmp, label, driver_pythonpath, poses):
    """One measurement with the driver code on ``driver_pythonpath`` (None: this checkout)."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from hedra_msgs.msg import CableCommand
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import SetBool

    link, cal = os.path.join(tmp, f'board-{label}'), os.path.join(tmp, 'cal.yaml')
    out = os.path.join(tmp, f'writes-{label}.json')
    motion_out = os.path.join(tmp, f'motion-{label}.json')
    me = os.path.abspath(__file__)
    log_path = os.path.join(tmp, f'driver-{label}.log')
    log = open(log_path, 'w')
    if args.deployment == 'graph':  # one process: HedraGraph, its mock board a child
        graph, ready = start([sys.executable, me, '--role', 'graph',
                              '--baud', str(args.baud), '--out', out, '--motion-out', motion_out,
                              '--graph-executor', args.graph_executor],
                             what='graph', stderr=log)
        print(f'# {label}: {ready}', flush=True)
        procs, driver = [graph], graph
    else:
        board = BoardProcess([sys.executable, '-m', 'hedra_driver.mock_board', '--link', link,
                              '--baud', str(args.baud)])
        env = dict(os.environ)
        if driver_pythonpath:
            env['PYTHONPATH'] = driver_pythonpath + os.pathsep + env.get('PYTHONPATH', '')
        driver, ready = start([sys.executable, me, '--role', 'driver', '--port', link,
                               '--baud', str(args.baud), '--calibration', cal, '--out', out,
                               '--executor', args.executor], env=env, what='driver',
                              stderr=log)
        print(f'# {label}: {ready}', flush=True)
        motion, ready_motion = start([sys.executable, me, '--role', 'motion', '--calibration',
                                      cal, '--out', motion_out], what='motion')
        print(f'# {label}: {ready_motion}', flush=True)
        procs = [motion, driver]
    node = rclpy.create_node(f'driver_latency_bench_{label}')
    qos = COMMAND_QOS
    goal_pub = node.create_publisher(PoseStamped, '/hedra/goal_pose', qos)
    commands = []
    if not args.no_motion_hop:
        node.create_subscription(CableCommand, '/hedra/cable_command',
                                 lambda m: commands.append((time.monotonic(), m.status,
                                                            stamp_ns(m.goal.header.stamp)))
                                 if m.message.startswith('MoveTo ') else None,
                                 qos)
    enable = node.create_client(SetBool, '/driver_node/enable')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    pubs, failures = [], []

    def publish(res):
        msg = PoseStamped()
        msg.header.frame_id = 'hedra_base'
        msg.header.stamp = node.get_clock().now().to_msg()
        position, quat = res
        (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) = position
        (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
         msg.pose.orientation.w) = quat
        t_pub = time.monotonic()
        goal_pub.publish(msg)
        return t_pub, stamp_ns(msg.header.stamp)

    def spin_until(end):
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=max(0.0, min(0.01, end - time.monotonic())))
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not (
                goal_pub.get_subscription_count() >= 1 and
                node.count_publishers('/hedra/cable_command') >= 1 and
                node.count_subscribers('/hedra/cable_command') >= 2 - args.no_motion_hop and
                enable.service_is_ready()):
            ex.spin_once(timeout_sec=0.05)
        # A driver that cannot be enabled or never follows a command (the graph on rclpy's
        # MultiThreadedExecutor lost its link on the idle VM) is recorded as a failure of
        # this pass; its goals are still sent (every goal counts as missing).
        assert enable.wait_for_service(timeout_sec=5.0), 'no /driver_node/enable'
        fut = enable.call_async(SetBool.Request(data=True))
        ex.spin_until_future_complete(fut, timeout_sec=10.0)
        if fut.result() is None or not fut.result().success:
            failures.append(f'enable: {fut.result() and fut.result().message}')
        # Warm up until the driver has followed a command (every DDS match is complete).
        first_command = threading.Event()
        threading.Thread(target=lambda: driver.stdout.readline() == 'COMMAND\n' and
                         first_command.set(), daemon=True).start()
        for k in range(80 if not failures else 8):
            if first_command.is_set():
                break
            publish(poses[k % 2])
            spin_until(time.monotonic() + max(args.period, 0.05))
        if not first_command.is_set():
            failures.append('the driver never followed a command in the warm-up')
        for k in range(args.goals + 2):
            t_pub, stamp = publish(poses[k % 2])
            pubs.append((t_pub, stamp))
            spin_until(t_pub + args.period)
        spin_until(time.monotonic() + 0.1)  # the last goal's command reaches the bench
    finally:
        node.destroy_node()
        for proc in procs:
            stop(proc)
        if args.deployment != 'graph':
            board.stop()
        log.close()
    with open(log_path) as f:
        warnings = [line.strip() for line in f if '[WARN]' in line or '[ERROR]' in line]
    with open(out) as f:
        data = json.load(f)
    with open(motion_out) as f:
        motion_calls = json.load(f)
    return dict(analyse(args, pubs, data, motion_calls, commands), label=label,
                counters=[data['counters']], warnings=warnings, failures=failures,
                not_ok=sum(st != CableCommand.OK for _, st, _ in commands))


def analyse(args, pubs, data, motion_calls, commands):
    """Split each goal's path into hops; goals are matched to motion calls etc. by stamp."""
    writes = data['writes']
    write_times = [t for t, _ in writes]
    motion_by_stamp, cb_by_stamp, hop_by_stamp = {}, {}, {}
    for entered, stamp, first in motion_calls:
        motion_by_stamp.setdefault(stamp, (entered, first))
    for t, stamp in data.get('entered', []):
        cb_by_stamp.setdefault(stamp, t)
    for t, _, stamp in commands:
        hop_by_stamp.setdefault(stamp, t)
    out = {key: [] for key in SERIES}
    missing, missing_matched = [], []
    for k, (t_pub, stamp) in enumerate(pubs):
        if k < 2:
            continue  # the first two goals warm up the planner and the link
        end = pubs[k + 1][0] if k + 1 < len(pubs) else t_pub + args.period
        # The first SET_TARGETS after the publish that differs from the last one before it
        # (valid when the motors have settled between goals).
        i = bisect.bisect_left(write_times, t_pub)
        last = writes[i - 1][1] if i else ''
        first = next((t for t, w in writes[i:] if t < end and w != last), None)
        if first is None:
            missing.append(k)
        else:
            out['driver'].append((first - t_pub) * 1e3)
        # Matched: the first SET_TARGETS written once the driver's callback has this goal's
        # first planned CableCommand (a deferred command is sent by the next cycle tick).
        cb = cb_by_stamp.get(stamp)
        j = bisect.bisect_left(write_times, cb) if cb is not None else len(writes)
        written = write_times[j] if j < len(writes) else None
        if written is None:
            missing_matched.append(k)
        else:
            out['matched'].append((written - t_pub) * 1e3)
        if stamp in hop_by_stamp:
            out['hop'].append((hop_by_stamp[stamp] - t_pub) * 1e3)
        call = motion_by_stamp.get(stamp)
        if call is not None:
            out['to_motion'].append((call[0] - t_pub) * 1e3)
            if call[1] is not None:
                out['in_motion'].append((call[1] - call[0]) * 1e3)
                if written is not None:
                    out['after_motion'].append((written - call[1]) * 1e3)
                if cb is not None:
                    out['to_drv'].append((cb - call[1]) * 1e3)
        if cb is not None and written is not None:
            out['in_drv'].append((written - cb) * 1e3)
    return dict(out, missing=missing, missing_matched=missing_matched, goals=len(pubs) - 2)


SERIES = ('driver', 'matched', 'hop', 'to_motion', 'in_motion', 'after_motion', 'to_drv',
          'in_drv')


def merge(passes):
    """Merge the passes of one driver (rounds) and turn the series into percentiles."""
    out = dict(passes[0])
    for other in passes[1:]:
        for key in SERIES + ('missing', 'missing_matched', 'counters', 'warnings',
                             'failures'):
            out[key] = out[key] + other[key]
        out['goals'] += other['goals']
        out['not_ok'] += other['not_ok']
    for key in SERIES:
        out[key] = percentiles(out[key])
    return out


def row(name, st):
    if st is None:
        return f'| {name} | 0 | - | - | - | - |'
    return (f"| {name} | {st['n']} | {st['p50']:.2f} | {st['p90']:.2f} | {st['p99']:.2f} | "
            f"{st['max']:.2f} |")


def baseline_tree(rev, tmp):
    """Extract hedra_driver's Python package at ``rev``; return its PYTHONPATH entry."""
    dest = os.path.join(tmp, 'baseline')
    os.makedirs(dest)
    archive = subprocess.run(['git', '-C', ROOT, 'archive', rev, 'src/hedra_driver/hedra_driver'],
                             check=True, capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', dest], input=archive, check=True)
    return os.path.join(dest, 'src', 'hedra_driver')


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--goals', type=int, default=40)
    ap.add_argument('--period', type=float, default=2.0)
    ap.add_argument('--baud', type=int, default=115200)
    ap.add_argument('--baseline-rev', default=BASELINE_REV,
                    help='git revision of the baseline driver ("none": skip the baseline)')
    ap.add_argument('--rounds', type=int, default=2,
                    help='alternate the drivers this many times (goals split between rounds)')
    ap.add_argument('--executor', default='events', type=executor_list,
                    help='executor of the driver processes (both drivers): events '
                         '(rclpy.experimental.EventsExecutor, what the nodes\' main runs; '
                         'default) or single (rclpy\'s SingleThreadedExecutor); '
                         '"single,events" measures both, alternating in every round')
    ap.add_argument('--deployment', default='split', type=deployment_list,
                    help='split: mock board, driver, motion_node and bench in four '
                         'processes; graph: HedraGraph (ik_node, driver_node, gripper_node, '
                         'estimate_node, motion_node and the mock board as hedra-bringup '
                         '--hardware mock builds them) and the bench; '
                         '"split,graph" measures both, alternating in every round')
    ap.add_argument('--graph-executor', default='events', type=graph_executor_list,
                    help='HedraGraph executor(s) of the graph deployment: events (the '
                         'default of hedra-bringup), single, handover, multi, or a '
                         'comma-separated list (each alternates in every round)')
    ap.add_argument('--no-motion-hop', action='store_true',
                    help='no CableCommand subscriber in the bench (the driver is '
                         'motion_node\'s only reader; no "motion hop" row)')
    ap.add_argument('--role', choices=['bench', 'motion', 'driver', 'graph'], default='bench')
    ap.add_argument('--motion-out')
    ap.add_argument('--port')
    ap.add_argument('--calibration')
    ap.add_argument('--out')
    args = ap.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    executors, args.executor = args.executor, args.executor[0]
    deployments = args.deployment
    graph_executors, args.graph_executor = args.graph_executor, args.graph_executor[0]
    if args.role == 'motion':
        return role_motion(args)
    if args.role == 'driver':
        return role_driver(args)
    if args.role == 'graph':
        return role_graph(args)
    os.environ['ROS_DOMAIN_ID'] = os.environ.get('ROS_DOMAIN_ID') or str(200 + os.getpid() % 30)
    import rclpy
    rest, poses = goal_poses()
    with tempfile.TemporaryDirectory() as tmp:
        calibration(os.path.join(tmp, 'cal.yaml'), rest)
        rclpy.init()
        try:
            drivers = [('driver', None)]
            if args.baseline_rev != 'none':
                drivers.append(('baseline', baseline_tree(args.baseline_rev, tmp)))
            configs = []  # (label, deployment, driver path, executor)
            if 'split' in deployments:
                configs += [(f'{label}_{ex}' if len(executors) > 1 else label, 'split', path,
                             ex) for ex in executors for label, path in drivers]
            if 'graph' in deployments:
                configs += [(f'graph_{ex}', 'graph', None, ex) for ex in graph_executors]
            passes = {label: [] for label, _, _, _ in configs}
            from tqdm import tqdm  # on stderr, one step per pass: nothing inside the timing
            bar = tqdm(total=args.rounds * len(configs), desc='driver_latency_bench',
                       unit='pass', file=sys.stderr)
            for rnd in range(args.rounds):  # alternate, so that all see the same machine
                for label, deployment, path, ex in configs:
                    per_pass = argparse.Namespace(**vars(args))
                    per_pass.goals = max(1, args.goals // args.rounds)
                    per_pass.deployment = deployment
                    if deployment == 'graph':
                        per_pass.graph_executor = ex
                    else:
                        per_pass.executor = ex
                    passes[label].append(run_pass(per_pass, tmp, f'{label}{rnd}', path,
                                                  poses))
                    bar.update(1)
            bar.close()
            results = [dict(merge(passes[label]), label=label, executor=ex,
                            deployment=deployment)
                       for label, deployment, _, ex in configs]
        finally:
            rclpy.try_shutdown()
    load = os.getloadavg()
    graphs = 'graph' in deployments
    print(f'# {args.baud} baud, {args.goals} goals every {args.period} s, motion_node on '
          f'the prototype, deployment '
          f'{",".join(deployments)}'
          f'{", split executor " + ",".join(executors) if "split" in deployments else ""}'
          f'{", graph executor " + ",".join(graph_executors) if graphs else ""}'
          f'{", no motion-hop subscriber" if args.no_motion_hop else ""}; {args.rounds} rounds; '
          f'{time.strftime("%H:%M:%S", time.gmtime())} UTC, load average '
          f'{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}')
    print('| measurement | n | p50 ms | p90 ms | p99 ms | max ms |')
    print('|---|---|---|---|---|---|')
    for r in results:
        if r['deployment'] == 'graph':
            name = f"graph [{r['executor']}]"
        else:
            name = 'this driver' if r['label'].startswith('driver') else \
                f'baseline {args.baseline_rev}'
            if len(executors) > 1:
                name += f" [{r['executor']}]"
            if graphs:
                name = f'split {name}'
        print(row(f'{name}: goal -> SET_TARGETS written (first differing)', r['driver']))
        print(row(f'{name}: goal -> SET_TARGETS written (matched by goal stamp)',
                  r['matched']))
        print(row(f'{name} run: goal -> first planned CableCommand (motion hop)', r['hop']))
        print(row(f'{name} run: publish -> motion_node goal_pose callback starts',
                  r['to_motion']))
        print(row(f'{name} run: goal_pose callback -> first planned CableCommand published '
                  '(MoveTo round trip + plan)', r['in_motion']))
        print(row(f'{name}: first planned CableCommand published -> SET_TARGETS written',
                  r['after_motion']))
        print(row(f'{name}: first planned CableCommand published -> driver callback starts',
                  r['to_drv']))
        print(row(f'{name}: driver callback starts -> SET_TARGETS written', r['in_drv']))
    for r in results:
        print(f"# {r['label']}: goals {r['goals']}, no SET_TARGETS {len(r['missing'])} "
              f"(goals {r['missing'][:20]}), not matched {len(r['missing_matched'])}, "
              f"CableCommands not OK {r['not_ok']}, "
              f"driver {r['counters']}")
        for line in r['failures']:
            print(f"# {r['label']} FAILED pass: {line}")
        for line in r['warnings'][:10]:
            print(f"# {r['label']} driver log: {line}")
    by = {(r['label'].split('_')[0], r['executor']): r for r in results}
    pairs = [(f'this/baseline [{ex}]', ('driver', ex), ('baseline', ex)) for ex in executors]
    if len(executors) > 1:
        pairs += [(f'this driver {b}/{a}', ('driver', b), ('driver', a))
                  for a, b in [tuple(executors[:2])]]
    if graphs:
        pairs += [(f'graph [{g}]/split [{ex}]', ('graph', g), ('driver', ex))
                  for g in graph_executors for ex in executors]
        if len(graph_executors) > 1:
            pairs += [(f'graph {g}/{graph_executors[0]}', ('graph', g),
                       ('graph', graph_executors[0])) for g in graph_executors[1:]]
    for what, num, den in pairs:
        for key, path in (('driver', 'goal -> SET_TARGETS (first differing)'),
                          ('matched', 'goal -> SET_TARGETS (matched)'),
                          ('after_motion', 'first planned command -> SET_TARGETS')):
            if num in by and den in by and by[num][key] and by[den][key]:
                new, old = by[num][key], by[den][key]
                print(f"# ratio {what}, {path}: p50 {new['p50'] / old['p50']:.2f}, "
                      f"p99 {new['p99'] / old['p99']:.2f}, max {new['max'] / old['max']:.2f}")


if __name__ == '__main__':
    main()
