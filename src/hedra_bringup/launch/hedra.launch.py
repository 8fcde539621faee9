"""
Launch the HEDRA graph on a system ROS 2 Jazzy install (``ros2 launch hedra_bringup ...``).

    ros2 launch hedra_bringup hedra.launch.py hardware:=real config:=prototype \
        port:=/dev/ttyACM0
    ros2 launch hedra_bringup hedra.launch.py hardware:=sim config:=paper_sim

Arguments (all have defaults): ``config`` (the bringup config: paper_sim | prototype, i.e.
config/<name>.yaml, or a parameters YAML path), ``hardware`` (real | mock | sim), ``port``
(the board's device, empty: the config's; for
mock/sim the symlink the stand-in board keeps pointing at its pty, default
/tmp/hedra_board), ``baud`` (empty: the config's), ``enable``
(true: call /driver_node/enable once the driver is active; default false).

Starts ik_node, driver_node (a lifecycle node: configured once the board is there, then
activated), gripper_node, estimate_node (the pose estimate), motion_node (MoveTo, the one
publisher of arm motion), and for mock/sim the stand-in board.  launch and launch_ros are
not on PyPI, so this file cannot run in the workspace's venv; ``hedra-bringup`` starts the
same graph from the same YAML in one process there.  A test checks it statically.
"""

import os

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, ExecuteProcess, LogInfo,
                            OpaqueFunction, RegisterEventHandler)
from launch.event_handlers import OnProcessIO, OnProcessStart
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition
import yaml

ARGUMENTS = (
    ('config', 'prototype', 'bringup config: prototype or paper_sim (config/<name>.yaml), or '
                            'a parameters YAML path'),
    ('hardware', 'sim', 'real (the board on port), mock (hedra-mock-board) or sim (MuJoCo)'),
    ('port', '', 'serial device (empty: the config port for real, /tmp/hedra_board for '
             'mock/sim: the symlink the stand-in board keeps pointing at its pty)'),
    ('baud', '', 'baud rate (empty: the config driver_node baud)'),
    ('enable', 'false', 'true: enable the motors once the driver is active'),
)


def _lib_executable(package, executable):
    """Path of a console script of an ament_python package (lib/<package>/<executable>)."""
    return os.path.join(get_package_prefix(package), 'lib', package, executable)


def _transition(driver, transition_id):
    return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(driver),
                                       transition_id=transition_id))


def _graph(context):
    name = LaunchConfiguration('config').perform(context)
    hardware = LaunchConfiguration('hardware').perform(context)
    port = LaunchConfiguration('port').perform(context)
    enable = LaunchConfiguration('enable').perform(context).lower() in ('1', 'true', 'yes')
    config = os.path.join(get_package_share_directory('hedra_bringup'), 'config')
    if name.endswith(('.yaml', '.yml')) or os.sep in name:
        params_file = os.path.abspath(name)
    else:
        params_file = os.path.join(config, name + '.yaml')
    with open(params_file, encoding='utf-8') as stream:
        sections = yaml.safe_load(stream)
    driver_params = sections['driver_node']['ros__parameters']
    ik_profile = sections['ik_node']['ros__parameters']['profile']
    baud = LaunchConfiguration('baud').perform(context) or str(driver_params['baud'])
    port = port or (driver_params['port'] if hardware == 'real' else '/tmp/hedra_board')
    # A bare calibration name sits beside the config file (an absolute path stays as is).
    calibration = os.path.join(os.path.dirname(params_file), driver_params['calibration_file'])

    actions = [LogInfo(msg=f'HEDRA: config {name} (robot {ik_profile}), hardware {hardware}, '
                           f'port {port}')]
    driver = LifecycleNode(
        package='hedra_driver', executable='driver_node', name='driver_node', namespace='',
        output='screen',
        parameters=[params_file, {'port': port, 'baud': int(baud),
                                  'calibration_file': calibration, 'autostart': False}])
    configure = _transition(driver, Transition.TRANSITION_CONFIGURE)

    if hardware == 'mock':
        with open(calibration, encoding='utf-8') as stream:
            motors = 1 + max(a['motor'] for a in yaml.safe_load(stream)['actuators'].values())
        board = ExecuteProcess(
            cmd=[_lib_executable(package='hedra_driver', executable='hedra-mock-board'),
                 '--link', port, '--baud', baud, '--motors', str(max(4, motors)),
                 '--no-stdin'],
            name='hedra_mock_board', output='screen')
    elif hardware == 'sim':
        board = ExecuteProcess(
            cmd=[_lib_executable(package='hedra_sim', executable='hedra-sim-board'),
                 '--profile', ik_profile, '--calibration', calibration, '--link', port,
                 '--baud', baud, '--loop-hz', '500', '--ros', '--marker-rate', '2',
                 '--no-stdin'],
            name='hedra_sim_board', output='screen')
    else:
        board = None

    if board is not None:
        # Configure once the board has printed its "PTY <path>" line (the link exists).
        actions.append(board)
        actions.append(RegisterEventHandler(OnProcessIO(
            target_action=board,
            on_stdout=lambda event: [configure] if b'PTY ' in event.text else None)))
    else:
        actions.append(RegisterEventHandler(OnProcessStart(target_action=driver,
                                                           on_start=[configure])))
    actions.append(RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=driver, start_state='configuring', goal_state='inactive',
        entities=[_transition(driver, Transition.TRANSITION_ACTIVATE)])))
    if enable:
        actions.append(RegisterEventHandler(OnStateTransition(
            target_lifecycle_node=driver, start_state='activating', goal_state='active',
            entities=[ExecuteProcess(cmd=['ros2', 'service', 'call', '/driver_node/enable',
                                          'std_srvs/srv/SetBool', '{data: true}'],
                                     output='screen')])))
    actions += [
        driver,
        Node(package='hedra_ik', executable='ik_node', name='ik_node', output='screen',
             parameters=[params_file]),
        Node(package='hedra_gripper', executable='gripper_node', name='gripper_node',
             output='screen', parameters=[params_file]),
        Node(package='hedra_ik', executable='estimate_node', name='estimate_node',
             output='screen', parameters=[params_file]),
        Node(package='hedra_ik', executable='motion_node', name='motion_node', output='screen',
             parameters=[params_file, {'calibration_file': calibration}]),
    ]
    return actions


def generate_launch_description():
    """Return the launch description (arguments, then the graph built from them)."""
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, default, text in ARGUMENTS] + [OpaqueFunction(function=_graph)])
