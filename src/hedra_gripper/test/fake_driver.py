"""
FakeDriverNode: an in-test stand-in for hedra_driver's driver_node (not the real driver).

It speaks the driver's topics (subscribes /hedra/actuator_command, publishes
/hedra/joint_states and /hedra/board_status) and runs the gripper plant of this package
behind a position loop shaped like the mock board's (setpoint ramped at max_speed,
duty = kp * error, duty scaled down when the current exceeds the limit).  There is no
serial link and no safety state machine: tests script a fault or silence with
``fault()`` / ``silence()``.  Positions are actuator rest lengths in m:
``rest_length = open_rest_length - counts / counts_per_metre``; effort is the tension
estimated from the motor current as hedra_driver.mapping does
(``max(0, current - free_current) * tension_per_amp``).
"""

import math
import time

from hedra_msgs.msg import ActuatorCommand, BoardStatus
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

OPEN_REST_LENGTH = 0.30  # m, the fake calibration's gripper rest length fully open


class FakeDriverNode(Node):
    """Stand-in driver over a GripperPlant (motor 'gripper')."""

    def __init__(self, plant, context, kp=0.01, max_speed=3000.0, max_current=2.0):
        """Create it around ``plant``; speeds in counts/s, currents in A."""
        super().__init__('fake_driver', context=context)
        self.plant = plant
        self.kp, self.max_speed, self.max_current = kp, max_speed, max_current
        self.target = 0.0
        self.setpoint = 0.0
        self.limit = max_current
        self.enabled = True
        self.driver_state = 'ENABLED'
        self.fault_reason = ''
        self.silent = False
        self.peak_tension = 0.0
        self.commands = []
        self._last = time.monotonic()
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(ActuatorCommand, '/hedra/actuator_command', self._on_cmd, qos)
        self.joint_pub = self.create_publisher(JointState, '/hedra/joint_states', 5)
        self.status_pub = self.create_publisher(BoardStatus, '/hedra/board_status', 5)
        self.create_timer(0.01, self._tick)
        self.create_timer(0.02, self._publish_joints)
        self.create_timer(0.05, self._publish_status)

    def rest_length(self):
        """Return the gripper's rest length from the encoder, m."""
        return OPEN_REST_LENGTH - self.plant.position / self.plant.counts_per_metre

    def fault(self, reason):
        """Latch a fault: motor disabled, driver_state FAULT."""
        self.enabled = False
        self.driver_state = 'FAULT'
        self.fault_reason = reason

    def silence(self):
        """Stop publishing anything (the driver process died)."""
        self.silent = True
        self.enabled = False

    def _on_cmd(self, msg):
        if 'gripper' not in msg.names or not self.enabled:
            return
        i = list(msg.names).index('gripper')
        value = msg.targets[i]
        if msg.kind == ActuatorCommand.KIND_REST_LENGTH:
            value = (OPEN_REST_LENGTH - value) * self.plant.counts_per_metre
        self.target = value
        self.limit = msg.max_currents[i] if len(msg.max_currents) > i else self.max_current
        self.commands.append(msg)

    def _tick(self):
        now = time.monotonic()
        dt = min(0.02, now - self._last)
        self._last = now
        duty = 0.0
        if self.enabled:
            move = self.max_speed * dt
            self.setpoint += max(-move, min(move, self.target - self.setpoint))
            duty = max(-1.0, min(1.0, self.kp * (self.setpoint - self.plant.position)))
            amps = self.plant.measured_current()
            if amps > self.limit:
                duty *= self.limit / amps
        else:
            self.setpoint = self.target = self.plant.position
        self.plant.step(dt, duty)
        self.peak_tension = max(self.peak_tension, self.plant.tension)

    def _publish_joints(self):
        if self.silent:
            return
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = ['a0', 'a1', 'a2', 'gripper']
        msg.position = [0.5, 0.5, 0.5, self.rest_length()]
        msg.velocity = [0.0] * 4
        amps = max(0.0, self.plant.measured_current() - self.plant.free_current)
        msg.effort = [10.0, 10.0, 10.0, amps * self.plant.tension_per_amp()]
        self.joint_pub.publish(msg)

    def _publish_status(self):
        if self.silent:
            return
        msg = BoardStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.link_state = BoardStatus.LINK_CONNECTED
        msg.driver_state = self.driver_state
        msg.fault_reason = self.fault_reason
        msg.motor_names = ['a0', 'a1', 'a2', 'gripper']
        msg.positions = [0, 0, 0, int(math.floor(self.plant.position))]
        msg.currents = [0.0, 0.0, 0.0, float(self.plant.measured_current())]
        msg.fault_flags = [0, 0, 0, BoardStatus.FAULT_DRIVER if self.fault_reason else 0]
        msg.enabled = [True, True, True, self.enabled]
        self.status_pub.publish(msg)
