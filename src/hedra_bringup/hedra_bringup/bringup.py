"""
``hedra-bringup``: the whole HEDRA graph in one process, from a bringup config.

    hedra-bringup --hardware sim  --config paper_sim --enable   # MuJoCo robot
    hedra-bringup --hardware mock --config prototype            # hedra-mock-board
    hedra-bringup --hardware real --config prototype --port /dev/ttyACM0 --home --enable
    hedra-bringup --hardware mock --config prototype --executor handover
    hedra-bringup --hardware mock --config prototype --record run.mcap

A config is a ROS 2 parameters file with a section per node: ``paper_sim`` and ``prototype``
are built in (``config/<name>.yaml`` of this package), or give a YAML path.  The robot model
the nodes run is its ik_node ``profile`` (a hedra_ik profile).

Starts ik_node, driver_node (configured and activated) and gripper_node in one process
(:class:`hedra_bringup.graph.HedraGraph`): by default (``--executor events``; ``single``
alike with rclpy's SingleThreadedExecutor) ik_node and driver_node, the goal -> SET_TARGETS
path, on rclpy's EventsExecutor in a thread of their own and gripper_node on a
multi-threaded executor that waits until a worker has taken each callback (see
:class:`hedra_common.executors.HandOverExecutor`); ``--executor handover`` puts every node on
that one, ``--executor multi`` every node on rclpy's MultiThreadedExecutor (its hand-out loop
can keep a core busy and starve the driver: see the graph module).
``--set NODE.PARAMETER=VALUE`` (repeatable; the value is read as YAML: ``2.0``, ``true``, a
string) overrides one parameter of the config, e.g.
``--set ik_node.profile=src/hedra_ik/config/prototype_force_density.yaml`` for the
force-density IK on the prototype.  Starts the mock or simulated board as a child process
when asked.  Runs until SIGINT (Ctrl-C) or SIGTERM, then disables the motors, closes the
port, and stops and reaps the board.

Exit codes: 0 after a clean stop on a signal; 1 when the graph fails to start (no board,
handshake failed, enable refused) or the board process dies while running; 2 for a bad
command line or an invalid config.
"""

import argparse
import signal
import sys
import threading

from hedra_bringup.config import ConfigError, EXECUTORS, HARDWARE, NODES
from hedra_common.safe_yaml import InputError, load_yaml_text
from hedra_common.text import help_text

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2


def build_parser():
    """Return the command line of ``hedra-bringup``."""
    ap = argparse.ArgumentParser(prog='hedra-bringup', description=help_text(__doc__))
    ap.add_argument('--config', default='prototype',
                    help='bringup config: prototype (default: the three-motor robot), '
                         'paper_sim or a parameters YAML path')
    # The flag's old name: refused in one line that names the new one (see main).
    ap.add_argument('--profile', dest='old_config_flag', default=None, help=argparse.SUPPRESS)
    ap.add_argument('--hardware', default='sim', choices=HARDWARE,
                    help='real: the board on --port; mock: hedra-mock-board; sim: the '
                         'MuJoCo robot (default)')
    ap.add_argument('--port', default=None, help='serial device (real hardware)')
    ap.add_argument('--baud', type=int, default=None, help='override the config\'s baud rate')
    ap.add_argument('--home', action='store_true',
                    help='zero the encoders (driver ~/home) once the driver is active: the '
                         'robot must stand in its reference (upright) configuration')
    ap.add_argument('--enable', action='store_true',
                    help='enable the motors once the driver is active (after --home)')
    ap.add_argument('--log-dir', default=None, help='directory for the board log')
    ap.add_argument('--record', default=None, metavar='FILE',
                    help='record every /hedra topic and /diagnostics to FILE, a '
                         'rosbag2-compatible MCAP (e.g. run.mcap)')
    ap.add_argument('--executor', default='events', choices=EXECUTORS,
                    help='events (default) or single: ik_node and driver_node on rclpy\'s '
                         'EventsExecutor or SingleThreadedExecutor in a thread of their own, '
                         'gripper_node on the handover one; handover: every node on a '
                         'MultiThreadedExecutor that waits until a worker took each '
                         'callback (no busy hand-out loop); multi: every node on rclpy\'s '
                         'MultiThreadedExecutor')
    ap.add_argument('--set', action='append', default=[], type=override,
                    metavar='NODE.PARAMETER=VALUE',
                    help='override one parameter of the config (repeatable), e.g. '
                         'driver_node.cycle_rate=200.0; VALUE is read as YAML')
    return ap


def override(text):
    """Parse ``NODE.PARAMETER=VALUE`` into (node, parameter, value) for ``--set``."""
    name, sep, raw = text.partition('=')
    node, dot, parameter = name.strip().partition('.')
    if not sep or not dot or not parameter:
        raise argparse.ArgumentTypeError(f'{text!r}: expected NODE.PARAMETER=VALUE')
    if node not in NODES:
        raise argparse.ArgumentTypeError(f'{text!r}: node must be one of {", ".join(NODES)}')
    try:
        value = load_yaml_text(raw, 'value') if raw.strip() else ''
    except InputError as exc:
        raise argparse.ArgumentTypeError(f'{text[:60]!r}: {exc}') from None
    if isinstance(value, (dict, type(None))):
        raise argparse.ArgumentTypeError(f'{text!r}: value must be a number, boolean, '
                                         'string or list')
    return node, parameter, value


def overrides_of(sets):
    """Return ``--set`` items as HedraGraph's ``{node: {parameter: value}}``."""
    out = {}
    for node, parameter, value in sets:
        out.setdefault(node, {})[parameter] = value
    return out


def close_recordings(recorders):
    """Finish the ``--record`` file and say what it holds."""
    for recorder in recorders:
        counts = recorder.close()
        print(f'hedra-bringup: recorded {sum(counts.values())} messages on {len(counts)} '
              f'topics to {recorder.path}', flush=True)


def main(argv=None):
    """Run the graph until SIGINT/SIGTERM; return the exit code."""
    args = build_parser().parse_args(argv)
    if args.old_config_flag is not None:
        print(f'hedra-bringup: --profile is now --config (the bringup config: paper_sim, '
              f'prototype or a YAML path): --config {args.old_config_flag}', file=sys.stderr)
        return EXIT_USAGE
    stop = threading.Event()
    signals = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        signals[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        from hedra_bringup.graph import GraphError, HedraGraph
        recorders = []
        try:
            graph = HedraGraph(args.config, args.hardware, port=args.port, baud=args.baud,
                               enable=False, log_dir=args.log_dir, executor=args.executor,
                               overrides=overrides_of(args.set))
        except ConfigError as exc:
            print(f'hedra-bringup: invalid config: {exc}', file=sys.stderr)
            return EXIT_USAGE
        try:
            if args.record:
                from hedra_bringup.recording import RecordingThread
                recorders.append(RecordingThread(args.record))
            graph.start()
            for wanted, step in ((args.home, graph.home),
                                 (args.enable, lambda: graph.set_enabled(True))):
                if wanted:
                    ok, message = step()
                    if not ok:
                        raise GraphError(message)
                    print(f'hedra-bringup: {message}', flush=True)
        except (GraphError, RuntimeError, OSError, ValueError) as exc:
            print(f'hedra-bringup: could not start: {exc}', file=sys.stderr)
            graph.stop()
            close_recordings(recorders)
            return EXIT_FAILURE
        print(f'hedra-bringup: running config {args.config} (robot {graph.profile_name}) on '
              f'{args.hardware} '
              f'board {graph.port} (motors {"enabled" if args.enable else "disabled"}, '
              f'executor {args.executor}); Ctrl-C stops', flush=True)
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
            close_recordings(recorders)
        print('hedra-bringup: stopped (motors disabled, port closed, board reaped)',
              flush=True)
        return code
    finally:
        for sig, handler in signals.items():
            signal.signal(sig, handler)


if __name__ == '__main__':
    sys.exit(main())
