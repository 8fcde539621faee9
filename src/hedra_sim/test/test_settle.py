"""Settle checks of the IK's solutions in the physics (the paper's NTRT validation)."""

import copy
import json
import math

from conftest import PAPER_SHAPES, shape_goal
from hedra_sim import cli
from hedra_sim.mjcf import HedraSim
from hedra_sim.settle import check_document, robot_from_document
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import pytest

TOL_M = 2e-3
TOL_RAD = math.radians(1.0)


@pytest.fixture(scope='module')
def paper_sim(paper_documents):
    """Return one simulation shared by the paper_sim checks."""
    return HedraSim(robot_from_document(paper_documents[0]))


def _assert_within(report):
    assert report['settled'], report['reasons']
    for key in ('error_vs_predicted', 'error_vs_goal'):
        err = report['ee'][key]
        assert err['position_m'] <= TOL_M, (key, report['goal'])
        assert err['angle_rad'] <= TOL_RAD, (key, report['goal'])
    assert report['max_body_drift']['position_m'] <= TOL_M
    assert report['ok'], report['reasons']
    assert not report['slack']


def test_goal_set_is_reachable_and_taut(paper_documents):
    assert len(paper_documents) == len(PAPER_SHAPES)
    codes = [d['status']['code'] for d in paper_documents]
    assert codes == ['OK'] * len(codes)


@pytest.mark.parametrize('from_reference', [False, True], ids=['predicted', 'reference'])
def test_paper_sim_goals_settle_on_target(paper_documents, paper_sim, from_reference):
    for doc in paper_documents:
        _assert_within(check_document(doc, from_reference=from_reference, sim=paper_sim))


@pytest.mark.parametrize('cable', ['j0_s1', 'j2_v3', 'j4_s0', 'j4_v5'])
@pytest.mark.parametrize('shape', [PAPER_SHAPES[0], PAPER_SHAPES[8]], ids=['upright', 'bent'])
def test_corrupted_rest_length_is_a_settle_error(paper_solver, paper_sim, cable, shape):
    doc = shape_goal(paper_solver, shape).to_document()
    good = check_document(doc, sim=paper_sim)
    assert good['ok'], good['reasons']
    bad = copy.deepcopy(doc)
    sol = bad['solution']
    sol['rest_lengths'][cable] *= 1.05
    if cable in sol['actuator_rest_lengths']:
        sol['actuator_rest_lengths'][cable] *= 1.05
    report = check_document(bad, sim=paper_sim)
    assert report['settled']
    assert not report['ok']
    err = report['ee']['error_vs_predicted']
    assert err['position_m'] > TOL_M or err['angle_rad'] > TOL_RAD


@pytest.mark.parametrize('from_reference', [False, True], ids=['predicted', 'reference'])
def test_prototype_goals_settle_on_target(proto_solver, from_reference):
    shapes = [(0.0, 0.0, 0.0, 0.0), (60.0, 0.0, 0.0, 0.0), (90.0, 120.0, 0.0, 0.0),
              (45.0, 270.0, 20.0, 0.2)]
    docs = [shape_goal(proto_solver, s).to_document() for s in shapes]
    sim = HedraSim(robot_from_document(docs[0]))
    assert sim.model.ntendon == 33  # 30 passive cables + 3 clustered actuators
    for doc in docs:
        _assert_within(check_document(doc, from_reference=from_reference, sim=sim))


def test_unreachable_document_fails_against_goal(paper_solver):
    doc = shape_goal(paper_solver, (100.0, 0.0, 0.0, 0.0)).to_document()
    assert doc['status']['code'] == 'UNREACHABLE'
    report = check_document(doc)
    assert report['ee']['error_vs_predicted']['position_m'] <= TOL_M
    assert report['ee']['error_vs_goal']['position_m'] > TOL_M
    assert not report['ok']


def test_document_without_solution_is_not_ok(paper_solver):
    doc = paper_solver.solve_pose([0.0, 0.0, float('nan')], [0, 0, 0, 1]).to_document()
    report = check_document(doc)
    assert not report['ok'] and 'no solution' in report['reasons'][0]


def test_model_mismatch_is_refused(paper_documents):
    doc = copy.deepcopy(paper_documents[0])
    doc['model']['cables'][4]['stiffness'] *= 2.0
    with pytest.raises(ValueError, match='j0_v1'):
        robot_from_document(doc)
    doc = copy.deepcopy(paper_documents[0])
    doc['profile'] = 'my_copy_of_paper_sim'
    assert robot_from_document(doc).n_cables == 45  # rebuilt from the model section


def _write(tmp_path, name, data):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return str(path)


def test_cli_check_list_json_and_exit_codes(tmp_path, capsys, paper_documents, paper_solver):
    docs = paper_documents[:3]
    path = _write(tmp_path, 'list.json', docs)
    assert cli.main(['check', path, '--json']) == 0
    reports = json.loads(capsys.readouterr().out)
    assert isinstance(reports, list) and len(reports) == 3
    assert all(r['schema'] == 'hedra.settle/1' and r['ok'] for r in reports)
    single = _write(tmp_path, 'one.json', paper_documents[5])
    assert cli.main(['check', single, '--from-reference', '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert isinstance(report, dict) and report['start'] == 'reference'
    bad = copy.deepcopy(paper_documents[5])
    bad['solution']['rest_lengths']['j1_v2'] *= 1.05
    bad['solution']['actuator_rest_lengths']['j1_v2'] *= 1.05
    assert cli.main(['check', _write(tmp_path, 'bad.json', [docs[0], bad])]) == 1
    table = capsys.readouterr().out
    assert '1 within tolerance, 1 not' in table and 'FAIL' in table
    # A tolerance loose enough for the corrupted pose passes it: the exit code follows it.
    assert cli.main(['check', _write(tmp_path, 'bad1.json', bad),
                     '--tol-mm', '1000', '--tol-deg', '90']) == 0
    capsys.readouterr()
    assert cli.main(['check', str(tmp_path / 'missing.json')]) == 2
    assert cli.main(['check', path, '--tol-mm', '-1']) == 2
    assert cli.main(['bogus']) == 2


def test_cli_mjcf_compiles(tmp_path):
    out = tmp_path / 'proto.xml'
    assert cli.main(['mjcf', '--profile', 'prototype', '--out', str(out)]) == 0
    import mujoco
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.ntendon == 33


def test_ik_cli_solutions_check_through_both_clis(tmp_path, capsys, paper_solver):
    """hedra-ik solve --goals FILE --json | hedra-sim check, for every goal of the set."""
    ik_cli = pytest.importorskip('hedra_ik.cli')
    from hedra_ik.kinematics import matrix_to_quat, shape_configuration
    goals = []
    for bend, direction, twist, c in PAPER_SHAPES:
        config = shape_configuration(paper_solver.model, math.radians(bend),
                                     math.radians(direction), math.radians(twist), c)
        goals.append({'position': config.ee_position.tolist(),
                      'orientation_xyzw': matrix_to_quat(config.ee_rotation).tolist()})
    goals_path = _write(tmp_path, 'goals.json', goals)
    capsys.readouterr()
    assert ik_cli.main(['solve', '--profile', 'paper_sim', '--goals', goals_path,
                        '--json']) == 0
    docs = json.loads(capsys.readouterr().out)
    # Every goal from the predicted poses; every third from the reference (all of them
    # settle from the reference in test_paper_sim_goals_settle_on_target).
    for docs_used, extra in ((docs, []), (docs[::3], ['--from-reference'])):
        solutions = _write(tmp_path, 'solutions.json', docs_used)
        assert cli.main(['check', solutions, '--json'] + extra) == 0
        reports = json.loads(capsys.readouterr().out)
        assert len(reports) == len(docs_used)
        for report in reports:
            assert report['ee']['error_vs_goal']['position_m'] <= TOL_M
            assert report['ee']['error_vs_goal']['angle_rad'] <= TOL_RAD


def test_prototype_as_built_passive_cables_limit_the_reach(proto_solver):
    """With passive cables at their as-built lengths only the reference is held exactly."""
    upright = shape_goal(proto_solver, (0.0, 0.0, 0.0, 0.0)).to_document()
    bent = shape_goal(proto_solver, (20.0, 0.0, 0.0, 0.0)).to_document()
    sim = HedraSim(robot_from_document(upright))
    assert check_document(upright, sim=sim, as_built=True)['ok']
    assert check_document(bent, sim=sim)['ok']  # the IK's own passive lengths: reached
    report = check_document(bent, sim=sim, as_built=True)
    assert report['settled'] and report['passive_cables'] == 'as_built'
    # The three actuators (K_a = 2000 N/m) cannot bend the stiffer passive network.
    assert report['ee']['error_vs_goal']['angle_rad'] > math.radians(10.0)
    assert not report['ok']


@pytest.mark.parametrize('overrides', [{'n_bodies': 12}, {'n_bodies': 4, 'k_saddle': 1e5}])
def test_overridden_profiles_are_rebuilt_from_the_document(overrides):
    from hedra_ik.solver import IKSolver
    solver = IKSolver('paper_sim', overrides)
    doc = shape_goal(solver, (45.0, 30.0, 0.0, 0.1)).to_document()
    assert doc['profile'] == 'paper_sim'  # the name alone does not say which robot
    robot = robot_from_document(doc)
    assert robot.n_bodies == solver.model.n_bodies
    _assert_within(check_document(doc, from_reference=overrides['n_bodies'] < 6))
    with pytest.raises(ValueError):
        robot_from_document(doc, profile='paper_sim')  # an explicit mismatching profile


# hedra_ik documents bends in (0, ~1e-4] rad as a known near-degenerate band of its QP
# (SOLVER_ERROR/INFEASIBLE there); like its own property tests, draw straight shapes or
# bends of at least 1e-3 rad (0.057 deg).
@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(bend=st.one_of(st.just(0.0), st.floats(math.degrees(1e-3), 90.0)),
       direction=st.floats(0.0, 360.0),
       twist=st.floats(-30.0, 30.0), contraction=st.floats(0.0, 0.3))
def test_random_goals_hold_with_the_ik_tensions(paper_solver, paper_sim, bend, direction,
                                                twist, contraction):
    """Random reachable goals: the physics holds the pose with the IK's very tensions."""
    doc = shape_goal(paper_solver, (bend, direction, twist, contraction)).to_document()
    assert doc['status']['code'] == 'OK'
    report = check_document(doc, sim=paper_sim)
    _assert_within(report)
    assert report['lowest_natural_frequency_rad_s'] > 0.0  # a stable equilibrium
    tensions = paper_sim.cable_tensions()
    for name, tension in doc['solution']['tensions'].items():
        assert tensions[name] == pytest.approx(tension, rel=1e-6, abs=1e-6)
