"""
Run the driver node against the board firmware in simavr (instead of the mock board).

One runner (real-time paced, so the firmware's 250 ms watchdog is 250 real ms) per test; the
node opens its pty, which resets the simulated MCU as DTR resets a Mega.  Positions are
those the firmware reports in STATUS.  Tracking tolerance: 3 counts (36 um of cable with the
6 mm pulleys and 3120 counts per pulley revolution).
"""

import os
import time

import pytest

try:
    from hedra_driver.driver_node import DriverNode
    from hedra_msgs.msg import CableCommand
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_srvs.srv import SetBool, Trigger
    import yaml
except ImportError as exc:  # the driver node (or ROS) is not in this environment
    pytest.skip(f'driver node not available: {exc}', allow_module_level=True)

import test_firmware as fw

DOMAIN_ID = 200 + os.getpid() % 30
TOL = 3  # counts
CALIBRATION = {
    'schema': 'hedra.calibration/1',
    'actuators': {
        name: {'motor': i, 'pulley_radius': 0.006, 'rest_length_at_zero': 0.30,
               'min_rest_length': 0.29, 'max_rest_length': 0.31, 'max_cable_speed': 0.02,
               'max_current': 1.5}
        for i, name in enumerate(['a0', 'a1', 'a2'])
    },
}
SEQUENCE = [
    {'a0': 0.297, 'a1': 0.303, 'a2': 0.300},
    {'a0': 0.302, 'a1': 0.298, 'a2': 0.2965},
    {'a0': 0.300, 'a1': 0.300, 'a2': 0.300},
]


class FirmwareRig:
    """The runner, the driver node on its pty and a peer node; call :meth:`close`."""

    def __init__(self, tmp_path):
        """Start the runner and create the nodes (the node is not configured yet)."""
        fw.build_firmware()
        self.board = fw.SimBoard()
        cal = tmp_path / 'calibration.yaml'
        cal.write_text(yaml.safe_dump(CALIBRATION))
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID)
        # A simulated board on a busy machine answers later than a real one: a longer reply
        # timeout than the 40 ms default, so that a slow reply is not taken for a lost link.
        params = {'port': self.board.path, 'calibration_file': str(cal),
                  'connect_timeout': 5.0, 'reconnect_backoff_initial': 0.05,
                  'reconnect_backoff_max': 0.2, 'reply_timeout': 0.15}
        self.node = DriverNode(context=self.ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        self.peer = rclpy.create_node('firmware_test_peer', context=self.ctx)
        self.cable_pub = self.peer.create_publisher(CableCommand, '/hedra/cable_command', 1)
        self.enable_cli = self.peer.create_client(SetBool, '/driver_node/enable')
        self.clear_cli = self.peer.create_client(Trigger, '/driver_node/clear_fault')
        self.home_cli = self.peer.create_client(Trigger, '/driver_node/home')
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)

    def close(self):
        """Destroy the nodes, stop the runner."""
        try:
            self.executor.shutdown(timeout_sec=1.0)
        finally:
            try:
                self.node.release('test teardown')
            except Exception:  # noqa: B902 - teardown after a failed test
                pass
            self.node.destroy_node()
            self.peer.destroy_node()
            rclpy.try_shutdown(context=self.ctx)
            self.board.close()

    def spin_until(self, predicate, timeout, what):
        """Spin until ``predicate()``; fail after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.005)
        assert predicate(), f'{what} not reached within {timeout} s (driver ' \
                            f'{self.node.safety.state}: {self.node.safety.reason})'

    def spin_board_time(self, predicate, board_seconds, what, wall_cap=60.0):
        """
        Spin until ``predicate()``; fail once the firmware's own clock ran ``board_seconds``.

        simavr is paced to the wall clock but falls behind it on a busy machine: a motion
        that takes the firmware 0.3 s may take seconds of wall time, so the bound is in
        board time (STATUS uptime, across a reset too), with ``wall_cap`` s as the last resort.
        """
        deadline = time.monotonic() + wall_cap
        ran_ms, last = 0, None
        while time.monotonic() < deadline:
            if predicate():
                return
            st = self.status()
            if st is not None:
                if last is not None:  # a reset restarts uptime at 0
                    ran_ms += st.uptime_ms - last if st.uptime_ms >= last else st.uptime_ms
                last = st.uptime_ms
                if ran_ms > board_seconds * 1000:
                    break
            self.executor.spin_once(timeout_sec=0.005)
        assert predicate(), f'{what} not reached within {board_seconds} s of board time ' \
                            f'({ran_ms} ms ran; driver {self.node.safety.state}: ' \
                            f'{self.node.safety.reason})'

    def spin_for(self, seconds):
        """Spin for ``seconds``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def call(self, client, request):
        """Call a service, return the response."""
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(request)
        self.spin_until(future.done, 5.0, f'{client.srv_name} response')
        return future.result()

    def status(self):
        """Return the firmware's latest STATUS as the driver received it."""
        return self.node.link.last_status

    def positions(self):
        """Return the motor positions of the latest STATUS."""
        return [m.position for m in self.status().motors]

    def counts(self, name, length):
        """Return the counts of ``length`` for actuator ``name``."""
        return self.node.calibration.by_name()[name].length_to_counts(length)

    def at(self, lengths):
        """Check every named actuator is within TOL counts of ``lengths``."""
        st = self.status()
        if st is None:
            return False
        cal = self.node.calibration.by_name()
        return all(abs(st.motors[cal[n].motor].position - self.counts(n, v)) <= TOL
                   for n, v in lengths.items())

    def cable(self, lengths):
        """Publish a CableCommand stamped now."""
        msg = CableCommand()
        now = self.node.get_clock().now().nanoseconds
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 10 ** 9)
        msg.status = CableCommand.OK
        msg.actuator_names = list(lengths)
        msg.actuator_rest_lengths = [float(v) for v in lengths.values()]
        self.cable_pub.publish(msg)

    def up_and_home(self):
        """Configure, activate, home (ZERO) and enable."""
        from rclpy.lifecycle import TransitionCallbackReturn
        assert self.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert self.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert self.node.link.hello.counts_per_rev == 3120
        res = self.call(self.home_cli, Trigger.Request())
        assert res.success, res.message
        self.spin_for(0.05)
        assert self.positions() == [0, 0, 0, 0]
        res = self.call(self.enable_cli, SetBool.Request(data=True))
        assert res.success, res.message

    def track(self, sequence, timeout=5.0):
        """Command each set of lengths in turn; wait (``timeout`` s of board time) for each."""
        for lengths in sequence:
            self.cable(lengths)
            self.spin_board_time(lambda: self.at(lengths), timeout, f'targets {lengths}')


@pytest.fixture
def rig(tmp_path):
    r = FirmwareRig(tmp_path)  # builds the firmware first (or skips without the toolchain)
    yield r
    r.close()


def test_home_enable_and_track_a_sequence(rig):
    rig.up_and_home()
    rig.track(SEQUENCE)
    st = rig.status()
    assert all(st.motors[i].enabled for i in range(3))
    # settled: the firmware holds the last targets within the tolerance for a while
    rig.spin_for(0.3)
    assert rig.at(SEQUENCE[-1])


def test_silence_stops_the_firmware_then_recovery(rig):
    rig.up_and_home()
    rig.track(SEQUENCE[:1])
    time.sleep(0.6)  # the node does not spin: no frame reaches the firmware
    rig.spin_until(lambda: rig.node.safety.state == 'FAULT', 2.0, 'FAULT after watchdog')
    st = rig.status()
    assert st.watchdog_tripped
    assert all(not m.enabled for m in st.motors)
    assert all(st.motors[i].faults & 0x10 for i in range(3)), st
    held = rig.positions()
    rig.spin_for(0.3)
    assert rig.positions() == pytest.approx(held, abs=TOL), 'moved after the watchdog'
    assert rig.call(rig.clear_cli, Trigger.Request()).success
    assert rig.call(rig.enable_cli, SetBool.Request(data=True)).success
    rig.track(SEQUENCE[1:])


def test_recovers_after_a_firmware_reset(rig):
    rig.up_and_home()
    rig.track(SEQUENCE[:1])
    rig.board.command('reset')  # as a brown-out or the MCU's own watchdog would
    rig.spin_until(lambda: rig.node.safety.state == 'DISCONNECTED', 2.0, 'reset detected')
    rig.spin_until(lambda: rig.node.safety.state == 'IDLE', 5.0, 'reconnected')
    st = rig.status()
    assert all(not m.enabled and m.position == 0 for m in st.motors), st
    rig.cable(SEQUENCE[1])  # not enabled: nothing moves
    rig.spin_for(0.3)
    assert rig.positions() == [0, 0, 0, 0]
    res = rig.call(rig.home_cli, Trigger.Request())
    assert res.success, res.message
    assert rig.call(rig.enable_cli, SetBool.Request(data=True)).success
    rig.track(SEQUENCE[1:])
