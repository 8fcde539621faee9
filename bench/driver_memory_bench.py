#!/usr/bin/env python3
"""
Memory of driver_node over a long run at 100 Hz (no growth expected).

Starts ``hedra-mock-board`` and the installed ``driver_node`` (``cycle_rate`` 100 Hz,
``autostart``), enables the motors, publishes a CableCommand at 100 Hz (a slow sine on every
actuator within its travel) and samples the driver process's resident set size
(``/proc/<pid>/status`` VmRSS) every ``--sample`` seconds for ``--seconds``.

Run (after ``colcon build --packages-select hedra_driver``):
``source scripts/env.sh && python bench/driver_memory_bench.py --seconds 600``
"""

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time

from hedra_msgs.msg import BoardStatus, CableCommand
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import SetBool
from tqdm import tqdm

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NODE = os.path.join(ROOT, 'install', 'hedra_driver', 'lib', 'hedra_driver', 'driver_node')


def rss_kib(pid):
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return -1


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--seconds', type=float, default=600.0)
    ap.add_argument('--sample', type=float, default=10.0)
    ap.add_argument('--warmup', type=float, default=10.0)
    args = ap.parse_args()
    os.environ['ROS_DOMAIN_ID'] = str(150 + os.getpid() % 50)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    link = os.path.join(tempfile.mkdtemp(), 'board')
    board = subprocess.Popen([sys.executable, '-m', 'hedra_driver.mock_board', '--link', link],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    board.stdout.readline()
    driver = subprocess.Popen([NODE, '--ros-args', '-p', f'port:={link}', '-p',
                               'autostart:=true', '-p', 'cycle_rate:=100.0'],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node('driver_memory_bench')
    pub = node.create_publisher(CableCommand, '/hedra/cable_command', 1)
    last = {}
    node.create_subscription(BoardStatus, '/hedra/board_status',
                             lambda m: last.update(status=m), 10)
    enable = node.create_client(SetBool, '/driver_node/enable')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        assert enable.wait_for_service(timeout_sec=20.0), 'driver_node did not come up'
        fut = enable.call_async(SetBool.Request(data=True))
        ex.spin_until_future_complete(fut, timeout_sec=10.0)
        assert fut.result() and fut.result().success, fut.result()
        t0 = time.monotonic()
        next_pub = t0
        next_sample = t0 + args.warmup
        samples = []
        reenables = 0
        pending = None
        bar = tqdm(total=round(args.seconds + args.warmup), desc='driver_memory_bench',
                   unit='s', file=sys.stderr)
        shown = 0
        while time.monotonic() - t0 < args.seconds + args.warmup:
            now = time.monotonic()
            if int(now - t0) > shown:
                bar.update(int(now - t0) - shown)
                shown = int(now - t0)
            if now >= next_pub:
                phase = 2 * math.pi * 0.2 * (now - t0)
                msg = CableCommand()
                msg.header.stamp = node.get_clock().now().to_msg()
                msg.status = CableCommand.OK
                msg.actuator_names = ['a0', 'a1', 'a2']
                msg.actuator_rest_lengths = [0.30 + 0.01 * math.sin(phase + k) for k in range(3)]
                pub.publish(msg)
                next_pub += 0.01
            st = last.get('status')
            if st is not None and st.driver_state == 'IDLE' and pending is None:
                # after a link loss the driver waits in IDLE for ~/enable (by design)
                pending = enable.call_async(SetBool.Request(data=True))
                reenables += 1
            if pending is not None and pending.done():
                pending = None
                last.pop('status', None)
            if now >= next_sample:
                st = last.get('status')
                samples.append((now - t0 - args.warmup, rss_kib(driver.pid),
                                st.frames_sent if st else 0,
                                f'{st.driver_state} {st.fault_reason}' if st else '?'))
                bar.write(f'{samples[-1][0]:7.1f} s  RSS {samples[-1][1]} KiB  frames_sent '
                          f'{samples[-1][2]}  {samples[-1][3]}  timeouts '
                          f'{st.timeouts if st else "?"}  reconnects '
                          f'{st.reconnects if st else "?"}  re-enables {reenables}',
                          file=sys.stdout)
                next_sample += args.sample
            ex.spin_once(timeout_sec=max(0.0, min(next_pub, next_sample) - time.monotonic()))
        bar.close()
        first, end = samples[0], samples[-1]
        rate = (end[2] - first[2]) / max(1e-9, end[0] - first[0])
        print(f'RSS start {first[1]} KiB, end {end[1]} KiB, change {end[1] - first[1]:+d} KiB '
              f'over {end[0] - first[0]:.0f} s; max {max(s[1] for s in samples)} KiB; '
              f'board frames {rate:.1f} /s')
    finally:
        driver.terminate()
        driver.wait(timeout=10)
        board.stdin.close()
        board.wait(timeout=10)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
