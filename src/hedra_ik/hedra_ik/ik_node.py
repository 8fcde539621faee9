"""
ROS 2 node ``ik_node``: what-if IK answers and their pictures; it commands no motor.

Serves ``/hedra/ik/solve`` (SolveIK: the CableCommand an IK answer would be, published
nowhere) and draws the IK's solution of each ``/hedra/goal_pose`` (PoseStamped, reliable,
keep-last 1) as ``/hedra/ik_markers`` (MarkerArray) for RViz, solved only while someone
subscribes to the markers.  Moving the arm to a goal is motion_node's job (MoveTo, and
the same goal topics): it ramps the rest lengths along the robot's equilibrium branch, so
it is the one publisher of ``/hedra/cable_command``.  Parameters: ``profile`` plus every
profile field.

``main`` spins the node on rclpy.experimental.EventsExecutor (``HEDRA_EXECUTOR=single``:
rclpy's SingleThreadedExecutor; see :func:`hedra_common.executors.make_executor`).
"""

import threading

from geometry_msgs.msg import Point, Pose, PoseStamped
from hedra_common.executors import run_node
from hedra_common.qos import COMMAND_QOS
from hedra_msgs.msg import CableCommand
from hedra_msgs.srv import SolveIK
import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from hedra_ik.profiles import FIELDS, flat_fields, load_profile
from hedra_ik.solver import BASE_FRAME
from hedra_ik.ik_interface import solver_for

STATUS = {'OK': CableCommand.OK, 'UNREACHABLE': CableCommand.UNREACHABLE,
          'INFEASIBLE': CableCommand.INFEASIBLE, 'INVALID_GOAL': CableCommand.INVALID_GOAL,
          'SOLVER_ERROR': CableCommand.SOLVER_ERROR}
STRING_FIELDS = {'topology': 'cable topology: nine or six',
                 'actuation': 'actuation: every_cable or prototype'}


def _descriptor(key):
    kind, text, (low, high) = FIELDS[key]
    if kind is int:
        return ParameterDescriptor(description=text, integer_range=[
            IntegerRange(from_value=int(low), to_value=int(high), step=1)])
    return ParameterDescriptor(description=text, floating_point_range=[
        FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)])


def pose_msg(position, quat):
    """Return a geometry_msgs Pose of a position (3 numbers) and a quaternion xyzw."""
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    (pose.orientation.x, pose.orientation.y, pose.orientation.z,
     pose.orientation.w) = (float(v) for v in quat)
    return pose


def _floats(values):
    """Return ``values`` as a list of Python floats (numpy's ``tolist``: 7x a comprehension)."""
    return np.asarray(values, dtype=np.float64).tolist()


def command_from_result(result, goal_msg, stamp):
    """Fill a CableCommand from an :class:`hedra_ik.solver.IKResult`."""
    msg = CableCommand()
    msg.header.stamp = stamp
    msg.header.frame_id = BASE_FRAME
    msg.goal = goal_msg
    msg.status = STATUS[result.code]
    msg.message = result.message
    msg.solve_time = float(result.solve_time)
    msg.equilibrium_residual = (float(result.residual) if result.residual is not None
                                else float('nan'))
    st = result.statics
    if result.has_solution and st is not None and st.ok:
        model = result.model
        msg.cable_names = list(model.cable_names)
        msg.cable_rest_lengths = _floats(st.rest_lengths)
        msg.cable_tensions = _floats(st.tensions)
        msg.actuator_names = list(model.actuator_names)
        msg.actuator_rest_lengths = _floats(st.actuator_rest_lengths)
        msg.actuator_tensions = _floats(st.actuator_tensions)
    ee = result.ee_pose()
    if ee is not None:
        msg.predicted_ee_pose = pose_msg(ee['position'], ee['orientation_xyzw'])
    return msg


def markers_from_result(result, stamp):
    """Return a MarkerArray: bars red, cables coloured blue (low) to yellow (high tension)."""
    array = MarkerArray()
    cfg, st = result.config, result.statics
    if cfg is None or st is None or not st.ok:
        return array
    model = result.model
    nodes = model.node_positions(cfg.rotations, cfg.positions)

    def line_list(ident, ns, width):
        marker = Marker()
        marker.header.frame_id = BASE_FRAME
        marker.header.stamp = stamp
        marker.ns, marker.id = ns, ident
        marker.type, marker.action = Marker.LINE_LIST, Marker.ADD
        marker.scale.x = width
        marker.pose.orientation.w = 1.0
        marker.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
        return marker

    def point(i):
        return Point(x=float(nodes[i][0]), y=float(nodes[i][1]), z=float(nodes[i][2]))

    bars = line_list(0, 'hedra_bars', 0.004)
    bars.color = ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0)
    for a, b in model.bars:
        bars.points.extend([point(a), point(b)])
    cables = line_list(1, 'hedra_cables', 0.0015)
    top = max(float(st.tensions.max()), 1e-9)
    for (a, b), tension in zip(model.cable_nodes, st.tensions):
        level = min(1.0, max(0.0, float(tension) / top))
        color = ColorRGBA(r=level, g=level, b=1.0 - level, a=1.0)
        cables.points.extend([point(a), point(b)])
        cables.colors.extend([color, color])
    array.markers = [bars, cables]
    return array


class IKNode(Node):
    """Inverse kinematics node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare parameters, build the solver and create the interfaces."""
        super().__init__('ik_node', **kwargs)
        self._lock = threading.Lock()
        profile_name = self.declare_parameter(
            'profile', 'paper_sim', ParameterDescriptor(
                description='built-in profile name (paper_sim, prototype) or a YAML path'
            )).value
        base = load_profile(profile_name)
        for key, value in flat_fields(base).items():
            if key in STRING_FIELDS:
                self.declare_parameter(key, value,
                                       ParameterDescriptor(description=STRING_FIELDS[key]))
            else:
                self.declare_parameter(key, value, _descriptor(key))
        self.declare_parameter('gravity', list(base['gravity']), ParameterDescriptor(
            description='gravity vector in hedra_base, m/s^2'))
        self._solver = solver_for(self._profile_from({})).warm_up()
        self.add_pre_set_parameters_callback(self._pre_set)
        self.add_on_set_parameters_callback(self._on_set)
        self._marker_pub = self.create_publisher(MarkerArray, '/hedra/ik_markers', 1)
        self._goal_sub = self.create_subscription(PoseStamped, '/hedra/goal_pose', self._on_goal,
                                                  COMMAND_QOS)
        self._srv = self.create_service(SolveIK, '/hedra/ik/solve', self._on_solve)
        self.get_logger().info(
            f'ik_node ready: profile {self._solver.model.name}, '
            f'{self._solver.model.n_bodies} bodies, {self._solver.model.n_cables} cables, '
            f'{len(self._solver.model.actuators)} actuators')

    @property
    def solver(self):
        """Return the current IK (the profile's ``ik``; swapped atomically on changes)."""
        return self._solver

    # ------------------------------------------------------------------ parameters
    def _profile_from(self, changes):
        """Compose a profile dict from the current parameters updated with ``changes``."""
        values = {p.name: p.value for p in self._parameters.values()}
        values.update(changes)
        base = values.pop('profile')
        data = {k: v for k, v in values.items()
                if k in FIELDS or k in STRING_FIELDS or k == 'gravity'}
        if 'gravity' in data:
            data['gravity'] = list(data['gravity'])
        return load_profile(base, data)

    def _pre_set(self, params):
        """Reset every field to the new ``profile``'s values (unless also set)."""
        names = {p.name for p in params}
        profile = next((p for p in params if p.name == 'profile'), None)
        if profile is None:
            return params
        try:
            base = load_profile(profile.value)
        except ValueError:
            return params  # rejected with its reason in _on_set
        extra = []
        for key, value in flat_fields(base).items():
            if key not in names:
                extra.append(Parameter(key, value=value))
        if 'gravity' not in names:
            extra.append(Parameter('gravity', value=list(base['gravity'])))
        return list(params) + extra

    def _on_set(self, params):
        changes = {p.name: p.value for p in params}
        try:
            solver = solver_for(self._profile_from(changes)).warm_up()
        except (ValueError, RuntimeError, TypeError) as exc:
            reason = f'rejected: {exc}'
            self.get_logger().warning(f'parameter change {sorted(changes)} {reason}')
            return SetParametersResult(successful=False, reason=reason)
        with self._lock:
            self._solver = solver
        self.get_logger().info(f'model rebuilt: profile {solver.model.name}, '
                               f'{solver.model.n_bodies} bodies')
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ solving
    def solve(self, goal_msg, position_only=False):
        """Solve one PoseStamped goal; returns (IKResult, CableCommand)."""
        with self._lock:
            solver = self._solver
        pos = goal_msg.pose.position
        ori = goal_msg.pose.orientation
        position = [pos.x, pos.y, pos.z]
        frame = goal_msg.header.frame_id
        if position_only:
            result = solver.solve_position(position, frame_id=frame)
        else:
            result = solver.solve_pose(position, [ori.x, ori.y, ori.z, ori.w], frame_id=frame)
        return result, command_from_result(result, goal_msg, self.get_clock().now().to_msg())

    def _on_goal(self, msg):
        """Draw the IK's solution of a goal (motion_node moves the arm to it)."""
        if self._marker_pub.get_subscription_count() == 0:
            return
        result, command = self.solve(msg)
        if not result.success:
            self.get_logger().warning(f'goal not solved ({result.code}): {result.message}',
                                      throttle_duration_sec=1.0)
        self._marker_pub.publish(markers_from_result(result, command.header.stamp))

    def _on_solve(self, request, response):
        _, response.command = self.solve(request.goal, request.position_only)
        return response


def main(args=None):
    """Run the node until shutdown (a bad profile or parameter: one line, exit 2)."""
    run_node('ik_node', IKNode, refusals=(RuntimeError,),
             bad_input=(ValueError, ParameterException), args=args)


if __name__ == '__main__':
    main()
