"""The bringup configs: every parameter is one its node declares; bad configs refused."""

import math
import os

from hedra_bringup.config import (config_path, ConfigError, driver_calibration,
                                  load_parameters, NODES, resolve, source_config_dir)
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')
from hedra_driver.driver_node import DriverNode  # noqa: E402
from hedra_driver.mapping import load_calibration  # noqa: E402
from hedra_gripper.gripper_node import GripperNode  # noqa: E402
from hedra_ik.estimate_node import EstimateNode  # noqa: E402
from hedra_ik.ik_node import IKNode  # noqa: E402
from hedra_ik.motion_node import MotionNode  # noqa: E402
from rclpy.exceptions import ParameterException  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402

CONFIG = source_config_dir()
CONFIGS = ('paper_sim', 'prototype')
ROS_BUILTIN = ('use_sim_time', 'start_type_description_service')
NODE_CLASSES = {'ik_node': IKNode, 'driver_node': DriverNode, 'gripper_node': GripperNode,
                'estimate_node': EstimateNode, 'motion_node': MotionNode}


@pytest.fixture
def context():
    """Return a fresh rclpy context, shut down afterwards."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _path(config):
    return os.path.join(CONFIG, config + '.yaml')


@pytest.mark.parametrize('config', CONFIGS)
def test_every_parameter_in_the_config_is_declared_with_that_value(context, config):
    params = load_parameters(_path(config))
    assert set(params) == set(NODES)
    for name, cls in NODE_CLASSES.items():
        overrides = []
        if name == 'motion_node':  # reads its calibration at once: the path hedra-bringup and
            # the launch file give it (a bare name resolved in the config directory)
            calibration = resolve(params[name]['calibration_file'], CONFIG)
            params[name]['calibration_file'] = calibration
            overrides = [rclpy.parameter.Parameter('calibration_file', value=calibration)]
        node = cls(context=context, cli_args=['--ros-args', '--params-file', _path(config)],
                   parameter_overrides=overrides)
        try:
            declared = {n: p.value for n, p in node._parameters.items()
                        if n not in ROS_BUILTIN}
            unknown = sorted(set(params[name]) - set(declared))
            assert not unknown, f'{config}: {name} does not declare {unknown}'
            missing = sorted(set(declared) - set(params[name]))
            assert not missing, f'{config}: {name} parameters not in the config: {missing}'
            for key, value in params[name].items():
                got = declared[key]
                if isinstance(value, float) or isinstance(got, float):
                    assert math.isclose(got, value, rel_tol=1e-12), (name, key, got, value)
                elif isinstance(value, list):
                    assert list(got) == pytest.approx(value), (name, key)
                else:
                    assert got == value, (name, key, got, value)
        finally:
            node.destroy_node()


@pytest.mark.parametrize('config', CONFIGS)
def test_config_calibration_matches_the_ik_actuators(config):
    params = load_parameters(_path(config))
    calibration = load_calibration(driver_calibration(params, CONFIG))
    from hedra_ik.model import RobotModel
    robot = RobotModel.from_profile(params['ik_node']['profile'])
    assert [a.name for a in calibration.cable_actuators()] == robot.actuator_names
    gripper = calibration.by_name()[params['gripper_node']['actuator_name']]
    assert gripper.command == 'actuator'
    assert gripper.rest_length_at_zero == params['gripper_node']['open_position']
    assert gripper.tension_per_amp == params['gripper_node']['effort_per_amp']
    assert gripper.free_current == params['gripper_node']['free_current']


@pytest.mark.parametrize('config', CONFIGS)
def test_calibration_zero_is_the_ik_reference(config):
    from hedra_ik.solver import IKSolver
    params = load_parameters(_path(config))
    calibration = load_calibration(driver_calibration(params, CONFIG)).by_name()
    reference = IKSolver(params['ik_node']['profile']).reference.actuator_rest_lengths
    for name, length in reference.items():
        assert calibration[name].rest_length_at_zero == pytest.approx(length, abs=1e-3), name


def test_generated_paper_sim_calibration_is_up_to_date():
    pytest.importorskip('hedra_sim.sim_board')
    from hedra_bringup.calibration import paper_sim_calibration
    fresh = paper_sim_calibration()['actuators']
    with open(os.path.join(CONFIG, 'paper_sim_calibration.yaml'), encoding='utf-8') as stream:
        stored = yaml.safe_load(stream)['actuators']
    assert list(stored) == list(fresh)
    for name, entry in fresh.items():
        for key, value in entry.items():
            if key in ('rest_length_at_zero', 'min_rest_length', 'max_rest_length'):
                assert stored[name][key] == pytest.approx(value, abs=1e-3), (name, key)
            else:
                assert stored[name][key] == value, (name, key)


def test_ik_node_refuses_an_invalid_robot_profile(context, tmp_path):
    with open(_path('paper_sim'), encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    data['ik_node']['ros__parameters']['r'] = -0.1
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises((ParameterException, ValueError)):
        IKNode(context=context, cli_args=['--ros-args', '--params-file', str(bad)])


def test_driver_refuses_an_invalid_calibration(context, tmp_path):
    with open(os.path.join(CONFIG, 'prototype_calibration.yaml'), encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    data['actuators']['a1']['counting_mode'] = 'x3'
    bad = tmp_path / 'calibration.yaml'
    bad.write_text(yaml.safe_dump(data))
    node = DriverNode(context=context,
                      cli_args=['--ros-args', '--params-file', _path('prototype')],
                      parameter_overrides=[rclpy.parameter.Parameter(
                          'calibration_file', value=str(bad))])
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert node.link is None
    finally:
        node.destroy_node()


def test_config_errors_name_the_problem(tmp_path):
    with pytest.raises(ConfigError, match='no file'):
        config_path('no_such_config')
    broken = tmp_path / 'broken.yaml'
    broken.write_text('ik_node:\n  ros__parameters: {}\n')
    with pytest.raises(ConfigError, match='driver_node'):
        load_parameters(str(broken))
    with pytest.raises(ConfigError, match='calibration_file'):
        driver_calibration({'driver_node': {'calibration_file': 'nope.yaml'}}, str(tmp_path))


def test_gripper_node_refuses_invalid_parameters(context, tmp_path):
    with open(_path('prototype'), encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    data['gripper_node']['ros__parameters']['command_kind'] = 'torque'
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match='command_kind'):
        GripperNode(context=context, cli_args=['--ros-args', '--params-file', str(bad)])
