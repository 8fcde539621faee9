"""
hedra-bringup's ``--executor`` and ``--set``: parsed and rejected.

The runs of the program with them (a parameter of the wrong type fails the start; the
events executor with an override) are in the workspace's test/test_bringup_mock.py, beside
the other runs of hedra-bringup as a process.
"""

from hedra_bringup import bringup
import pytest


def test_set_parses_node_parameter_and_a_yaml_value():
    assert bringup.override('driver_node.cycle_rate=200.0') == ('driver_node', 'cycle_rate',
                                                                200.0)
    assert bringup.override('ik_node.limits.max_bend=1') == ('ik_node', 'limits.max_bend', 1)
    assert bringup.override('ik_node.profile=/a/b.yaml') == ('ik_node', 'profile', '/a/b.yaml')
    assert bringup.override('gripper_node.allow_stalling=false')[2] is False
    assert bringup.overrides_of([('ik_node', 'r', 0.04), ('ik_node', 'h', 0.05),
                                 ('driver_node', 'baud', 9600)]) == {
        'ik_node': {'r': 0.04, 'h': 0.05}, 'driver_node': {'baud': 9600}}


@pytest.mark.parametrize('argv', [
    ['--executor', 'threads'],
    ['--set', 'cycle_rate=200.0'],           # no node
    ['--set', 'driver_node.cycle_rate'],     # no value
    ['--set', 'nobody_node.x=1'],            # not a node of the graph
    ['--set', 'driver_node.x={a: 1}'],       # a mapping is no parameter value
    ['--set', 'driver_node.x=[1'],           # not YAML
])
def test_bad_command_lines_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        bringup.main(argv)
    assert exc.value.code == bringup.EXIT_USAGE
    assert 'hedra-bringup' in capsys.readouterr().err


def test_executor_choices_and_default():
    parser = bringup.build_parser()
    assert parser.parse_args([]).executor == 'events'
    for kind in ('multi', 'handover', 'events', 'single'):
        assert parser.parse_args(['--executor', kind]).executor == kind


def test_an_override_that_is_not_an_integer_baud_is_a_usage_error(capsys):
    assert bringup.main(['--hardware', 'mock', '--profile', 'prototype',
                         '--set', 'driver_node.baud=fast']) == bringup.EXIT_USAGE
    assert 'driver_node.baud' in capsys.readouterr().err
