"""Hostile gripper geometry files: one GripperGeometryError naming the file and the field."""

import math
import subprocess
import sys

from hedra_gripper.kinematics import (check_geometry, default_geometry_path, GripperGeometryError,
                                      load_geometry)
from hedra_common.safe_yaml import InputError, read_yaml
from hypothesis import example, given, settings, strategies as st
import pytest

SHIPPED = read_yaml(default_geometry_path())
with open(default_geometry_path(), encoding='utf-8') as _stream:
    SHIPPED_TEXT = _stream.read()


def refused(tmp_path, text):
    path = tmp_path / 'gripper.yaml'
    path.write_bytes(text if isinstance(text, bytes) else text.encode('utf-8'))
    with pytest.raises(GripperGeometryError) as info:
        load_geometry(str(path))
    message = str(info.value)
    assert message.startswith(f'{path}: ') and '\n' not in message, message
    return message[len(str(path)) + 2:]


def test_shipped_geometry_loads():
    assert load_geometry()['linkage']['finger_length'] == pytest.approx(0.07245)


@pytest.mark.parametrize('old, new, expected', [
    ('rate: 400.0', 'rate: 1e999', 'spring.rate: must be finite'),
    ('rate: 400.0', 'rate: ' + '4' * 400, 'spring.rate: a number of 400 characters'),
    ('rate: 400.0', 'rate: .nan', 'spring.rate: must be finite'),
    ('rate: 400.0', 'rat: 400.0', "spring.rat: unknown field (did you mean 'rate'?)"),
    ('finger_length: 0.07245', 'finger_length: 5e-324', 'linkage.finger_length: must be in'),
    ('finger_length: 0.07245', 'finger_length: fast', 'linkage.finger_length: expected a'),
    ('fingers: 3', 'fingers: 2.5', 'fingers: expected an integer'),
    ('fingers: 3', 'null: 3', 'None: keys must be names'),
    ('coupler_length: 0.023', 'coupler_length: 0.001', '(model): coupler cannot reach'),
    ('linkage:', 'linkages:', "linkages: unknown field (did you mean 'linkage'?)"),
    ('schema: hedra.gripper_geometry/1', 'schema: [', 'not valid YAML'),
])
def test_bad_gripper_geometry(tmp_path, old, new, expected):
    assert old in SHIPPED_TEXT
    assert refused(tmp_path, SHIPPED_TEXT.replace(old, new, 1)).startswith(expected)


def test_hostile_gripper_files(tmp_path):
    assert refused(tmp_path, b'name: \xff').startswith('not UTF-8 text')
    assert 'nested deeper than' in refused(tmp_path, 'linkage: ' + '[' * 100_000)
    bomb = 'a0: &a0 [x, x, x, x, x, x, x, x, x]\n' + ''.join(
        f'a{k}: &a{k} [' + ', '.join([f'*a{k - 1}'] * 9) + ']\n' for k in range(1, 8))
    assert 'expands to more than' in refused(tmp_path, bomb)
    assert refused(tmp_path, 'name: a\x00').startswith('holds a NUL character')


values = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=4),
                   st.lists(st.floats(), max_size=2))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([('linkage', k) for k in SHIPPED['linkage']] +
                       [('spring', k) for k in SHIPPED['spring']] +
                       [('drive', k) for k in SHIPPED['drive']]), values)
@example(('spring', 'rate'), 10 ** 400)       # shrunk: OverflowError in float()
@example(('drive', 'gear_efficiency'), math.inf)
def test_any_field_value_passes_or_names_the_field(field, value):
    section, name = field
    geometry = {k: (dict(v) if isinstance(v, dict) else v) for k, v in SHIPPED.items()}
    geometry[section][name] = value
    try:
        check_geometry(geometry)
    except InputError as exc:
        assert str(exc).startswith(f'{section}.{name}: '), str(exc)
    else:
        assert isinstance(value, (int, float)) and math.isfinite(value)


@pytest.mark.parametrize('text, field', [
    ('schema: [\n', 'not valid YAML'),
    (SHIPPED_TEXT.replace('rate: 400.0', 'rate: 1e999', 1), 'spring.rate: must be finite'),
])
def test_gripper_node_exits_2_on_a_bad_geometry_file(tmp_path, text, field):
    path = tmp_path / 'gripper.yaml'
    path.write_text(text)
    # A refused start happens before the node spins: generous bound for a loaded machine.
    out = subprocess.run([sys.executable, '-m', 'hedra_gripper.gripper_node', '--ros-args',
                          '-p', f'geometry_file:={path}'],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert out.stderr.count('\n') == 1 and 'Traceback' not in out.stderr, out.stderr
    assert f'{path}: {field}' in out.stderr, out.stderr
