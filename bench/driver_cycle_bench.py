#!/usr/bin/env python3
"""
Command/status cycle rate of hedra_driver's SerialLink against the paced mock board.

For each baud rate the mock board (``hedra-mock-board``, its own process so that it does not
share the interpreter lock with the host) is started on a pty; the host connects with
``SerialLink``, enables the motors and runs back-to-back SET_TARGETS/STATUS cycles for
``--seconds``.  Reported: achieved cycles/s, the theoretical rate of the link for those
frame sizes (baud / 10 bits per byte / bytes per cycle) and their ratio.  Two frame shapes:
``bare`` (SET_TARGETS with targets only, 25 + 55 bytes for 4 motors) and ``node`` (with
speed and current limits, as driver_node sends, 41 + 55 bytes).

Run: ``source scripts/env.sh && python bench/driver_cycle_bench.py``
"""

import argparse
import platform
import statistics
import subprocess
import sys
import time

from hedra_driver import protocol as p
from hedra_driver.link import SerialLink


def start_board(baud, motors):
    proc = subprocess.Popen([sys.executable, '-m', 'hedra_driver.mock_board', '--baud',
                             str(baud), '--motors', str(motors)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line.startswith('PTY '):
        raise RuntimeError(f'mock board printed {line!r}')
    return proc, line.split()[1]


def run(baud, motors, shape, seconds):
    proc, path = start_board(baud, motors)
    try:
        link = SerialLink(path, baud, timeout=0.1, retries=2)
        assert link.connect(5.0), link.last_error
        link.request(p.Enable((1 << motors) - 1))
        limits = tuple([3000] * motors) if shape == 'node' else None
        currents = tuple([1500] * motors) if shape == 'node' else None
        periods = []
        cycles = 0
        k = 0
        t_end = time.monotonic() + seconds
        start = last = time.monotonic()
        while last < t_end:
            k += 1
            targets = tuple((k % 200) + i for i in range(motors))
            reply = link.request(p.SetTargets(targets, limits, currents))
            assert isinstance(reply, p.Status), reply
            now = time.monotonic()
            periods.append(now - last)
            last = now
            cycles += 1
        elapsed = last - start
        req = len(p.encode(p.SetTargets(tuple([0] * motors), limits, currents), 1))
        rep = p.frame_size(p.STATUS, motors)
        theory = baud / 10.0 / (req + rep)
        return {'baud': baud, 'shape': shape, 'bytes': req + rep, 'hz': cycles / elapsed,
                'theory': theory, 'p50_ms': statistics.median(periods) * 1e3,
                'p99_ms': sorted(periods)[int(0.99 * len(periods)) - 1] * 1e3,
                'timeouts': link.timeouts, 'crc_errors': link.crc_errors}
    finally:
        proc.stdin.close()
        proc.wait(timeout=5)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--seconds', type=float, default=4.0)
    ap.add_argument('--motors', type=int, default=4)
    ap.add_argument('--bauds', type=int, nargs='*', default=[115200, 250000, 500000, 1000000])
    args = ap.parse_args()
    print(f'# {platform.processor() or platform.machine()}, Python {platform.python_version()}'
          f', {args.motors} motors, {args.seconds:.0f} s per point')
    print('| baud | frames | bytes/cycle | achieved Hz | theoretical Hz | fraction | '
          'cycle p50 ms | cycle p99 ms | timeouts |')
    print('|---|---|---|---|---|---|---|---|---|')
    for baud in args.bauds:
        for shape in ('bare', 'node'):
            r = run(baud, args.motors, shape, args.seconds)
            print(f"| {r['baud']} | {r['shape']} | {r['bytes']} | {r['hz']:.1f} | "
                  f"{r['theory']:.1f} | {r['hz'] / r['theory'] * 100:.1f} % | "
                  f"{r['p50_ms']:.2f} | {r['p99_ms']:.2f} | {r['timeouts']} |", flush=True)


if __name__ == '__main__':
    main()
