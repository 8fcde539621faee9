"""
What the node tests share: a private DDS domain, a polling wait and the rig fixtures' shape.

``test_gripper_node.py`` (gripper_node against the in-test ``FakeDriverNode``) and
``test_with_driver.py`` (against the real driver_node and mock board) each build their own
rig; both wait the same way and close every rig a test made, in order, after it.
"""

import os
import time

TIMEOUT = 20.0  # s, generous: the CI machine is shared
DOMAIN_ID = 50 + os.getpid() % 50  # private to this process: other suites run meanwhile


def wait_for(predicate, timeout=TIMEOUT):
    """Poll predicate() until true or timeout; return its last value."""
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)
    return predicate()


def closing_rigs(build):
    """
    Yield ``make(*args, **kwargs)`` that builds a rig with ``build``; close them all after.

    The body of a pytest fixture: ``yield from closing_rigs(Rig)``.
    """
    rigs = []

    def make(*args, **kwargs):
        rigs.append(build(*args, **kwargs))
        return rigs[-1]
    try:
        yield make
    finally:
        for r in rigs:
            r.close()
