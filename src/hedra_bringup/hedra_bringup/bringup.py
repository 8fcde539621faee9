"""
``hedra-bringup``: the whole HEDRA graph in one process, from a bringup profile.

    hedra-bringup --hardware sim  --profile paper_sim --enable   # MuJoCo robot
    hedra-bringup --hardware mock --profile prototype            # hedra-mock-board
    hedra-bringup --hardware real --profile prototype --port /dev/ttyACM0 --home --enable

Starts ik_node, driver_node (configured and activated) and gripper_node on one
multi-threaded executor (:class:`hedra_bringup.graph.HedraGraph`), and the mock or simulated
board as a child process when asked.  Runs until SIGINT (Ctrl-C) or SIGTERM, then disables
the motors, closes the port, and stops and reaps the board.

Exit codes: 0 after a clean stop on a signal; 1 when the graph fails to start (no board,
handshake failed, enable refused) or the board process dies while running; 2 for a bad
command line or an invalid profile.
"""

import argparse
import signal
import sys
import threading

from hedra_bringup.config import HARDWARE, ProfileError

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2


def build_parser():
    """Return the command line of ``hedra-bringup``."""
    ap = argparse.ArgumentParser(prog='hedra-bringup', description=__doc__.split('\n')[1])
    ap.add_argument('--profile', default='paper_sim',
                    help='bringup profile: paper_sim, prototype or a parameters YAML path')
    ap.add_argument('--hardware', default='sim', choices=HARDWARE,
                    help='real: the board on --port; mock: hedra-mock-board; sim: the '
                         'MuJoCo robot (default)')
    ap.add_argument('--port', default=None, help='serial device (real hardware)')
    ap.add_argument('--baud', type=int, default=None, help='override the profile baud rate')
    ap.add_argument('--home', action='store_true',
                    help='zero the encoders (driver ~/home) once the driver is active: the '
                         'robot must stand in its reference (upright) configuration')
    ap.add_argument('--enable', action='store_true',
                    help='enable the motors once the driver is active (after --home)')
    ap.add_argument('--log-dir', default=None, help='directory for the board log')
    return ap


def main(argv=None):
    """Run the graph until SIGINT/SIGTERM; return the exit code."""
    args = build_parser().parse_args(argv)
    stop = threading.Event()
    signals = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        signals[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        from hedra_bringup.graph import GraphError, HedraGraph
        try:
            graph = HedraGraph(args.profile, args.hardware, port=args.port, baud=args.baud,
                               enable=False, log_dir=args.log_dir)
        except ProfileError as exc:
            print(f'hedra-bringup: invalid profile: {exc}', file=sys.stderr)
            return EXIT_USAGE
        try:
            graph.start()
            for wanted, step in ((args.home, graph.home),
                                 (args.enable, lambda: graph.set_enabled(True))):
                if wanted:
                    ok, message = step()
                    if not ok:
                        raise GraphError(message)
                    print(f'hedra-bringup: {message}', flush=True)
        except (GraphError, RuntimeError, OSError) as exc:
            print(f'hedra-bringup: could not start: {exc}', file=sys.stderr)
            graph.stop()
            return EXIT_FAILURE
        print(f'hedra-bringup: running profile {graph.profile_name} on {args.hardware} '
              f'board {graph.port} (motors {"enabled" if args.enable else "disabled"}); '
              'Ctrl-C stops', flush=True)
        code = EXIT_OK
        try:
            while not stop.wait(0.2):
                ok, reason = graph.healthy()
                if not ok:
                    print(f'hedra-bringup: stopping: {reason}', file=sys.stderr)
                    code = EXIT_FAILURE
                    break
        finally:
            graph.stop()
        print('hedra-bringup: stopped (motors disabled, port closed, board reaped)',
              flush=True)
        return code
    finally:
        for sig, handler in signals.items():
            signal.signal(sig, handler)


if __name__ == '__main__':
    sys.exit(main())
