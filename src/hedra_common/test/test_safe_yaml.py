"""The bounded YAML/JSON reader and the field checks: hostile files cost little, say one line."""

import math
import re
import time

from hedra_common import fields
from hedra_common.safe_yaml import (InputError, load_json_text, load_yaml_text, MAX_NODES,
                                    read_json, read_yaml)
from hypothesis import example, given, settings, strategies as st
import pytest
import yaml


def alias_bomb(levels, width=9):
    """Return a 'billion laughs' document: ``width ** levels`` strings from ~1 KB of text."""
    lines = ['l0: &l0 [' + ', '.join(['"lol"'] * width) + ']']
    for k in range(1, levels):
        lines.append(f'l{k}: &l{k} [' + ', '.join([f'*l{k - 1}'] * width) + ']')
    return '\n'.join(lines) + '\n'


def refused(text, **bounds):
    with pytest.raises(InputError) as info:
        load_yaml_text(text, 'f.yaml', **bounds)
    message = str(info.value)
    assert message.startswith('f.yaml: ') and '\n' not in message, message
    return message


def test_plain_documents_load():
    assert load_yaml_text('a: {b: [1, 2.5, x]}\nc: &c {d: 1}\ne: *c\n') == \
        {'a': {'b': [1, 2.5, 'x']}, 'c': {'d': 1}, 'e': {'d': 1}}
    assert load_yaml_text('') is None
    # YAML 1.1 reads 1e-5 as a string; a config file means the number
    assert load_yaml_text('[1e-5, 2E+3, 1.5e2, 1e999, "1e3", 1_000]') == \
        [1e-5, 2e3, 150.0, math.inf, '1e3', 1000]
    # shrunk by hypothesis: PyYAML dumps the string '0E0' unquoted; read back, it is a float
    assert load_yaml_text(yaml.safe_dump({'0E0': None})) == {0.0: None}


def test_alias_bomb_refused_fast_without_its_text():
    text = alias_bomb(9)  # 9 ** 9 = 387 million strings
    assert len(text) < 1000
    start = time.monotonic()
    message = refused(text)
    assert time.monotonic() - start < 5.0
    assert f'expands to more than {MAX_NODES} nodes' in message and 'lol' not in message
    # a few aliases of a small node are fine
    assert len(load_yaml_text(alias_bomb(3))['l2']) == 9


@pytest.mark.parametrize('text, reason', [
    ('[' * 100_000, 'nested deeper than'),
    ('a:\n' + ''.join(' ' * (i + 1) + 'a:\n' for i in range(60)), 'nested deeper than'),
    ('x: ' + '9' * 400, 'a number of 400 characters'),
    ('x: ' + '1' * 5000 + '.5', 'a number of 5002 characters'),
    ('x: !!python/object/apply:os.system ["true"]', 'could not determine a constructor'),
    ('x: a\x00b', 'NUL character'),
    ('a:\n  b: 1\n  b: 2\n', 'a.b: key given twice'),
    ('a: b: c', 'not valid YAML'),
    ('schema: [', 'not valid YAML'),
    ('x: *nowhere', 'unknown alias'),
    ('x: &a [1, *a]', 'x[1]: recursive alias *a'),
    ('--- 1\n--- 2\n', 'not valid YAML'),
])
def test_hostile_text_is_one_line(text, reason):
    assert reason in refused(text)


def test_field_path_in_bound_errors():
    assert refused('a:\n  b: [1, {c: ' + '7' * 200 + '}]\n').startswith(
        'f.yaml: a.b[1].c: a number of 200')


def test_files(tmp_path):
    path = tmp_path / 'latin1.yaml'
    path.write_bytes(b'name: caf\xe9\n')
    with pytest.raises(InputError, match=r'latin1.yaml: not UTF-8 text \(byte 0xe9'):
        read_yaml(str(path))
    with pytest.raises(InputError, match='cannot read'):
        read_yaml(str(tmp_path / 'missing.yaml'))
    path.write_text('a: ' + 'x' * 2000)
    with pytest.raises(InputError, match='larger than 1000 bytes'):
        read_yaml(str(path), max_bytes=1000)
    path.write_bytes(b'\xef\xbb\xbfa: 1\n')  # a BOM is fine
    assert read_yaml(str(path)) == {'a': 1}


def test_json_bounds(tmp_path):
    with pytest.raises(InputError, match='nested deeper'):
        load_json_text('[' * 100_000 + ']' * 100_000, 'g.json')
    assert load_json_text('{"a": "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[["}') == \
        {'a': '[' * 40}
    big = load_json_text('[' + '9' * 5000 + ', 1]')
    assert big[0] == math.inf and big[1] == 1
    assert load_json_text('[NaN, -Infinity]')[1] == -math.inf
    path = tmp_path / 'g.json'
    path.write_bytes(b'[1, "\xff"]')
    with pytest.raises(InputError, match='g.json: not UTF-8'):
        read_json(str(path))
    path.write_text('[1, 2')
    with pytest.raises(InputError, match='g.json: not valid JSON'):
        read_json(str(path))


def test_field_checks():
    with pytest.raises(InputError, match=r"^a.n_bodys: unknown field \(did you mean 'n_bodies'"):
        fields.check_keys({'n_bodys': 1}, ('n_bodies', 'r'), 'a')
    with pytest.raises(InputError, match='^a.None: keys must be names, got NoneType'):
        fields.check_keys({None: 1}, ('n_bodies',), 'a')
    with pytest.raises(InputError, match='^a.7: keys must be names'):
        fields.check_keys({7: 1}, ('n_bodies',), 'a')
    with pytest.raises(InputError, match='^r: must be finite, got an integer of 400 digits'):
        fields.number(10 ** 400 - 1, 'r')
    with pytest.raises(InputError, match='^r: must be in'):
        fields.number(5e-324, 'r', low=1e-6)
    with pytest.raises(InputError, match='^n: must be in'):
        fields.number(10 ** 400, 'n', 0, 64, integer=True)
    with pytest.raises(InputError, match='^b: expected a number, got True'):
        fields.number(True, 'b')
    assert fields.number(3.0, 'n', integer=True) == 3


# --- property-based: any text, any data ----------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(st.text(max_size=200))
@example('[&a 1, *a')  # shrunk: an anchored scalar in an unclosed flow sequence
@example('? - ')       # shrunk: a complex (sequence) key
@example('&a [*a]')    # shrunk: an alias of the collection being built
def test_any_text_loads_or_is_one_input_error(text):
    try:
        load_yaml_text(text, 'f.yaml')
    except InputError as exc:
        assert str(exc).startswith('f.yaml: ') and '\n' not in str(exc)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_any_text_json_loads_or_is_one_input_error(text):
    try:
        load_json_text(text, 'g.json')
    except InputError as exc:
        assert str(exc).startswith('g.json: ') and '\n' not in str(exc)


# Strings such as '0E0' are left out: YAML 1.1 (PyYAML's dumper) writes them unquoted, and
# this reader takes them for floats as YAML 1.2 does (see test_plain_documents_load).
EXPONENT_FLOAT = r'[-+]?[0-9][0-9_]*(\.[0-9_]*)?[eE][-+]?[0-9]+'
words = st.text(max_size=10).filter(lambda s: not re.fullmatch(EXPONENT_FLOAT, s))
plain = st.recursive(
    st.none() | st.booleans() | st.integers(-10 ** 6, 10 ** 6) |
    st.floats(allow_nan=False, allow_infinity=False) | words,
    lambda inner: st.lists(inner, max_size=4) |
    st.dictionaries(words.filter(bool), inner, max_size=4),
    max_leaves=20)


@settings(max_examples=200, deadline=None)
@given(plain)
def test_round_trip_of_plain_data(value):
    assert load_yaml_text(yaml.safe_dump(value)) == value


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.integers(), st.floats(), st.booleans(), st.text(max_size=5), st.none(),
                 st.lists(st.integers(), max_size=2)))
@example(10 ** 400)
@example(5e-324)
def test_number_is_finite_in_range_or_one_error(value):
    try:
        result = fields.number(value, 'x', -1e6, 1e6)
    except InputError as exc:
        assert str(exc).startswith('x: ') and len(str(exc)) < 200
    else:
        assert math.isfinite(result) and -1e6 <= result <= 1e6


def test_as_list_echoes_a_refused_input_as_given():
    assert fields.as_list(None) is None
    assert fields.as_list(7) == [7]
    assert fields.as_list((1, 'x', 10 ** 400)) == [1, 'x', 10 ** 400]
    assert fields.as_list('ab') == ['a', 'b']  # a string is iterable: as list() reads it
