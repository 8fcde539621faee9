"""Fixtures of the workspace tests: a fresh rclpy context and executor per test."""

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
import pytest


@pytest.fixture
def ros():
    """Yield (context, executor); both are shut down after the test."""
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        yield context, executor
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=context)


def spin_until(executor, predicate, timeout_sec=5.0):
    """Spin until predicate() is true or the timeout runs out; return predicate()."""
    import time
    deadline = time.monotonic() + timeout_sec
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return predicate()
