"""Shared fixtures and helpers for the hedra_ik tests."""

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..'))

from hedra_ik.solver import IKSolver  # noqa: E402


@pytest.fixture(scope='session')
def paper():
    """Return a shared paper_sim solver."""
    return IKSolver('paper_sim')


@pytest.fixture(scope='session')
def proto():
    """Return a shared prototype solver."""
    return IKSolver('prototype')


def quat_matrix(quat):
    """Rotation matrix of [x, y, z, w], written independently of the package."""
    x, y, z, w = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])


def check_document_equilibrium(doc):
    """
    Net force and moment on every free body from a solution document alone.

    Uses only the published rest lengths, body poses and the model section: cable force
    ``K (l - l0)`` (tension only) along the cable at its attachment nodes, gravity split
    over the nodes, the payload over the top body's nodes 1..3. Returns the largest
    |force| (N) and |moment| (N m) over the free bodies.
    """
    model = doc['model']
    sol = doc['solution']
    gravity = np.array(model['gravity'])
    poses = {p['name']: p for p in sol['body_poses']}
    bodies = {b['name']: b for b in model['bodies']}

    def node(body, j):
        pose = poses[body]
        local = np.array(bodies[body]['nodes_local'][j])
        return quat_matrix(pose['orientation_xyzw']) @ local + np.array(pose['position'])

    force = {name: np.zeros(3) for name in bodies}
    moment = {name: np.zeros(3) for name in bodies}

    def apply(body, point, f):
        force[body] += f
        moment[body] += np.cross(point - np.array(poses[body]['position']), f)

    for name, body in bodies.items():
        for j in range(4):
            apply(name, node(name, j), gravity * body['mass'] / 4.0)
    top = model['payload']['body']
    for j in (1, 2, 3):
        apply(top, node(top, j), gravity * model['payload']['mass'] / 3.0)
    for cable in model['cables']:
        pa, pb = node(*cable['a']), node(*cable['b'])
        length = np.linalg.norm(pb - pa)
        l0 = sol['rest_lengths'][cable['name']]
        tension = max(0.0, cable['stiffness'] * (length - l0))
        unit = (pb - pa) / length
        apply(cable['a'][0], pa, tension * unit)
        apply(cable['b'][0], pb, -tension * unit)
    free = [b['name'] for b in model['bodies'] if not b['fixed']]
    return (max(np.linalg.norm(force[b]) for b in free),
            max(np.linalg.norm(moment[b]) for b in free))


def assert_solution_ok(result, goal_position=None):
    """Check every property the issue asks of a solved goal."""
    model = result.model
    st = result.statics
    assert result.code == 'OK', result.message
    assert result.residual <= 1e-9
    assert np.all(st.q >= model.q_min - 1e-9)
    rest = np.array([result.rest_lengths[n] for n in model.cable_names])
    assert np.all(rest > 0)
    assert np.all(rest >= model.l0_min - 1e-12)
    assert np.all(rest < st.lengths)  # taut
    if model.max_tension > 0:
        assert np.all(st.tensions <= model.max_tension + 1e-9)
    for act in model.actuators:
        seg = st.tensions[list(act.route_index)]
        assert np.allclose(seg, seg[0], rtol=0, atol=1e-9 * max(1.0, abs(seg[0])))
        l0 = st.lengths[list(act.route_index)].sum() - seg[0] / act.stiffness
        assert math.isclose(result.actuator_rest_lengths[act.name], l0, abs_tol=1e-12)
    if goal_position is not None:
        assert np.linalg.norm(result.config.ee_position - np.asarray(goal_position)) <= 1e-6
