#!/usr/bin/env python3
"""
hedra_driver's BoardSession on a noisy line: link losses, time ENABLED, final error.

For each fraction of corrupted bytes (``--rates``, both directions, from the board's start:
``hedra-mock-board --corrupt F`` in its own process on a pty) and each set of link bounds
(``--bounds``: ``default`` = the node's defaults, reply_timeout 40 ms and watchdog 250 ms;
``loaded`` = reply_timeout 200 ms and watchdog 1000 ms, for a loaded host), a session is set
up (retried as a whole within 20 s), enabled once and sent 20 Hz cable commands (a new
target every 50 ms within the travel limits) for ``--seconds``, then left 3 s to settle.
Nobody enables it again after a loss (as an operator would have to).  Reported per run:
setup time, link losses per minute, the fraction of the run the driver was ENABLED, the
largest |position - last target| in counts at the end (only meaningful while ENABLED), CRC
errors, timeouts, the longest wait with no byte from the board (the link is lost beyond
reply_timeout x 3) and the load average at the end of the run.  ``--seed`` fixes which
bytes the board corrupts (one stream per direction).  The baseline is the same run on a
clean line (rate 0) in the same invocation; the ratio is time ENABLED against it.

Run: ``source scripts/env.sh && flock /tmp/bench.lock python bench/driver_noise_bench.py``
"""

import argparse
import datetime
import os
import platform
import sys
import tempfile
import time

from hedra_common.board_process import BoardProcess
from hedra_driver import safety
from hedra_driver.mapping import load_calibration
from hedra_driver.session import BoardSession, SessionSettings
from tqdm import tqdm
import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'hedra_driver', 'test'))

from rig_calibration import CALIBRATION  # noqa: E402 - the driver tests' calibration

CABLES = ['a0', 'a1', 'a2']
BOUNDS = {'default': {}, 'loaded': {'reply_timeout': 0.2, 'watchdog_ms': 1000}}


def run(rate, bounds, seconds, tmp, seed, bar):
    """One run: returns a dict of what it measured (``bar`` advances by the seconds run)."""
    path = os.path.join(tmp, 'calibration.yaml')
    with open(path, 'w') as f:
        yaml.safe_dump(CALIBRATION, f)
    cal = load_calibration(path)
    by_name = cal.by_name()
    link = os.path.join(tmp, f'board-{rate}-{bounds}')
    board = BoardProcess([sys.executable, '-m', 'hedra_driver.mock_board', '--link', link,
                          '--corrupt', str(rate), '--seed', str(seed)])
    try:
        settings = SessionSettings(port=link, connect_timeout=20.0,
                                   reconnect_backoff_initial=0.05, reconnect_backoff_max=0.2,
                                   **BOUNDS[bounds])
        s = BoardSession(settings, cal)
        t0 = time.monotonic()
        out = s.setup(t0)
        setup_s = time.monotonic() - t0
        if not out.ok:
            return {'rate': rate, 'bounds': bounds, 'setup': f'failed: {out.message}'}
        s.activate()
        deadline = time.monotonic() + 10.0
        while not s.enable(True, time.monotonic()).ok and time.monotonic() < deadline:
            pass
        lo, hi = by_name['a0'].count_limits
        start = time.monotonic()
        t_end = start + seconds
        next_command, k, goal = start, 0, None
        enabled_s, last, shown = 0.0, start, start
        while True:
            now = time.monotonic()
            if now - shown >= 1.0:
                bar.update(round(now - shown))
                shown += round(now - shown)
            if s.safety.state == safety.ENABLED:
                enabled_s += now - last
            last = now
            if now >= t_end + 3.0:
                break
            if now < t_end and now >= next_command:
                k += 1
                goal = [int(lo + (hi - lo) * (0.5 + 0.4 * ((k * 7 + i * 3) % 11 - 5) / 5))
                        for i in range(3)]
                s.cable_command(CABLES, [by_name[n].counts_to_length(c)
                                         for n, c in zip(CABLES, goal)], 0.0, now)
                next_command += 0.05
            s.tick(now)
            time.sleep(0.005)
        st = s.snapshot().status
        error = None
        if st is not None and goal is not None:
            want = [by_name[n].clamp_counts(c)[0] for n, c in zip(CABLES, goal)]
            error = max(abs(st.motors[i].position - want[i]) for i in range(3))
        bar.update(max(0, round(seconds + 3.0 - (shown - start))))
        counters = s.counters()
        final_state = s.safety.state
        silence = s.link.longest_silence
        s.close()
        return {'rate': rate, 'bounds': bounds, 'setup': f'{setup_s:.2f} s',
                'losses_per_min': counters['link_losses'] * 60.0 / seconds,
                'enabled': enabled_s / (last - start), 'final_error': error,
                'final_state': final_state, 'crc_errors': counters['crc_errors'],
                'timeouts': counters['timeouts'], 'frames_sent': counters['frames_sent'],
                'silence_ms': silence * 1000.0, 'load': os.getloadavg()[0]}
    finally:
        board.stop()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--seconds', type=float, default=60.0)
    ap.add_argument('--rates', type=float, nargs='*',
                    default=[0.0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05])
    ap.add_argument('--bounds', nargs='*', default=list(BOUNDS), choices=list(BOUNDS))
    ap.add_argument('--seed', type=int, default=0, help="seed of the mock board's byte faults")
    args = ap.parse_args()
    print(f'# {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, '
          f'{platform.node()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}, '
          f'{args.seconds:g} s of 20 Hz commands per run, seed {args.seed}', flush=True)
    print('| bounds | corrupt | setup | losses/min | ENABLED | vs clean | final error '
          '(counts) | CRC errors | timeouts | longest silence | load |')
    print('|---|---|---|---|---|---|---|---|---|---|---|', flush=True)
    runs = len(args.bounds) * len(args.rates)
    bar = tqdm(total=round(runs * (args.seconds + 3.0)), desc='driver_noise_bench', unit='s',
               file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        for bounds in args.bounds:
            clean = None
            for rate in args.rates:
                r = run(rate, bounds, args.seconds, tmp, args.seed, bar)
                if 'enabled' not in r:
                    bar.write(f'| {bounds} | {rate:.1%} | {r["setup"]} | | | | | | | | |',
                              file=sys.stdout)
                    continue
                if rate == 0.0:
                    clean = r['enabled']
                ratio = f'{r["enabled"] / clean:.2f}' if clean else ''
                err = '' if r['final_error'] is None else str(r['final_error'])
                bar.write(f'| {bounds} | {rate:.1%} | {r["setup"]} | '
                          f'{r["losses_per_min"]:.1f} | {r["enabled"]:.1%} | {ratio} | {err} '
                          f'({r["final_state"]}) | {r["crc_errors"]} | {r["timeouts"]} | '
                          f'{r["silence_ms"]:.0f} ms | {r["load"]:.1f} |', file=sys.stdout)
    bar.close()


if __name__ == '__main__':
    main()
