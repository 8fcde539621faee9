"""Geometry, numbering and profile validation against the spec."""

import math

import numpy as np
import pytest

from hedra_ik.kinematics import shape_configuration
from hedra_ik.model import RobotModel
from hedra_ik.profiles import load_profile


def test_local_nodes_match_spec():
    model = RobotModel.from_profile('paper_sim')
    r, h = 0.1, 0.15
    expected = [[0, 0, 0], [0, r, h],
                [r * math.sin(2 * math.pi / 3), r * math.cos(2 * math.pi / 3), h],
                [-r * math.sin(2 * math.pi / 3), r * math.cos(2 * math.pi / 3), h]]
    assert np.allclose(model.nodes_local, expected, atol=1e-15)
    assert model.bars[:6] == [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    assert model.bars[6] == (4, 5)


def test_cable_order_and_names_nine():
    model = RobotModel.from_profile('paper_sim')
    assert model.n_cables == 45
    names = ['s0', 's1', 's2', 'v0', 'v1', 'v2', 'v3', 'v4', 'v5']
    ends = [(1, 0), (2, 0), (3, 0), (1, 1), (1, 2), (2, 2), (2, 3), (3, 3), (3, 1)]
    for k in range(5):
        for i in range(9):
            c = model.cables[9 * k + i]
            assert c.name == f'j{k}_{names[i]}'
            assert c.a == (k, ends[i][0]) and c.b == (k + 1, ends[i][1])
            assert c.kind == ('saddle' if i < 3 else 'rim')
            assert c.stiffness == (500000.0 if i < 3 else 10000.0)


def test_cable_order_six():
    model = RobotModel.from_profile('paper_sim', {'topology': 'six', 'module_twist': 0.0})
    assert [c.name for c in model.cables[6:12]] == [
        'j1_s0', 'j1_s1', 'j1_s2', 'j1_a0', 'j1_a1', 'j1_a2']
    assert model.cables[9].a == (1, 1) and model.cables[9].b == (2, 1)
    assert model.cables[9].kind == 'axial'


@pytest.mark.parametrize('name, height', [('paper_sim', 0.75), ('prototype', 0.2574)])
def test_reference_ee_height(name, height):
    model = RobotModel.from_profile(name)
    config = shape_configuration(model, 0.0, 0.0)
    assert np.allclose(config.ee_position, [0, 0, height], atol=1e-12)
    assert np.allclose(config.ee_rotation, np.eye(3), atol=1e-12)
    # body k's pose in the reference configuration: translate(0,0,k rho h), Rz(k tau)
    for k in range(model.n_bodies):
        assert np.allclose(config.positions[k], [0, 0, k * 0.8 * model.h])
        c, s = math.cos(k * math.pi / 3), math.sin(k * math.pi / 3)
        assert np.allclose(config.rotations[k], [[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_nine_flanks_lower_vertex_symmetrically():
    model = RobotModel.from_profile('paper_sim')
    config = shape_configuration(model, 0.0, 0.0)
    nodes = model.node_positions(config.rotations, config.positions)
    lengths = [np.linalg.norm(nodes[a] - nodes[b]) for a, b in model.cable_nodes[3:9]]
    assert np.allclose(lengths, lengths[0])


def test_actuators():
    sim = RobotModel.from_profile('paper_sim')
    assert sim.actuator_names == sim.cable_names
    assert not sim.passive.any()
    proto = RobotModel.from_profile('prototype')
    assert proto.actuator_names == ['a0', 'a1', 'a2']
    a1 = proto.actuators[1]
    assert a1.route == ('j0_v2', 'j1_v2', 'j2_v2', 'j3_v2', 'j4_v2')
    assert math.isclose(a1.stiffness, 10000.0 / 5)
    assert proto.passive.sum() == 45 - 15


def test_loads():
    model = RobotModel.from_profile('prototype')
    total = model.node_loads.sum(axis=0)
    assert np.allclose(total, [0, 0, -9.81 * (6 * 0.014 + 0.54)])
    assert np.allclose(model.node_loads[20], [0, 0, -9.81 * 0.014 / 4])
    assert np.allclose(model.node_loads[21], [0, 0, -9.81 * (0.014 / 4 + 0.18)])


@pytest.mark.parametrize('overrides, field', [
    ({'r': -1}, 'profile.r'),
    ({'h': 0.0}, 'profile.h'),
    ({'n_bodies': 1}, 'profile.n_bodies'),
    ({'n_bodies': 2.5}, 'profile.n_bodies'),
    ({'k_rim': float('nan')}, 'profile.k_rim'),
    ({'topology': 'eight'}, 'profile.topology'),
    ({'module_twist': 0.0}, 'profile.module_twist'),
    ({'limits.max_bend': -0.1}, 'profile.limits.max_bend'),
    ({'q_min': 'x'}, 'profile.q_min'),
    ({'gravity': [0, 0]}, 'profile.gravity'),
    ({'actuation': 'magic'}, 'profile.actuation'),
])
def test_bad_profile_names_field(overrides, field):
    with pytest.raises(ValueError) as err:
        load_profile('paper_sim', overrides)
    assert str(err.value).startswith(field + ':'), str(err.value)


def test_yaml_profile(tmp_path):
    path = tmp_path / 'mine.yaml'
    path.write_text('ik_node:\n  ros__parameters:\n    base: prototype\n    n_bodies: 4\n'
                    '    limits.max_bend: 1.0\n')
    prof = load_profile(str(path))
    assert prof['n_bodies'] == 4 and prof['r'] == pytest.approx(0.07 / math.sqrt(3))
    assert prof['limits']['max_bend'] == 1.0 and prof['name'] == 'mine'
    with pytest.raises(ValueError, match='profile: unknown'):
        load_profile('no_such_profile')


def test_model_document_section(proto):
    doc = proto.model.to_dict()
    assert doc['bodies'][0]['fixed'] and not doc['bodies'][1]['fixed']
    assert doc['payload'] == {'body': 'b5', 'mass': 0.54}
    assert doc['ee']['position_local'] == [0.0, 0.0, 0.05148]
    passive = [c for c in doc['cables'] if 'as_built_rest_length' in c]
    assert len(passive) == 30 and 'j0_v0' not in {c['name'] for c in passive}
    ref = proto.reference.rest_lengths
    assert all(c['as_built_rest_length'] == ref[c['name']] for c in passive)
