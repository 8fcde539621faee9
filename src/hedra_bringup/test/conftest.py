"""Fixtures of hedra_bringup's node tests: a peer node in a context of its own."""

import os
import time

import pytest

FD_PROFILE = 'prototype_force_density.yaml'


def force_density_profile():
    """Return the path of hedra_ik's prototype force-density profile (installed or source)."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('hedra_ik'), 'config'))
    except Exception:  # noqa: B902 - not installed: the source tree
        pass
    here = os.path.dirname(os.path.abspath(__file__))
    candidates.append(os.path.join(here, '..', '..', 'hedra_ik', 'config'))
    for base in candidates:
        path = os.path.normpath(os.path.join(base, FD_PROFILE))
        if os.path.isfile(path):
            return path
    pytest.skip(f'no {FD_PROFILE} (hedra_ik without the force-density profile)')


@pytest.fixture
def peer():
    """Yield (node, executor) in a context of their own; shut down after the test."""
    rclpy = pytest.importorskip('rclpy')
    from rclpy.executors import SingleThreadedExecutor
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('test_graph_peer', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def spin_until(executor, predicate, timeout):
    """Spin until ``predicate()`` or the timeout; return ``predicate()``."""
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return predicate()
