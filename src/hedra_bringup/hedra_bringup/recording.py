"""
Record the HEDRA graph's topics to a rosbag2-compatible MCAP file (:mod:`hedra_bringup.bag`).

:class:`BagRecorder` is a node that subscribes to the given topics, or to every topic under
``/hedra`` plus ``/diagnostics`` as they appear on the graph (markers included), takes each
message as its CDR bytes (a raw subscription: nothing is decoded and encoded again) and
writes it with its receive time.  ``hedra record``, ``hedra-bringup --record`` and
``hedra-demo --record`` use it.
"""

import os
import sys
import threading
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hedra_bringup.bag import BagWriter, DefinitionNotFound

DEFAULT_PREFIXES = ('/hedra/',)
DEFAULT_TOPICS = ('/diagnostics',)
DISCOVERY_PERIOD = 0.5  # s between looks at the graph for new topics


def wanted(topic, topics):
    """Tell whether ``topic`` is recorded: listed, or (no list) under /hedra or /diagnostics."""
    if '/_action/' in topic:
        return False
    if topics:
        return topic in topics
    return topic.startswith(DEFAULT_PREFIXES) or topic in DEFAULT_TOPICS


class BagRecorder(Node):
    """Subscribes to the graph's topics and writes every message to an MCAP file."""

    def __init__(self, path, topics=(), context=None, node_name='hedra_recorder'):
        """
        Open ``path`` for writing and start looking for topics.

        :param topics: topic names to record; empty: every /hedra topic and /diagnostics
        """
        super().__init__(node_name, context=context)
        self.topics = tuple(t if t.startswith('/') else '/' + t for t in topics)
        self.writer = BagWriter(path)
        self.path = path
        self._lock = threading.Lock()
        self._topic_subscriptions = {}
        self.skipped = {}
        self.counts = {}
        self._discover()
        self.create_timer(DISCOVERY_PERIOD, self._discover)

    def _discover(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self._topic_subscriptions or topic in self.skipped:
                continue
            if not wanted(topic, self.topics) or not types:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # only subscribers so far: its publisher's QoS is not known yet
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for i in infos)
            latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                          for i in infos)
            with self._lock:
                try:
                    self.writer.add_topic(topic, types[0], reliable=reliable)
                except (DefinitionNotFound, ValueError) as exc:
                    self.skipped[topic] = str(exc)
                    self.get_logger().warning(f'not recording {topic}: {exc}')
                    continue
            qos = QoSProfile(depth=100, reliability=(
                ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT),
                durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                            else DurabilityPolicy.VOLATILE))
            kind = _message_class(types[0])
            self._topic_subscriptions[topic] = self.create_subscription(
                kind, topic, self._keeper(topic), qos, raw=True)

    def _keeper(self, topic):
        def keep(data):
            stamp = self.get_clock().now().nanoseconds
            with self._lock:
                if self.writer is not None:
                    self.writer.write(topic, data, stamp)
                    self.counts[topic] = self.counts.get(topic, 0) + 1
        return keep

    def recorded(self):
        """Return ``{topic: messages written}``."""
        with self._lock:
            return dict(self.counts)

    def close(self):
        """Finish the file (later messages are dropped); return the total written."""
        with self._lock:
            if self.writer is None:
                return sum(self.counts.values())
            self.writer.close()
            self.writer = None
            return sum(self.counts.values())


def _message_class(type_name):
    import importlib
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def record_main(args):
    """``hedra record``: record until Ctrl-C or ``args.duration``; return the exit code."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from hedra_common.executors import stop_on_signals
    context = Context()
    # Ctrl-C and SIGTERM end the loop between spins, so the bag is always closed (summary
    # and footer written); rclpy's handler raised KeyboardInterrupt inside a callback and
    # SIGTERM ended the process with the file cut off.
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    recorder = BagRecorder(args.output, args.topics, context=context,
                           node_name=f'hedra_record_{os.getpid()}')
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(recorder)
    print(f'hedra record: writing {args.output} (Ctrl-C stops)', file=sys.stderr, flush=True)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        with stop_on_signals(threading.Event()) as stop:
            while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
                executor.spin_once(timeout_sec=0.1)
    finally:
        counts = recorder.recorded()
        total = recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        rclpy.try_shutdown(context=context)
    for topic, count in sorted(counts.items()):
        print(f'  {topic}: {count}', file=sys.stderr)
    if not total:
        print(f'hedra record: recorded nothing to {args.output}: no publisher on the '
              'topics (is the graph running on this ROS_DOMAIN_ID?)', file=sys.stderr)
        return 1
    print(f'hedra record: {total} messages on {len(counts)} topics in {args.output}',
          file=sys.stderr)
    return 0


class RecordingThread:
    """
    A :class:`BagRecorder` in a context, executor and thread of its own.

    ``hedra-bringup --record`` and ``hedra-demo`` record this way so that writing the file
    never takes a turn of the graph's executors (the gripper's grasp loop runs on one).
    """

    def __init__(self, path, topics=()):
        """Start recording to ``path``."""
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=_no_signal_handlers())
        self.recorder = BagRecorder(path, topics, context=self.context)
        self.path = path
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.recorder)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name='hedra-recorder',
                                        daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.1)

    def recorded(self):
        """Return ``{topic: messages written}``."""
        return self.recorder.recorded()

    def close(self):
        """Stop, finish the file; return ``{topic: messages written}``."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        counts = self.recorder.recorded()
        self.recorder.close()
        self.executor.shutdown()
        self.recorder.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
        return counts


def _no_signal_handlers():
    from rclpy.signals import SignalHandlerOptions
    return SignalHandlerOptions.NO
