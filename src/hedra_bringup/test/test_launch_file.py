"""
Static check of launch/hedra.launch.py (launch and launch_ros are not on PyPI).

Parses the file with ``ast`` (nothing is imported) and checks that every
``package=..., executable=...`` pair names a console script in that package's setup.py,
that every config file it can load exists in the source tree, and that every launch
argument has a default.
"""

import ast
import os

from hedra_bringup.config import load_parameters, source_config_dir
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
PACKAGE = os.path.normpath(os.path.join(HERE, '..'))
SRC = os.path.dirname(PACKAGE)
LAUNCH = os.path.join(PACKAGE, 'launch', 'hedra.launch.py')


def _tree():
    with open(LAUNCH, encoding='utf-8') as stream:
        return ast.parse(stream.read(), LAUNCH)


def console_scripts(package):
    """Return the console script names of a package's setup.py (parsed, not run)."""
    path = os.path.join(SRC, package, 'setup.py')
    assert os.path.isfile(path), f'no package {package} in src/'
    with open(path, encoding='utf-8') as stream:
        tree = ast.parse(stream.read(), path)
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    for item in value.elts:
                        names.append(item.value.split('=')[0].strip())
    return names


def _constant_keywords(call):
    return {k.arg: k.value.value for k in call.keywords
            if k.arg and isinstance(k.value, ast.Constant)}


def _calls(tree):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)]


def _arguments(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == 'ARGUMENTS' for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError('no ARGUMENTS table in the launch file')


def test_every_executable_is_a_console_script_of_its_package():
    pairs = set()
    for call in _calls(_tree()):
        kw = _constant_keywords(call)
        if 'package' in kw or 'executable' in kw:
            assert 'package' in kw and 'executable' in kw, ast.dump(call)
            pairs.add((kw['package'], kw['executable']))
    expected = {('hedra_ik', 'ik_node'), ('hedra_driver', 'driver_node'),
                ('hedra_gripper', 'gripper_node'), ('hedra_driver', 'hedra-mock-board'),
                ('hedra_bringup', 'hedra-bringup-sim-board')}
    assert expected <= pairs, sorted(pairs)
    missing = [f'{pkg}/{exe}' for pkg, exe in sorted(pairs) if exe not in console_scripts(pkg)]
    assert not missing, f'not a console script of its package: {missing}'


def test_every_argument_has_a_default_and_the_graph_reads_them():
    tree = _tree()
    arguments = _arguments(tree)
    names = [a[0] for a in arguments]
    assert {'profile', 'port', 'baud', 'hardware'} <= set(names)
    for name, default, text in arguments:
        assert isinstance(default, str) and text, name
    declares = [c for c in _calls(tree)
                if getattr(c.func, 'id', None) == 'DeclareLaunchArgument']
    assert declares and all('default_value' in {k.arg for k in c.keywords} for c in declares)
    read = {c.args[0].value for c in _calls(tree)
            if getattr(c.func, 'id', None) == 'LaunchConfiguration'}
    assert read == set(names)


def test_the_default_profile_and_its_config_files_exist():
    arguments = {a[0]: a[1] for a in _arguments(_tree())}
    config = source_config_dir()
    for profile in {arguments['profile'], 'paper_sim', 'prototype'}:
        path = os.path.join(config, profile + '.yaml')
        assert os.path.isfile(path), path
        params = load_parameters(path)
        assert os.path.isfile(os.path.join(config, params['driver_node']['calibration_file']))
        assert 'baud' in params['driver_node'] and 'profile' in params['ik_node']
    assert arguments['hardware'] in ('real', 'mock', 'sim')


def test_setup_installs_the_launch_file_and_configs():
    with open(os.path.join(PACKAGE, 'setup.py'), encoding='utf-8') as stream:
        text = stream.read()
    assert "glob('launch/*.launch.py')" in text and "glob('config/*.yaml')" in text


@pytest.mark.parametrize('exe', ['hedra-mock-board', 'hedra-bringup-sim-board'])
def test_board_commands_keep_running_without_stdin(exe):
    """Both boards exit when stdin closes; under launch stdin may be closed at once."""
    commands = [node for node in ast.walk(_tree()) if isinstance(node, ast.List) and any(
        isinstance(e, ast.Call) and _constant_keywords(e).get('executable') == exe
        for e in node.elts)]
    assert len(commands) == 1, exe
    words = [e.value for e in commands[0].elts if isinstance(e, ast.Constant)]
    assert '--no-stdin' in words and '--link' in words
