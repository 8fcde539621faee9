"""Keep one vCPU busy at the lowest priority while the tests run.

On the development VMs, rclpy's MultiThreadedExecutor hands callbacks to its worker threads
slowly when every vCPU is idle: a 50 Hz timer fired about 10 times a second on an idle
machine and 50 times with any other process running. Tests of nodes that need a
multi-threaded executor (action servers, the one-process graph) then time out for a reason
that is not theirs. This spinner takes only CPU time nobody else wants (nice 19) and exits
when the process that started it is gone.
"""

import os
import time

os.nice(19)
parent = os.getppid()
# started by a shell that has already exited (e.g. `(python keep_awake.py &)`): the parent
# is init, which never goes away, so this would spin until killed
running = parent != 1
while running and os.getppid() == parent:
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        pass
