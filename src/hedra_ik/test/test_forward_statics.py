"""Forward statics: derivatives, round trips from force-density solutions, failures."""

import math

import numpy as np
import pytest

from hedra_ik.forward_statics import (DIVERGED, exp_so3, ForwardStatics, ForwardStaticsError,
                                      INVALID_INPUT, MAX_ITERATIONS, solution_rest_lengths,
                                      UNSTABLE)
from hedra_ik.solver import IKSolver


def _perturbed(config, seed, move=2e-3, turn=0.03):
    rng = np.random.default_rng(seed)
    rot, pos = config.rotations.copy(), config.positions.copy()
    pos[1:] += rng.normal(0.0, move, pos[1:].shape)
    rot[1:] = exp_so3(rng.normal(0.0, turn, (len(rot) - 1, 3))) @ rot[1:]
    return rot, pos


def _round_trip(solver, result, seed):
    assert result.code == 'OK', result.message
    fs = ForwardStatics(solver.model)
    doc = result.to_document()['solution']
    eq = fs.solve(doc['rest_lengths'], doc['actuator_rest_lengths'],
                  _perturbed(result.config, seed))
    assert eq.ok and eq.min_eigenvalue > 0.0
    assert eq.max_force <= 1e-9 and eq.max_moment <= 1e-10
    assert np.abs(eq.positions - result.config.positions).max() <= 1e-6
    # orientation: node positions agree too (rotation error times body size)
    nodes_fs = solver.model.node_positions(eq.rotations, eq.positions)
    nodes_ik = solver.model.node_positions(result.config.rotations, result.config.positions)
    assert np.abs(nodes_fs - nodes_ik).max() <= 1e-6
    assert np.linalg.norm(eq.ee_position - result.config.ee_position) <= 1e-6
    # tensions of the equilibrium are the QP's
    assert np.allclose(eq.tensions, result.statics.tensions, rtol=1e-5, atol=1e-6)
    rest = solution_rest_lengths(solver.model, result.statics.rest_lengths,
                                 result.statics.actuator_rest_lengths, eq)
    assert np.allclose(rest, result.statics.rest_lengths, atol=1e-9)
    return eq


@pytest.mark.parametrize('shape', [(0.0, 0.0, 0.0, 0.0), (math.radians(40), 0.3, 0.0, 0.1),
                                   (math.radians(70), 2.5, math.radians(20), 0.0)])
def test_round_trip_paper_sim(paper, shape):
    _round_trip(paper, paper.solve_shape(*shape), seed=1)


@pytest.mark.parametrize('shape', [(0.0, 0.0, 0.0, 0.0), (math.radians(30), 0.0, 0.0, 0.0),
                                   (math.radians(25), 2.0, 0.0, 0.15)])
def test_round_trip_prototype(proto, shape):
    _round_trip(proto, proto.solve_shape(*shape), seed=2)


def test_gradient_and_hessian_match_finite_differences(proto):
    """Analytic gradient and exact Hessian against central differences of V and of g."""
    fs = ForwardStatics(proto.model)
    res = proto.solve_shape(math.radians(35), 1.0, 0.0, 0.05)
    l0, act = fs.rest_vectors(res.statics.rest_lengths, res.statics.actuator_rest_lengths)
    # one passive cable slack at this start: the switch must be handled
    l0[0] += 0.01
    rot, pos = _perturbed(res.config, 3)
    ev = fs.evaluate(rot, pos, l0, act)
    assert ev.tensions[0] == 0.0
    eps = 1e-6
    grad = np.zeros(fs.dof)
    hess = np.zeros((fs.dof, fs.dof))
    for i in range(fs.dof):
        step = np.zeros(fs.dof)
        step[i] = eps
        plus = fs.evaluate(*fs._apply(rot, pos, step), l0, act)
        minus = fs.evaluate(*fs._apply(rot, pos, -step), l0, act)
        grad[i] = (plus.energy - minus.energy) / (2 * eps)
        hess[:, i] = (plus.gradient - minus.gradient) / (2 * eps)
    scale = np.abs(ev.gradient).max()
    assert np.abs(grad - ev.gradient).max() <= 1e-6 * scale
    # the gradient is taken in the re-linearised frame: compare the symmetric part
    assert np.abs(0.5 * (hess + hess.T) - ev.hessian).max() <= 1e-6 * np.abs(ev.hessian).max()


def test_slack_actuator_contributes_nothing(proto):
    fs = ForwardStatics(proto.model)
    l0, _ = fs.rest_vectors(None, [0.3, 0.3, 0.3])
    ref = proto.reference.config
    ev = fs.evaluate(ref.rotations, ref.positions, l0, np.array([5.0, 5.0, 5.0]))
    assert np.all(ev.actuator_tensions == 0.0)
    route = [i for a in proto.model.actuators for i in a.route_index]
    assert np.all(ev.tensions[route] == 0.0)
    dx = fs.rest_length_jacobian(_fake_equilibrium(ev))
    assert np.all(dx == 0.0)


def _fake_equilibrium(ev):
    class _Eq:
        actuator_tensions = ev.actuator_tensions
        actuator_jacobian = ev.actuator_jacobian
        hessian = ev.hessian
        chol = None  # not factorised: rest_length_jacobian solves with the Hessian
    return _Eq()


def test_implicit_jacobian_matches_finite_differences(proto):
    fs = ForwardStatics(proto.model)
    res = proto.solve_shape(math.radians(30), 0.5)
    act = res.statics.actuator_rest_lengths
    eq = fs.solve(None, act, res.config)
    jac = eq.ee_jacobian(proto.model.h) @ fs.rest_length_jacobian(eq)
    eps = 1e-6
    for a in range(3):
        d = np.zeros(3)
        d[a] = eps
        plus = fs.solve(None, act + d, eq)
        minus = fs.solve(None, act - d, eq)
        fd = (plus.ee_position - minus.ee_position) / (2 * eps)
        assert np.allclose(fd, jac[:3, a], rtol=1e-4, atol=1e-6)


def test_divergence_is_an_error(proto):
    """Every cable far too long: nothing holds the bodies, the energy has no minimum."""
    fs = ForwardStatics(proto.model)
    rest = {name: 10.0 for name in proto.model.cable_names}
    with pytest.raises(ForwardStaticsError) as info:
        fs.solve(rest, [10.0, 10.0, 10.0], proto.reference.config)
    assert info.value.code == DIVERGED


def test_iteration_cap_is_an_error(proto):
    fs = ForwardStatics(proto.model, max_iter=1)
    res = proto.solve_shape(math.radians(30), 0.0)
    with pytest.raises(ForwardStaticsError) as info:
        fs.solve(None, res.statics.actuator_rest_lengths, proto.reference.config)
    assert info.value.code == MAX_ITERATIONS
    assert info.value.result.max_force > fs.force_tol


def test_unstable_equilibrium_is_an_error():
    """
    Topology six with clustered axial cables (the spec: no stable equilibrium).

    The straight force-density solution is an equilibrium, but S-shaped bends meet no
    resistance and the payload makes them run away: the reduced Hessian is indefinite.
    """
    solver = IKSolver('prototype', overrides={'topology': 'six', 'module_twist': 0.0})
    ref = solver.reference
    fs = ForwardStatics(solver.model)
    with pytest.raises(ForwardStaticsError) as info:
        fs.solve(ref.statics.rest_lengths, ref.statics.actuator_rest_lengths, ref.config)
    assert info.value.code == UNSTABLE
    assert info.value.result.min_eigenvalue < 0.0
    assert info.value.result.max_force <= fs.force_tol


def test_invalid_inputs(proto):
    fs = ForwardStatics(proto.model)
    for act in ([0.2, float('nan'), 0.2], [0.2, -0.1, 0.2], [0.2, 0.2]):
        with pytest.raises(ForwardStaticsError) as info:
            fs.solve(None, act)
        assert info.value.code == INVALID_INPUT
    with pytest.raises(ForwardStaticsError) as info:
        fs.solve({'nope': 0.1}, [0.28, 0.28, 0.28])
    assert info.value.code == INVALID_INPUT


def test_first_order_prediction_is_a_closer_start(proto):
    fs = ForwardStatics(proto.model)
    act = proto.reference.statics.actuator_rest_lengths
    old = fs.solve(None, act, proto.reference.config)
    new_act = act + np.array([-0.003, 0.001, 0.0015])
    new = fs.solve(None, new_act, old)
    rot, pos = fs.predict(old, act, new_act)
    assert np.abs(pos - new.positions).max() < 0.1 * np.abs(old.positions - new.positions).max()
    assert fs.solve(None, new_act, (rot, pos)).iterations < new.iterations


@pytest.mark.parametrize('bend_deg', [45.0, 90.0])
def test_cold_start_from_upright_finds_a_far_bend(paper, bend_deg):
    """The force-density rest lengths of a large bend, solved from the upright pose."""
    result = paper.solve_shape(math.radians(bend_deg), 0.4, 0.0, 0.1)
    doc = result.to_document()['solution']
    eq = ForwardStatics(paper.model).solve(doc['rest_lengths'], doc['actuator_rest_lengths'],
                                           paper.reference.config)
    assert np.abs(eq.positions - result.config.positions).max() <= 1e-6


def slackening_ramp(spacing):
    """
    Return the solver and (passive, actuators, equilibrium) along the prototype's ramp.

    The three actuators lengthened together from upright, ``spacing`` apart, then in 10 um
    steps up to where no stable equilibrium is left (slack).
    """
    from hedra_ik.ik_interface import solver_for
    uik = solver_for('prototype')
    fs, passive = uik.fs, uik.passive_l0
    eq, l0 = uik.reference_eq, uik.reference_l0.copy()
    targets = list(np.arange(0.3000, 0.3122, spacing)) + list(np.arange(0.3122, 0.3125, 1e-5))
    items = []
    for value in targets:
        new = np.full(3, value)
        try:
            eq = fs.solve_vectors(passive, new, fs.predict(eq, l0, new))
        except ForwardStaticsError:
            break  # slack: no stable equilibrium any more
        l0 = new
        items.append((passive, l0, eq))
    return fs, items


def test_quick_nudge_test_agrees_with_the_full_one():
    """
    The chord-step return of the nudge test answers as the full Newton return does.

    Lengthening the prototype's three actuators together from upright slackens them; near
    slack the equilibria stop holding under the 0.1 mm nudge (a nudge slackens an
    actuator): both tests must call the same equilibria held and toppled.
    """
    fs, items = slackening_ramp(0.0004)
    answers = []
    for passive, l0, eq in items:
        value = l0[0]
        quick = fs.holds_under_perturbation(passive, l0, eq, 1e-4)
        full = fs.holds_under_perturbation(passive, l0, eq, 1e-4, quick=False)
        answers.append((value, quick, full))
    assert all(quick == full for _, quick, full in answers), answers
    assert any(quick for _, quick, _ in answers) and not all(quick for _, quick, _ in answers)


def test_batched_nudge_test_answers_as_the_single_full_one():
    """
    ``holds_under_perturbation_many`` calls the same equilibria held and toppled.

    The slackening ramp of the test above, every equilibrium in one batch: its answers
    must be the full Newton test's one by one, toppled ones included (a batch that
    accepted whatever a neighbour accepted, or skipped the returns, would fail here).
    """
    fs, items = slackening_ramp(0.0008)
    full = [fs.holds_under_perturbation(p, a, e, 1e-4, quick=False) for p, a, e in items]
    assert any(full) and not all(full)
    assert fs.holds_under_perturbation_many(items, 1e-4) == full
    # in any order, alone or in pairs: each answer is its own equilibrium's
    assert fs.holds_under_perturbation_many(items[::-1], 1e-4) == full[::-1]
    for k in range(len(items) - 1):
        assert fs.holds_under_perturbation_many(items[k:k + 2], 1e-4) == full[k:k + 2]
    assert fs.holds_under_perturbation_many([], 1e-4) == []


def test_chord_steps_end_on_the_newton_equilibrium(proto):
    """
    Chord steps that finish a solve end where Newton steps alone do.

    Warm starts of growing error for a bend: the same equilibrium (poses within 1e-9 m),
    within the tolerances, with the Hessian and its factor of the solution itself (not of
    the iterate whose factor the chord steps used).
    """
    fs = ForwardStatics(proto.model)
    newton_only = ForwardStatics(proto.model, chord_steps=False)
    act = proto.reference.statics.actuator_rest_lengths
    l0, act = fs.rest_vectors(None, act)
    eq = fs.solve_vectors(l0, act, proto.reference.config)
    bent = act + np.array([-0.003, 0.001, 0.0015])
    rng = np.random.default_rng(7)
    chords = 0
    for error in (0.0, 1e-6, 1e-5, 1e-4):
        rot, pos = fs.predict(eq, act, bent)
        start = fs.displace(type('Pose', (), {'rotations': rot, 'positions': pos}),
                            error * rng.standard_normal(fs.dof))
        fast = fs.solve_vectors(l0, bent, start)
        newton = newton_only.solve_vectors(l0, bent, start)
        assert newton.extra['chord_steps'] == 0
        chords += fast.extra['chord_steps']
        assert np.abs(fast.positions - newton.positions).max() <= 1e-9
        assert fast.max_force <= fs.force_tol and fast.max_moment <= fs.moment_tol
        again = fs.evaluate(fast.rotations, fast.positions, l0, bent)
        assert np.array_equal(again.hessian, fast.hessian)
        upper = np.triu(fast.chol)  # LAPACK leaves the other triangle as it was
        assert np.allclose(upper.T @ upper, fast.hessian, rtol=0.0,
                           atol=1e-9 * np.abs(fast.hessian).max())
    assert chords > 0  # the chord steps were taken


def test_batched_gradients_are_the_single_ones():
    """``gradients`` (several poses at once) gives ``evaluate``'s gradient for each."""
    from hedra_ik.ik_interface import solver_for
    uik = solver_for('prototype')
    fs, eq = uik.fs, uik.reference_eq
    # a0 slack in every pose, a2 in some, 10-14 passive cables slack: the switches count
    act = uik.reference_l0 + np.array([0.01, -0.02, 0.004])
    poses = [_perturbed(eq, seed) for seed in range(4)]
    rot = np.array([r for r, _ in poses])
    pos = np.array([p for _, p in poses])
    batch = fs.gradients(rot, pos, uik.passive_l0, act)
    for k, (r, p) in enumerate(poses):
        one = fs.evaluate(r, p, uik.passive_l0, act, hessian=False).gradient
        assert np.allclose(batch[k], one, rtol=0.0, atol=1e-12 * np.abs(one).max())
