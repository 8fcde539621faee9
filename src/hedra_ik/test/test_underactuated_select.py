"""The profile's ``ik`` (prototype: underactuated) reaches the CLI and ik_node transparently."""

import io
import json
import os
import time

from geometry_msgs.msg import PoseStamped
from hedra_msgs.msg import CableCommand
from hedra_msgs.srv import SolveIK
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from hedra_ik.cli import main
from hedra_ik.ik_node import IKNode
from hedra_ik.underactuated import UnderactuatedIK

HERE = os.path.dirname(os.path.abspath(__file__))
FORCE_DENSITY = os.path.join(HERE, '..', 'config', 'prototype_force_density.yaml')
DOMAIN = int(os.environ.get('ROS_DOMAIN_ID', 100 + os.getpid() % 100))


@pytest.fixture(scope='module')
def goal():
    """Return a reachable end-effector point: the equilibrium of shifted rest lengths."""
    uik = UnderactuatedIK('prototype')
    return uik.equilibrium(uik.reference_l0 + np.array([-0.006, 0.002, -0.003]),
                           uik.ik.reference.config).ee_position.tolist()


def _as_built_kept(doc):
    for cable in doc['model']['cables']:
        if 'as_built_rest_length' in cable:
            assert doc['solution']['rest_lengths'][cable['name']] == pytest.approx(
                cable['as_built_rest_length'], abs=1e-12)


@pytest.mark.parametrize('how', [['--profile', 'prototype'],
                                 ['--profile', FORCE_DENSITY, '--set', 'ik=underactuated']])
def test_cli_solves_with_the_underactuated_ik(goal, how):
    out = io.StringIO()
    code = main(['solve', *how, '--position', *map(str, goal), '--json'], out=out)
    doc = json.loads(out.getvalue())
    assert code == 0, doc['status']
    assert doc['schema'] == 'hedra.solution/1' and doc['profile'] == 'prototype'
    assert np.linalg.norm(np.array(doc['solution']['ee_pose']['position']) - goal) <= 1e-6
    _as_built_kept(doc)


def test_ik_node_uses_the_profile_ik(goal):
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    executor = SingleThreadedExecutor(context=context)
    node = IKNode(context=context,
                  parameter_overrides=[Parameter('profile', value='prototype')])
    peer = rclpy.create_node('select_test_peer', context=context)
    commands = []
    peer.create_subscription(CableCommand, '/hedra/cable_command', commands.append, 10)
    client = peer.create_client(SolveIK, '/hedra/ik/solve')
    executor.add_node(node)
    executor.add_node(peer)
    try:
        assert isinstance(node.solver, UnderactuatedIK)
        assert client.wait_for_service(timeout_sec=5.0)
        request = SolveIK.Request()
        request.goal = PoseStamped()
        request.goal.header.frame_id = 'hedra_base'
        (request.goal.pose.position.x, request.goal.pose.position.y,
         request.goal.pose.position.z) = goal
        request.goal.pose.orientation.w = 1.0
        request.position_only = True
        future = client.call_async(request)
        end = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert future.done()
        cmd = future.result().command
        assert cmd.status == CableCommand.OK, cmd.message
        assert list(cmd.actuator_names) == ['a0', 'a1', 'a2']
        p = cmd.predicted_ee_pose.position
        assert np.linalg.norm(np.array([p.x, p.y, p.z]) - goal) <= 1e-6
        built = node.solver.model.as_built_rest_lengths
        rest = dict(zip(cmd.cable_names, cmd.cable_rest_lengths))
        assert all(rest[n] == pytest.approx(v, abs=1e-12) for n, v in built.items())
        # a profile with ik: force_density gives the paper's QP IK
        assert node.set_parameters([Parameter('profile', value=FORCE_DENSITY)])[0].successful
        assert not isinstance(node.solver, UnderactuatedIK)
        assert node.solver.model.name == 'prototype'
    finally:
        executor.shutdown()
        peer.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
