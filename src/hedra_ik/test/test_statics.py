"""Inverse statics: equilibrium, bounds, clustering, symmetry, reduction vs full model."""

import math

from conftest import assert_solution_ok, check_document_equilibrium
import numpy as np
import pytest
from qpsolvers import solve_qp

from hedra_ik.kinematics import shape_configuration
from hedra_ik.solver import IKSolver
from hedra_ik.statics import full_equations


@pytest.mark.parametrize('bend_deg, phi_deg, twist_deg, c', [
    (0, 0, 0, 0), (30, 0, 0, 0), (60, 45, 10, 0.1), (85, -100, -25, 0.25)])
def test_shapes_solve(paper, proto, bend_deg, phi_deg, twist_deg, c):
    for solver in (paper, proto):
        res = solver.solve_shape(math.radians(bend_deg), math.radians(phi_deg),
                                 math.radians(twist_deg), c)
        assert_solution_ok(res, res.goal_position)


def test_reference_tensions_three_fold(paper):
    t = paper.reference.statics.tensions.reshape(5, 9)
    assert np.allclose(t[:, :3], t[:, :1], rtol=1e-9)
    assert np.allclose(t[:, 3:], t[:, 3:4], rtol=1e-9)
    # pretension: the rim cables sit at q_min, the saddles carry the weight
    assert np.allclose(paper.reference.statics.q.reshape(5, 9)[:, 3:], 500.0)


def _rotate_names(model, steps):
    """Cable index permutation for a rotation of the robot by steps * 120 deg about z."""
    perm = []
    for c in model.cables:
        k, short = c.name.split('_')
        kind, i = short[0], int(short[1])
        if kind == 's':
            j = (i + steps) % 3
        else:
            j = (i + 2 * steps) % 6
        perm.append(model.cable_index[f'{k}_{kind}{j}'])
    return np.array(perm)


@pytest.mark.parametrize('name', ['paper_sim', 'prototype'])
def test_three_fold_symmetry_of_tensions(paper, proto, name):
    solver = paper if name == 'paper_sim' else proto
    model = solver.model
    base = solver.solve_shape(math.radians(40), math.radians(20), math.radians(5), 0.05)
    rotated = solver.solve_shape(math.radians(40), math.radians(140), math.radians(5), 0.05)
    assert base.success and rotated.success
    # theta_j = (0, 120, -120) deg is measured clockwise from +y, so turning the robot by
    # +120 deg about z sends node 1 -> 3 -> 2 -> 1: cable i of the base goal is perm[i].
    perm = _rotate_names(model, -1)
    assert np.allclose(rotated.statics.tensions[perm], base.statics.tensions,
                       rtol=1e-6, atol=1e-6)


def test_independent_equilibrium_from_document(paper, proto):
    for solver in (paper, proto):
        res = solver.solve_shape(math.radians(55), math.radians(-70), math.radians(12), 0.15)
        force, moment = check_document_equilibrium(res.to_document())
        assert force < 1e-6 and moment < 1e-6


def test_independent_check_detects_wrong_rest_length(paper):
    res = paper.solve_shape(math.radians(30), 0.0)
    doc = res.to_document()
    doc['solution']['rest_lengths']['j2_v3'] -= 1e-4
    force, _ = check_document_equilibrium(doc)
    assert force > 0.5


def test_reduced_equations_match_full_node_model(proto):
    """Bars as free unknowns in the node equations give the same cable solution."""
    model = proto.model
    config = shape_configuration(model, math.radians(50), 0.7, math.radians(8), 0.1)
    reduced = proto.statics.solve(config)
    assert reduced.ok
    amat, p, m = full_equations(model, config)
    prob = proto.statics.problem(config)
    n_bar = amat.shape[1] - m
    hdiag = np.concatenate([prob.h_diag, np.zeros(n_bar)])
    # scale to H ~ 1 for the reference solver
    scale = np.concatenate([1.0 / np.sqrt(prob.h_diag), np.full(n_bar, 1000.0)])
    clus = prob.a_eq[prob.n_equilibrium:]
    a_eq = np.vstack([amat, np.hstack([clus, np.zeros((len(clus), n_bar))])]) * scale
    b_eq = np.concatenate([p, np.zeros(len(clus))])
    lb = np.concatenate([prob.lower, np.full(n_bar, -1e9)]) / scale
    ub = np.concatenate([prob.upper, np.full(n_bar, 1e9)]) / scale
    x = solve_qp(np.diag(hdiag * scale ** 2) + 1e-12 * np.eye(len(scale)), np.zeros(len(scale)),
                 A=a_eq, b=b_eq, lb=lb, ub=ub, solver='proxqp', eps_abs=1e-10)
    q_full = (x * scale)[:m]
    assert np.allclose(q_full, reduced.q, rtol=1e-5, atol=1e-3)
    # and the bar force densities recovered from the reduction solve the node equations
    q_all = np.concatenate([reduced.q, reduced.bar_q.reshape(-1)])
    assert np.abs(amat @ q_all - p).max() <= 1e-9


def test_max_tension_bound():
    solver = IKSolver('paper_sim', {'max_tension': 440.0})
    res = solver.solve_shape(math.radians(5), 0.0)
    assert_solution_ok(res)
    assert res.statics.tensions.max() <= 440.0 + 1e-9
    # the base saddles carry about 423 N upright: a 300 N limit leaves no equilibrium
    with pytest.raises(RuntimeError, match='no taut equilibrium'):
        IKSolver('paper_sim', {'max_tension': 300.0})


def test_l0_min_bound():
    solver = IKSolver('paper_sim', {'l0_min': 0.05})
    res = solver.solve_shape(math.radians(45), 1.0)
    assert_solution_ok(res)
    assert min(res.rest_lengths.values()) >= 0.05 - 1e-12


def test_infeasible_has_reason():
    solver = IKSolver('paper_sim', {'max_tension': 440.0})
    res = solver.solve_shape(math.radians(60), 0.0)
    assert res.code == 'INFEASIBLE', res.message
    assert 'taut' in res.message and 'tension <= 440 N' in res.message
    doc = res.to_document()
    assert doc['solution'] is None and doc['status']['success'] is False
    # the next goal after a failure is solved again (warm start recovers)
    assert_solution_ok(solver.solve_shape(math.radians(5), 0.0))


def test_dual_newton_and_active_set_match_proxsuite_every_goal():
    """Dual Newton, the KKT-certified active-set path and proxsuite agree on a stream."""
    dual = IKSolver('prototype')
    active = IKSolver('prototype', dual=False)
    plain = IKSolver('prototype', dual=False, reuse_active_set=False)
    methods = {'dual': set(), 'active': set()}
    for i in range(40):
        t = 2 * math.pi * i / 40
        shape = (math.radians(35 + 25 * math.sin(3 * t)), 2 * t,
                 math.radians(15) * math.cos(5 * t), 0.1 + 0.1 * math.sin(t))
        a, b, c = (s.solve_shape(*shape) for s in (dual, active, plain))
        for res in (a, b, c):
            assert_solution_ok(res)
        methods['dual'].add(a.statics.extra['method'])
        methods['active'].add(b.statics.extra['method'])
        assert c.statics.extra['method'].startswith('proxsuite')
        assert np.allclose(a.statics.tensions, c.statics.tensions, rtol=1e-6, atol=1e-6)
        assert np.allclose(b.statics.tensions, c.statics.tensions, rtol=1e-6, atol=1e-6)
    assert 'dual-newton' in methods['dual'] and 'active-set' in methods['active']


def test_sparse_path_matches_dense_for_large_models():
    solver = IKSolver('paper_sim', {'n_bodies': 20})
    assert solver.statics.sparse
    config = shape_configuration(solver.model, math.radians(70), 0.4, math.radians(20), 0.1)
    prob = solver.statics.problem(config)
    solver.statics.sparse = False
    dense = solver.statics.problem(config)
    solver.statics.sparse = True
    assert prob.a_sparse is not None and dense.a_sparse is None
    assert np.array_equal(prob.a_eq, dense.a_eq) and np.array_equal(prob.b_eq, dense.b_eq)
    res = solver.solve_shape(math.radians(70), 0.4, math.radians(20), 0.1)
    assert_solution_ok(res, res.goal_position)
    force, moment = check_document_equilibrium(res.to_document())
    assert force < 1e-6 and moment < 1e-6
