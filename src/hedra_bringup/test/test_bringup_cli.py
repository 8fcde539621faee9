"""
hedra-bringup's ``--executor`` and ``--set``: parsed and rejected.

The runs of the program with them (a parameter of the wrong type fails the start; the
events executor with an override) are in the workspace's test/test_bringup_mock.py, beside
the other runs of hedra-bringup as a process.
"""

import os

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
    assert bringup.main(['--hardware', 'mock', '--config', 'prototype',
                         '--set', 'driver_node.baud=fast']) == bringup.EXIT_USAGE
    assert 'driver_node.baud' in capsys.readouterr().err


def _config_copy(tmp_path, replace=None, calibration=None):
    """Copy the prototype bringup config (and its calibration) with text replaced."""
    config = os.path.join(os.path.dirname(__file__), '..', 'config')
    with open(os.path.join(config, 'prototype.yaml'), encoding='utf-8') as stream:
        text = stream.read()
    with open(os.path.join(config, 'prototype_calibration.yaml'), encoding='utf-8') as stream:
        cal = stream.read()
    for old, new in (replace or {}).items():
        assert old in text
        text = text.replace(old, new, 1)
    for old, new in (calibration or {}).items():
        assert old in cal
        cal = cal.replace(old, new, 1)
    (tmp_path / 'prototype_calibration.yaml').write_text(cal, encoding='utf-8')
    path = tmp_path / 'bad_config.yaml'
    path.write_text(text, encoding='utf-8')
    return str(path)


@pytest.mark.parametrize('replace, calibration, expected', [
    ({'driver_node:': 'driver_nod:'}, None,
     "driver_nod: unknown field (did you mean 'driver_node'?)"),
    ({'ik_node:\n  ros__parameters:': 'ik_node:\n  ros__parameter:'}, None,
     "ik_node.ros__parameter: unknown field (did you mean 'ros__parameters'?)"),
    ({'    n_bodies: 6': '    n_bodys: 6'}, None, 'n_bodys: unknown field'),
    ({'    r: 0.04041451884327381': '    r: 1e999'}, None, 'profile.r: must be finite'),
    (None, {'pulley_radius: ': 'pulley_radius: 5e-324 #'}, 'pulley_radius: must be in'),
    (None, {'pulley_radius: ': 'pulley_raduis: '}, "did you mean 'pulley_radius'"),
    ({'ik_node:': 'ik_node: &a\n  x: [*a]\nunused:'}, None, 'x[0]: recursive alias *a'),
    ({'ik_node:': 'ik_node: !!python/name:os.system\nunused:'}, None, 'not valid YAML'),
])
def test_bad_files_exit_2_in_one_line(tmp_path, capsys, replace, calibration, expected):
    path = _config_copy(tmp_path, replace, calibration)
    assert bringup.main(['--hardware', 'mock', '--config', path]) == bringup.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith('hedra-bringup: invalid config: ') and err.count('\n') == 1, err
    assert expected in err, err


@pytest.mark.parametrize('setting', ['ik_node.r=' + '[' * 100_000, 'ik_node.r=' + '9' * 400,
                                     'ik_node.r=!!python/object/apply:os.system ["true"]'])
def test_bad_set_values_exit_2(setting, capsys):
    with pytest.raises(SystemExit) as exc:
        bringup.main(['--set', setting])
    assert exc.value.code == bringup.EXIT_USAGE
    err = capsys.readouterr().err
    assert 'hedra-bringup' in err and 'Traceback' not in err and len(err) < 2000


def test_the_old_profile_flag_says_to_use_config(capsys):
    assert bringup.main(['--hardware', 'mock', '--profile', 'prototype']) == bringup.EXIT_USAGE
    err = capsys.readouterr().err
    assert err == ('hedra-bringup: --profile is now --config (the bringup config: paper_sim, '
                   'prototype or a YAML path): --config prototype\n'), err


def test_a_missing_config_names_the_built_in_ones(capsys):
    assert bringup.main(['--hardware', 'mock', '--config', 'no_such']) == bringup.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("hedra-bringup: invalid config: config 'no_such': no file ")
    assert 'paper_sim, prototype' in err and err.count('\n') == 1, err
