#!/usr/bin/env python3
"""
Command/status cycle rate of hedra_driver's SerialLink against the paced mock board.

For each baud rate the mock board (``hedra-mock-board``, its own process so that it does not
share the interpreter lock with the host) is started on a pty; the host connects with
``SerialLink``, enables the motors and runs back-to-back SET_TARGETS/STATUS cycles for
``--seconds``.  Two frame shapes: ``bare`` (SET_TARGETS with targets only, 25 + 55 bytes for
4 motors) and ``node`` (with speed and current limits, as driver_node sends, 41 + 55 bytes).
Two modes:

- ``reqrep``: ``SerialLink.request`` - write, wait for the STATUS, write the next (one
  request on the wire at a time, as before split-phase I/O).  Theoretical rate = baud / 10
  bits per byte / (request + reply bytes).
- ``pipelined``: ``SerialLink.send`` keeps ``--depth`` requests in flight (split-phase, as
  driver_node may when a command comes in while the cycle's request waits for its reply);
  the two directions of the full-duplex line then overlap, so the theoretical rate is
  baud / 10 / max(request, reply bytes).

Reported: achieved cycles/s, the theoretical rate and their ratio, the period between
replies (p50, p99), reply timeouts.

Run: ``source scripts/env.sh && python bench/driver_cycle_bench.py``
"""

import argparse
import os
import platform
import statistics
import sys
import time

from hedra_common.board_process import BoardProcess
from hedra_driver import protocol as p
from hedra_driver.link import SerialLink
from tqdm import tqdm


def run(baud, motors, shape, seconds, mode='reqrep', depth=2):
    board = BoardProcess([sys.executable, '-m', 'hedra_driver.mock_board', '--baud', str(baud),
                          '--motors', str(motors)])
    path = board.path
    try:
        link = SerialLink(path, baud, timeout=0.1, retries=2)
        assert link.connect(5.0), link.last_error
        link.request(p.Enable((1 << motors) - 1))
        limits = tuple([3000] * motors) if shape == 'node' else None
        currents = tuple([1500] * motors) if shape == 'node' else None
        periods = []
        cycles = 0
        k = 0

        def frame():
            nonlocal k
            k += 1
            return p.SetTargets(tuple((k % 200) + i for i in range(motors)), limits, currents)
        t_end = time.monotonic() + seconds
        start = last = time.monotonic()
        while last < t_end:
            if mode == 'reqrep':
                reply = link.request(frame())
                answered = [reply]
            else:
                while link.in_flight < depth:
                    link.send(frame())
                link.wait_completed(0.05)
                link.check()
                answered = [r for _, r in link.take_completed()]
            assert all(isinstance(r, p.Status) for r in answered), answered
            now = time.monotonic()
            for _ in answered:
                periods.append((now - last) / len(answered))
            if answered:
                last = now
            cycles += len(answered)
        elapsed = last - start
        req = len(p.encode(p.SetTargets(tuple([0] * motors), limits, currents), 1))
        rep = p.frame_size(p.STATUS, motors)
        theory = baud / 10.0 / ((req + rep) if mode == 'reqrep' else max(req, rep))
        return {'baud': baud, 'shape': shape, 'bytes': req + rep, 'hz': cycles / elapsed,
                'theory': theory, 'p50_ms': statistics.median(periods) * 1e3,
                'p99_ms': sorted(periods)[int(0.99 * len(periods)) - 1] * 1e3,
                'timeouts': link.timeouts, 'crc_errors': link.crc_errors}
    finally:
        board.stop()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--seconds', type=float, default=4.0)
    ap.add_argument('--motors', type=int, default=4)
    ap.add_argument('--bauds', type=int, nargs='*', default=[115200, 250000, 500000, 1000000])
    ap.add_argument('--modes', nargs='*', default=['reqrep', 'pipelined'],
                    choices=['reqrep', 'pipelined'])
    ap.add_argument('--depth', type=int, default=2, help='requests in flight (pipelined)')
    args = ap.parse_args()
    load = os.getloadavg()
    print(f'# {platform.processor() or platform.machine()}, Python {platform.python_version()}'
          f', {args.motors} motors, {args.seconds:.0f} s per point, load average '
          f'{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}')
    print('| baud | mode | frames | bytes/cycle | achieved Hz | theoretical Hz | fraction | '
          'cycle p50 ms | cycle p99 ms | timeouts |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    points = [(baud, mode, shape) for baud in args.bauds for mode in args.modes
              for shape in ('bare', 'node')]
    bar = tqdm(points, desc='driver_cycle_bench', unit='point', file=sys.stderr)
    for baud, mode, shape in bar:
        r = run(baud, args.motors, shape, args.seconds, mode, args.depth)
        bar.write(f"| {r['baud']} | {mode} | {r['shape']} | {r['bytes']} | "
                  f"{r['hz']:.1f} | {r['theory']:.1f} | {r['hz'] / r['theory'] * 100:.1f} % | "
                  f"{r['p50_ms']:.2f} | {r['p99_ms']:.2f} | {r['timeouts']} |", file=sys.stdout)


if __name__ == '__main__':
    main()
