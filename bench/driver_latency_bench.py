#!/usr/bin/env python3
"""
Latency from a PoseStamped on /hedra/goal_pose to the SET_TARGETS bytes written, IK in loop.

One process, one single-threaded executor: hedra_ik's ``IKNode`` (profile ``prototype``),
hedra_driver's ``DriverNode`` and this bench's publisher; the mock board runs in its own
process on a pty at 115200 baud.  The driver's ``SerialLink.on_write`` hook timestamps every
frame as it is written.  Goals alternate every ``--period`` s between the upright reference
pose and a pose 0.1 rad bent (both reachable, solved by the IK); the latency of a goal is
from just before ``publish`` to the first SET_TARGETS written after it whose targets differ
from the last ones written before it (the motors have settled by then).

Run: ``source scripts/env.sh && python bench/driver_latency_bench.py --goals 200``
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from geometry_msgs.msg import PoseStamped
from hedra_driver import protocol as p
from hedra_driver.driver_node import DriverNode
from hedra_ik.ik_node import IKNode
from hedra_ik.solver import IKSolver
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool
import yaml


def calibration(path, rest):
    acts = {name: {'motor': i, 'pulley_radius': 0.006, 'rest_length_at_zero': rest,
                   'min_rest_length': rest - 0.05, 'max_rest_length': rest + 0.05,
                   'max_cable_speed': 0.03}
            for i, name in enumerate(['a0', 'a1', 'a2'])}
    with open(path, 'w') as f:
        yaml.safe_dump({'schema': 'hedra.calibration/1', 'actuators': acts}, f)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--goals', type=int, default=200)
    ap.add_argument('--period', type=float, default=0.25)
    ap.add_argument('--baud', type=int, default=115200)
    args = ap.parse_args()
    os.environ['ROS_DOMAIN_ID'] = str(200 + os.getpid() % 30)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    solver = IKSolver('prototype')
    poses = [solver.solve_shape(b, 0.0) for b in (0.0, 0.1)]
    assert all(r.success for r in poses)
    tmp = tempfile.mkdtemp()
    link, cal = os.path.join(tmp, 'board'), os.path.join(tmp, 'cal.yaml')
    calibration(cal, poses[0].actuator_rest_lengths['a0'])
    board = subprocess.Popen([sys.executable, '-m', 'hedra_driver.mock_board', '--link', link,
                              '--baud', str(args.baud)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    board.stdout.readline()
    rclpy.init()
    ik = IKNode(parameter_overrides=[Parameter('profile', value='prototype')])
    drv = DriverNode(parameter_overrides=[
        Parameter('port', value=link), Parameter('baud', value=args.baud),
        Parameter('calibration_file', value=cal)])
    bench = rclpy.create_node('driver_latency_bench')
    goal_pub = bench.create_publisher(PoseStamped, '/hedra/goal_pose', 1)
    enable = bench.create_client(SetBool, '/driver_node/enable')
    ex = SingleThreadedExecutor()
    for n in (ik, drv, bench):
        ex.add_node(n)
    writes = []
    try:
        assert drv.trigger_configure().value == 1 or drv.link.connected
        drv.trigger_activate()
        drv.link.on_write = lambda wire, t: writes.append((t, wire)) \
            if wire[3] == p.SET_TARGETS else None
        fut = enable.call_async(SetBool.Request(data=True))
        ex.spin_until_future_complete(fut, timeout_sec=10.0)
        assert fut.result().success, fut.result().message
        latencies = []
        for k in range(args.goals + 2):
            res = poses[k % 2]
            msg = PoseStamped()
            msg.header.frame_id = 'hedra_base'
            msg.header.stamp = bench.get_clock().now().to_msg()
            (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) = \
                res.goal_position
            (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
             msg.pose.orientation.w) = res.goal_orientation
            before = writes[-1][1][5:-2] if writes else b''
            n_before = len(writes)
            t_pub = time.monotonic()
            goal_pub.publish(msg)
            first = None
            end = t_pub + args.period
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.001)
                if first is None:
                    for t, wire in writes[n_before:]:
                        if t >= t_pub and wire[5:-2] != before:
                            first = t
                            break
            if k >= 2:  # the first two goals warm up the solver and the link
                latencies.append(None if first is None else first - t_pub)
        got = sorted(x * 1e3 for x in latencies if x is not None)
        missing = sum(x is None for x in latencies)
        print(f'goals {len(latencies)}, answered {len(got)}, none {missing}')
        print(f'latency ms: p50 {statistics.median(got):.2f}  p90 {got[int(0.9 * len(got))]:.2f}'
              f'  p99 {got[min(len(got) - 1, int(0.99 * len(got)))]:.2f}  max {got[-1]:.2f}')
    finally:
        for n in (ik, drv, bench):
            try:
                if n is drv:
                    drv._stop_motors('bench end')
                    drv._release()
                n.destroy_node()
            except Exception:  # noqa: B902
                pass
        rclpy.try_shutdown()
        board.stdin.close()
        board.wait(timeout=10)


if __name__ == '__main__':
    main()
