"""
Hostile profiles, goals and goals files: one clear error (or INVALID_GOAL), never a traceback.

Goals go through the public ``solve_*`` API only, so these tests do not depend on where the
goal check lives.
"""

import io
import json
import math

from hypothesis import example, given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

from hedra_ik.cli import main
from hedra_ik.ik_interface import solver_for
from hedra_ik.profiles import load_profile, ProfileError

ANY = dict(max_examples=150, deadline=None,
           suppress_health_check=[HealthCheck.function_scoped_fixture])
HUGE = 10 ** 400


def run(argv):
    out = io.StringIO()
    return main(argv, out=out), out.getvalue()


def profile_error(tmp_path, text, name='mine.yaml'):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode('utf-8'))
    with pytest.raises(ProfileError) as info:
        load_profile(str(path))
    message = str(info.value)
    assert message.startswith(f'{path}: ') and '\n' not in message, message
    return message[len(str(path)) + 2:]


# --- profiles --------------------------------------------------------------------------------

@pytest.mark.parametrize('text, expected', [
    ('n_bodies: ' + '9' * 400, 'n_bodies: a number of 400 characters'),
    ('r: 1e308', 'r: must be in'),
    ('r: 5e-324', 'r: must be in'),
    ('h: 1e999', 'h: must be finite'),
    ('n_bodies: .nan', 'n_bodies: expected an integer, got nan'),
    ('name: [a, b]', 'name: expected a non-empty string'),
    ('base: {a: 1}', 'base: must be one of paper_sim, prototype'),
    ('n_bodys: 12', "n_bodys: unknown field (did you mean 'n_bodies'?)"),
    ('limits: {max_bnd: 0.1}', "limits.max_bnd: unknown field (did you mean 'max_bend'?)"),
    ('limits.max_bnd: 0.1', "limits.max_bnd: unknown field (did you mean 'limits.max_bend'?)"),
    ('null: 1', 'None: keys must be names'),
    ('schema: [', 'not valid YAML'),
    ('a: b: c', 'not valid YAML'),
    ('x: !!python/object/apply:os.system ["true"]', 'not valid YAML: could not determine'),
    ('name: a\x00', 'holds a NUL character'),
    ('gravity: [0, 0, ' + '9' * 40 + ']', 'gravity[2]: must be in'),
    ('- 1', '(top level): expected a mapping'),
])
def test_bad_profile_file_names_file_and_field(tmp_path, text, expected):
    assert profile_error(tmp_path, text).startswith(expected)


def test_profile_file_bounds(tmp_path):
    assert profile_error(tmp_path, b'name: caf\xe9').startswith('not UTF-8 text')
    assert 'nested deeper than' in profile_error(tmp_path, 'limits: ' + '[' * 100_000)
    bomb = 'a0: &a0 [x, x, x, x, x, x, x, x, x]\n' + ''.join(
        f'a{k}: &a{k} [' + ', '.join([f'*a{k - 1}'] * 9) + ']\n' for k in range(1, 8))
    message = profile_error(tmp_path, bomb)
    assert 'expands to more than' in message and 'x, x' not in message


def test_bad_overrides_name_the_field():
    for overrides, expected in [({'n_bodies': math.inf}, 'profile.n_bodies: expected an'),
                                ({'n_bodies': 1e999}, 'profile.n_bodies:'),
                                ({'base': [1]}, 'profile.base: picks the profile'),
                                ({'r': HUGE}, 'profile.r: must be finite, got an integer'),
                                ({'limits.max_bnd': 1}, 'profile.limits.max_bnd: unknown')]:
        with pytest.raises(ProfileError) as info:
            load_profile('paper_sim', overrides)
        assert str(info.value).startswith(expected), str(info.value)


profile_values = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(),
                           st.text(max_size=5), st.lists(st.floats(), max_size=3),
                           st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(['n_bodies', 'r', 'h', 'k_rim', 'q_min', 'name', 'base', 'topology',
                        'gravity', 'limits', 'limits.max_bend', 'tolerances.position',
                        'module_twist', 'ik', 'n_bodys']), profile_values)
@example('n_bodies', math.nan)   # shrunk: ValueError naming no field
@example('name', [])             # shrunk: TypeError unhashable
@example('base', {})             # shrunk: TypeError unhashable
@example('gravity', [HUGE, 0, 0])  # shrunk: OverflowError
@example('limits', 0)            # shrunk: TypeError on a non-mapping section
def test_any_override_loads_or_names_the_field(key, value):
    try:
        profile = load_profile('paper_sim', {key: value})
    except ProfileError as exc:
        assert str(exc).startswith('profile.'), str(exc)
        assert '\n' not in str(exc) and len(str(exc)) < 300
    else:
        assert math.isfinite(profile['r']) and isinstance(profile['n_bodies'], int)


# --- goals through the public API ------------------------------------------------------------

BAD_NUMBERS = [HUGE, -HUGE, math.nan, math.inf, '0.5', True, None, [0.1], {'x': 1}]


@pytest.fixture(scope='module', params=['paper_sim', 'prototype'])
def solver(request):
    return solver_for(request.param)


@pytest.mark.parametrize('bad', BAD_NUMBERS, ids=lambda v: repr(v)[:12])
@pytest.mark.parametrize('index', [0, 2])
def test_bad_number_in_a_goal_is_invalid_goal(solver, bad, index):
    position = [0.0, 0.0, 0.7]
    position[index] = bad
    quat = [0.0, 0.0, 0.0, 1.0]
    quat_bad = list(quat)
    quat_bad[index] = bad
    for result in (solver.solve_pose(position, quat), solver.solve_position(position),
                   solver.solve_pose([0.0, 0.0, 0.7], quat_bad),
                   solver.solve_shape(bad, 0.0), solver.solve_shape(0.1, 0.0, bad)):
        assert result.code == 'INVALID_GOAL' and result.message, result.message
        doc = result.to_document()
        assert doc['status']['code'] == 'INVALID_GOAL' and doc['solution'] is None
        json.dumps(doc, allow_nan=False)


@pytest.mark.parametrize('position', [[0, 0], [0, 0, 0.7, 0], 'abc', 0.7, None,
                                      [[0, 0, 0.7]], np.array([0, 0, np.nan])], ids=repr)
def test_wrong_shape_of_goal_is_invalid_goal(solver, position):
    for result in (solver.solve_pose(position, [0, 0, 0, 1]), solver.solve_position(position)):
        assert result.code == 'INVALID_GOAL', result.message
        json.dumps(result.to_document(), allow_nan=False)


def finite_number(value):
    """Tell whether a goal number is a finite float (1e308 is; an int beyond floats is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


goal_numbers = st.one_of(st.floats(), st.integers(), st.just(HUGE), st.booleans(),
                         st.text(max_size=3), st.none())


@settings(**ANY)
@given(pos=st.lists(goal_numbers, min_size=2, max_size=4),
       quat=st.lists(goal_numbers, min_size=3, max_size=5))
@example(pos=[0, 0, HUGE], quat=[0, 0, 0, 1])   # shrunk: OverflowError in solve_pose
@example(pos=[0, 0, 0.7], quat=[0, 0, 0, HUGE])  # shrunk: OverflowError in the quaternion
@example(pos=['0', '0', '0.7'], quat=[0, 0, 0, 1])  # shrunk: strings were accepted
@example(pos=[0.0, 0.0, 1e308], quat=[0, 0, 0, 1])  # finite: UNREACHABLE, not INVALID_GOAL
def test_any_goal_gives_a_code_and_a_json_document(solver, pos, quat):
    valid = len(pos) == 3 and all(finite_number(v) for v in pos)
    for result in (solver.solve_pose(pos, quat), solver.solve_position(pos)):
        assert result.code in ('OK', 'UNREACHABLE', 'INFEASIBLE', 'INVALID_GOAL', 'SOLVER_ERROR')
        if not valid:
            assert result.code == 'INVALID_GOAL', (pos, result.code)
        json.dumps(result.to_document(), allow_nan=False)


# --- the CLI: exit 2 with one line ------------------------------------------------------------

def one_line_error(argv, capsys):
    code, _ = run(argv)
    err = capsys.readouterr().err
    assert code == 2, (code, err)
    assert err.startswith('hedra-ik: error: ') and err.count('\n') == 1, err
    return err


@pytest.mark.parametrize('text', [
    'n_bodies: 1e999', 'name: [a, b]', 'base: {a: 1}', 'schema: [', 'a: b: c',
    'x: !!python/object/apply:os.system ["true"]', 'n_bodys: 12', 'limits: {max_bnd: 0.1}',
    'name: a\x00', 'r: ' + '9' * 400])
def test_cli_bad_profile_file_exits_2(tmp_path, capsys, text):
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    err = one_line_error(['solve', '--profile', str(path), '--position', '0', '0', '0.7'],
                         capsys)
    assert str(path) in err


@pytest.mark.parametrize('setting', ['n_bodies=1e999', 'base=[1]', 'n_bodys=3',
                                     'r=' + '[' * 100_000])
def test_cli_bad_set_exits_2(capsys, setting):
    one_line_error(['solve', '--set', setting, '--position', '0', '0', '0.7'], capsys)


@pytest.mark.parametrize('content', [
    b'[{"position": [0, 0, 0.7]}, "\xff"]',
    b'[' * 100_000,
    b'{"position": [0, 0, 0.7]}',
    b'[{"positon": [0, 0, 0.7]}]',
    b'[{"orientation_xyzw": [0, 0, 0, 1]}]',
    b'[1, 2',
])
def test_cli_bad_goals_file_exits_2(tmp_path, capsys, content):
    path = tmp_path / 'goals.json'
    path.write_bytes(content)
    err = one_line_error(['solve', '--goals', str(path), '--json'], capsys)
    assert str(path) in err


def test_cli_huge_numbers_in_goals_are_invalid_goals(tmp_path):
    path = tmp_path / 'goals.json'
    path.write_text('[{"position": [0, 0, ' + '7' * 5000 + ']}, '
                    '{"position": [0, 0, 0.7], "orientation_xyzw": [0, 0, 0, ' + '1' * 400 +
                    ']}, {"position": [0, 0, 0.75], "orientation_xyzw": [0, 0, 0, 1]}]')
    code, text = run(['solve', '--goals', str(path), '--json'])
    docs = json.loads(text)
    assert code == 3
    assert [d['status']['code'] for d in docs] == ['INVALID_GOAL', 'INVALID_GOAL', 'OK']
    assert docs[0]['goal']['position'] == [0.0, 0.0, None]


def test_cli_compact_output_holds_the_model_once(tmp_path):
    goals = [{'position': [0, 0, 0.75], 'orientation_xyzw': [0, 0, 0, 1]},
             {'position': [0.05, 0.0, 0.7]}, {'position': [0, 0, math.inf]}]
    path = tmp_path / 'goals.json'
    path.write_text(json.dumps(goals))
    code, full = run(['solve', '--goals', str(path), '--json'])
    code_c, compact = run(['solve', '--goals', str(path), '--compact'])
    assert code == code_c == 3 and compact.count('\n') == 1
    doc = json.loads(compact)
    assert doc['schema'] == 'hedra.solutions/1' and doc['profile'] == 'paper_sim'
    docs = json.loads(full)
    assert doc['model'] == docs[0]['model']
    assert [dict(d, model=doc['model']) for d in doc['solutions']] == [
        dict(d, status=dict(d['status'], solve_time_s=s['status']['solve_time_s']))
        for d, s in zip(docs, doc['solutions'])]
    assert len(compact) < len(full) / 2


def test_calibration_data_file_is_read_with_the_bounds(tmp_path):
    from hedra_ik.calibration_data import CalibrationDataError, load_data
    path = tmp_path / 'run.yaml'
    path.write_text('a0: &a0 [x, x, x, x, x, x, x, x, x]\n' + ''.join(
        f'a{k}: &a{k} [' + ', '.join([f'*a{k - 1}'] * 9) + ']\n' for k in range(1, 9)))
    with pytest.raises(CalibrationDataError, match=f'^{path}: a7: expands to more than'):
        load_data(str(path))
    path.write_text('samples: ' + '[' * 100_000)
    with pytest.raises(CalibrationDataError, match='nested deeper than'):
        load_data(str(path))
