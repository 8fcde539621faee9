"""A node started on a bad profile file or parameter: exit 2 with one line, no traceback."""

import os
import subprocess
import sys

import pytest


def start_ik_node(*parameters, node='ik_node'):
    """Run ``node`` as its own process with ``-p`` parameters; return (code, stderr)."""
    cmd = [sys.executable, '-m', f'hedra_ik.{node}', '--ros-args']
    for parameter in parameters:
        cmd += ['-p', parameter]
    # A refused start happens before the node spins: generous bound for a loaded machine.
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONUNBUFFERED='1'))
    return out.returncode, out.stderr


@pytest.mark.parametrize('text, field', [
    ('n_bodies: .nan\n', 'n_bodies: expected an integer'),
    ('schema: [\n', 'not valid YAML'),
    ('r: 1e999\n', 'r: must be finite'),
])
def test_bad_profile_file_exits_2_naming_file_and_field(tmp_path, text, field):
    path = tmp_path / 'mine.yaml'
    path.write_text(text)
    code, err = start_ik_node(f'profile:={path}')
    assert code == 2, err
    assert err.count('\n') == 1 and 'Traceback' not in err, err
    assert str(path) in err and field in err, err


def test_unknown_profile_name_exits_2():
    code, err = start_ik_node('profile:=no_such_robot')
    assert code == 2 and err.count('\n') == 1, err
    assert 'no_such_robot' in err, err


def test_parameter_out_of_range_exits_2():
    code, err = start_ik_node('r:=-1.0')
    assert code == 2 and err.count('\n') == 1, err
    assert 'r' in err and 'out of range' in err, err


@pytest.mark.parametrize('node', ['motion_node', 'estimate_node'])
def test_the_other_ik_nodes_exit_2_on_a_bad_profile(tmp_path, node):
    path = tmp_path / 'mine.yaml'
    path.write_text('r: 1e999\n')
    code, err = start_ik_node(f'profile:={path}', node=node)
    assert code == 2, err
    assert err.count('\n') == 1 and 'Traceback' not in err, err
    assert str(path) in err and 'r: must be finite' in err, err
    code, err = start_ik_node('profile:=no_such_robot', node=node)
    assert code == 2 and err.count('\n') == 1 and 'no_such_robot' in err, err


@pytest.mark.parametrize('parameter, words', [
    ('branch_time:=-1.0', 'branch_time'),
    ('body_damping:=[-1.0]', 'body_damping must be'),
])
def test_estimate_node_exits_2_on_a_bad_parameter(parameter, words):
    code, err = start_ik_node(parameter, node='estimate_node')
    assert code == 2 and err.count('\n') == 1 and 'Traceback' not in err, err
    assert words in err, err
