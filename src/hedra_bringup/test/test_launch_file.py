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
                ('hedra_gripper', 'gripper_node'), ('hedra_ik', 'estimate_node'),
                ('hedra_ik', 'motion_node'), ('hedra_driver', 'hedra-mock-board'),
                ('hedra_sim', 'hedra-sim-board')}
    assert expected <= pairs, sorted(pairs)
    missing = [f'{pkg}/{exe}' for pkg, exe in sorted(pairs) if exe not in console_scripts(pkg)]
    assert not missing, f'not a console script of its package: {missing}'


def test_every_argument_has_a_default_and_the_graph_reads_them():
    tree = _tree()
    arguments = _arguments(tree)
    names = [a[0] for a in arguments]
    assert {'config', 'port', 'baud', 'hardware'} <= set(names)
    for name, default, text in arguments:
        assert isinstance(default, str) and text, name
    declares = [c for c in _calls(tree)
                if getattr(c.func, 'id', None) == 'DeclareLaunchArgument']
    assert declares and all('default_value' in {k.arg for k in c.keywords} for c in declares)
    read = {c.args[0].value for c in _calls(tree)
            if getattr(c.func, 'id', None) == 'LaunchConfiguration'}
    assert read == set(names)


def test_the_default_config_and_its_files_exist():
    arguments = {a[0]: a[1] for a in _arguments(_tree())}
    config = source_config_dir()
    for name in {arguments['config'], 'paper_sim', 'prototype'}:
        path = os.path.join(config, name + '.yaml')
        assert os.path.isfile(path), path
        params = load_parameters(path)
        assert os.path.isfile(os.path.join(config, params['driver_node']['calibration_file']))
        assert 'baud' in params['driver_node'] and 'profile' in params['ik_node']
    assert arguments['hardware'] in ('real', 'mock', 'sim')


def test_setup_installs_the_launch_file_and_configs():
    with open(os.path.join(PACKAGE, 'setup.py'), encoding='utf-8') as stream:
        text = stream.read()
    assert "glob('launch/*.launch.py')" in text and "glob('config/*.yaml')" in text


@pytest.mark.parametrize('exe', ['hedra-mock-board', 'hedra-sim-board'])
def test_board_commands_keep_running_without_stdin(exe):
    """Both boards exit when stdin closes; under launch stdin may be closed at once."""
    commands = [node for node in ast.walk(_tree()) if isinstance(node, ast.List) and any(
        isinstance(e, ast.Call) and _constant_keywords(e).get('executable') == exe
        for e in node.elts)]
    assert len(commands) == 1, exe
    words = [e.value for e in commands[0].elts if isinstance(e, ast.Constant)]
    assert '--no-stdin' in words and '--link' in words


class _Recorded:
    """Stand-in for every launch / launch_ros class: keeps its arguments."""

    made = []

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs
        _Recorded.made.append(self)


class _Config(_Recorded):
    def perform(self, context):
        return context[self.args[0]]


def _stub_modules(monkeypatch, share):
    import sys
    import types
    names = {
        'launch': ['LaunchDescription'],
        'launch.actions': ['DeclareLaunchArgument', 'EmitEvent', 'ExecuteProcess', 'LogInfo',
                           'OpaqueFunction', 'RegisterEventHandler'],
        'launch.event_handlers': ['OnProcessIO', 'OnProcessStart'],
        'launch.events': [],
        'launch.substitutions': [],
        'launch_ros.actions': ['LifecycleNode', 'Node'],
        'launch_ros.event_handlers': ['OnStateTransition'],
        'launch_ros.events.lifecycle': ['ChangeState'],
        'lifecycle_msgs.msg': [],
        'ament_index_python.packages': [],
    }
    for module, classes in names.items():
        stub = types.ModuleType(module)
        for cls in classes:
            setattr(stub, cls, type(cls, (_Recorded,), {}))
        monkeypatch.setitem(sys.modules, module, stub)
    sys.modules['launch.events'].matches_action = lambda action: ('matches', action)
    sys.modules['launch.substitutions'].LaunchConfiguration = _Config
    sys.modules['lifecycle_msgs.msg'].Transition = type(
        'Transition', (), {'TRANSITION_CONFIGURE': 1, 'TRANSITION_ACTIVATE': 3})
    packages = sys.modules['ament_index_python.packages']
    packages.get_package_share_directory = lambda package: share
    packages.get_package_prefix = lambda package: f'/prefix/{package}'


def _graph_actions(monkeypatch, tmp_path, **arguments):
    import importlib.util
    share = tmp_path / 'share'
    share.mkdir(exist_ok=True)
    if not (share / 'config').exists():
        (share / 'config').symlink_to(source_config_dir())
    _stub_modules(monkeypatch, str(share))
    spec = importlib.util.spec_from_file_location('hedra_launch_under_test', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    context = {name: default for name, default, _ in module.ARGUMENTS}
    context.update(arguments)
    _Recorded.made = []
    return module._graph(context)


@pytest.mark.parametrize('config,hardware,motors', [('prototype', 'mock', '4'),
                                                    ('paper_sim', 'mock', '46'),
                                                    ('paper_sim', 'sim', None),
                                                    ('prototype', 'real', None)])
def test_the_graph_built_from_the_arguments(monkeypatch, tmp_path, config, hardware, motors):
    """Run the launch file's graph function against stand-ins of launch and launch_ros."""
    actions = _graph_actions(monkeypatch, tmp_path, config=config, hardware=hardware)
    nodes = {a.kwargs['executable']: a for a in actions if 'executable' in a.kwargs}
    assert set(nodes) == {'driver_node', 'ik_node', 'gripper_node', 'estimate_node',
                          'motion_node'}
    params_file, overrides = nodes['driver_node'].kwargs['parameters']
    assert os.path.isfile(params_file) and params_file.endswith(config + '.yaml')
    assert os.path.isfile(overrides['calibration_file'])
    assert nodes['ik_node'].kwargs['parameters'] == [params_file]
    assert nodes['estimate_node'].kwargs['parameters'] == [params_file]
    motion_file, motion_overrides = nodes['motion_node'].kwargs['parameters']
    assert motion_file == params_file
    assert motion_overrides == {'calibration_file': overrides['calibration_file']}
    processes = [a for a in actions if type(a).__name__ == 'ExecuteProcess']
    expected_port = {'real': '/dev/ttyACM0'}.get(hardware, '/tmp/hedra_board')
    assert overrides['port'] == expected_port
    if hardware == 'real':
        assert not processes
        return
    cmd, = [p.kwargs['cmd'] for p in processes]
    assert cmd[cmd.index('--link') + 1] == expected_port
    assert cmd[cmd.index('--baud') + 1] == str(overrides['baud'])
    if motors:
        assert cmd[cmd.index('--motors') + 1] == motors
    else:
        assert os.path.isfile(cmd[cmd.index('--calibration') + 1])
        assert cmd[cmd.index('--profile') + 1] == 'paper_sim'


def test_a_config_path_and_its_calibration_beside_it(monkeypatch, tmp_path):
    """``config:=/some/dir/mine.yaml``: that file, and a bare calibration name beside it."""
    mine = tmp_path / 'mine'
    mine.mkdir()
    for name in ('prototype.yaml', 'prototype_calibration.yaml'):
        (mine / name).write_text(open(os.path.join(source_config_dir(), name),
                                      encoding='utf-8').read(), encoding='utf-8')
    path = str(mine / 'prototype.yaml')
    actions = _graph_actions(monkeypatch, tmp_path, config=path, hardware='real')
    driver, = [a for a in actions if a.kwargs.get('executable') == 'driver_node']
    params_file, overrides = driver.kwargs['parameters']
    assert params_file == path
    assert overrides['calibration_file'] == str(mine / 'prototype_calibration.yaml')
