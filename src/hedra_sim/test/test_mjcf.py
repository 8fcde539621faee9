"""The generated MuJoCo model against the spec and the IK's RobotModel."""

import math

from hedra_ik.kinematics import shape_configuration
from hedra_ik.model import RobotModel
from hedra_sim.mjcf import body_inertial, estimate_timestep, HedraSim, tendon_layout
import mujoco
import numpy as np
import pytest


@pytest.fixture(scope='module', params=['paper_sim', 'prototype'])
def sim(request):
    """Return a simulation of each built-in profile."""
    return HedraSim(RobotModel.from_profile(request.param))


def test_bodies_sites_and_no_contacts(sim):
    robot = sim.robot
    model = sim.model
    assert model.nbody == robot.n_bodies + 1  # + world
    assert model.njnt == robot.n_bodies - 1
    assert all(model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE for j in range(model.njnt))
    assert model.body_jntnum[sim.body_id[0]] == 0  # base welded to the world
    assert model.nsite == 4 * robot.n_bodies + 1
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
    assert np.allclose(model.opt.gravity, robot.gravity)


def test_masses_and_centres_exact(sim):
    robot = sim.robot
    model = sim.model
    top = robot.n_bodies - 1
    for k in range(1, robot.n_bodies):
        b = sim.body_id[k]
        payload = robot.payload_mass if k == top else 0.0
        assert math.isclose(model.body_mass[b], robot.body_mass + payload, rel_tol=1e-12)
        # Point masses: m/4 at the apex and (m/4 + payload/3) at each top node.
        z = (3 * (robot.body_mass / 4 + payload / 3) * robot.h) / (robot.body_mass + payload)
        assert np.allclose(model.body_ipos[b], [0.0, 0.0, z], atol=1e-12)
    # Inertia about the body origin from the spec's point masses, independently summed.
    k = top
    masses = [robot.body_mass / 4] + [robot.body_mass / 4 + robot.payload_mass / 3] * 3
    about_origin = sum(m * (np.dot(p, p) * np.eye(3) - np.outer(p, p))
                       for m, p in zip(masses, robot.nodes_local))
    mass, com, inertia = body_inertial(robot, k)
    shifted = inertia + mass * (np.dot(com, com) * np.eye(3) - np.outer(com, com))
    assert np.allclose(shifted, about_origin, atol=1e-15)
    # MuJoCo's principal inertia equals the eigenvalues of ours.
    assert np.allclose(np.sort(model.body_inertia[sim.body_id[k]]),
                       np.sort(np.linalg.eigvalsh(inertia)), rtol=1e-9)


def test_reference_pose_and_end_effector(sim):
    robot = sim.robot
    sim.set_reference_pose()
    ref = shape_configuration(robot, 0.0, 0.0)
    pos, rot = sim.body_poses()
    assert np.allclose(pos, ref.positions, atol=1e-12)
    assert np.allclose(rot, ref.rotations, atol=1e-12)
    ee_pos, ee_rot = sim.ee_pose()
    height = {'paper_sim': 0.75, 'prototype': 0.2574}[robot.name]
    assert math.isclose(ee_pos[2], height, abs_tol=1e-4)
    assert np.allclose(ee_pos[:2], 0.0, atol=1e-12)
    assert np.allclose(ee_rot, np.eye(3), atol=1e-12)
    # Node sites sit where the IK puts the nodes.
    nodes = robot.node_positions(ref.rotations, ref.positions)
    for k in range(robot.n_bodies):
        for j in range(4):
            sid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, f'b{k}n{j}')
            assert np.allclose(sim.data.site_xpos[sid], nodes[4 * k + j], atol=1e-12)


def test_bent_pose_round_trip(sim):
    config = shape_configuration(sim.robot, math.radians(70.0), math.radians(40.0),
                                 math.radians(20.0), 0.2)
    sim.set_body_poses(config.positions, config.rotations)
    pos, rot = sim.body_poses()
    assert np.allclose(pos, config.positions, atol=1e-12)
    assert np.allclose(rot, config.rotations, atol=1e-12)
    ee_pos, ee_rot = sim.ee_pose()
    assert np.allclose(ee_pos, config.ee_position, atol=1e-12)
    assert np.allclose(ee_rot, config.ee_rotation, atol=1e-12)


def test_tendons_follow_cables_and_actuators(sim):
    robot = sim.robot
    layout = tendon_layout(robot)
    clustered = [a for a in robot.actuators if len(a.route) > 1]
    n_in_routes = sum(len(a.route) for a in clustered)
    assert len(layout) == robot.n_cables - n_in_routes + len(clustered)
    assert sim.model.ntendon == len(layout)
    config = shape_configuration(robot, math.radians(50.0), math.radians(100.0))
    sim.set_body_poses(config.positions, config.rotations)
    nodes = robot.node_positions(config.rotations, config.positions)
    cable_len = {c.name: float(np.linalg.norm(nodes[4 * c.a[0] + c.a[1]]
                                              - nodes[4 * c.b[0] + c.b[1]]))
                 for c in robot.cables}
    lengths = sim.tendon_lengths()
    for act in robot.actuators:
        expected = sum(cable_len[n] for n in act.route)
        assert math.isclose(lengths[act.name], expected, abs_tol=1e-12)
        assert math.isclose(sim.model.tendon_stiffness[sim.tendon_id[act.name]],
                            act.stiffness, rel_tol=1e-12)
    for cable in robot.cables:
        if robot.passive[cable.index]:
            assert math.isclose(lengths[cable.name], cable_len[cable.name], abs_tol=1e-12)


def test_tension_only_spring(sim):
    """Slack tendons push nothing; a taut one pulls K (l - l0) along its Jacobian."""
    sim.set_reference_pose()
    lengths = sim.tendon_lengths()
    for name, length in lengths.items():
        sim.set_tendon_rest_length(name, length * 1.01)
    sim.set_body_damping([0.0] * (sim.n_bodies - 1), [0.0] * (sim.n_bodies - 1))
    mujoco.mj_forward(sim.model, sim.data)
    assert np.allclose(sim.data.qfrc_passive, 0.0, atol=1e-12)
    assert all(f == 0.0 for f in sim.tendon_tensions().values())
    name = sim.tendon_names[-1]
    i = sim.tendon_id[name]
    stretch = 1e-3
    sim.set_tendon_rest_length(name, lengths[name] - stretch)
    mujoco.mj_forward(sim.model, sim.data)
    jac = np.zeros((sim.model.ntendon, sim.model.nv))
    mujoco.mju_sparse2dense(jac, sim.data.ten_J, sim.model.ten_J_rownnz,
                            sim.model.ten_J_rowadr, sim.model.ten_J_colind)
    k = sim.model.tendon_stiffness[i]
    assert np.allclose(sim.data.qfrc_passive, -jac[i] * k * stretch, rtol=1e-9, atol=1e-9)
    assert math.isclose(sim.tendon_tensions()[name], k * stretch, rel_tol=1e-9)


def test_rest_lengths_by_cable_and_actuator(proto_solver):
    robot = proto_solver.model
    sim = HedraSim(robot)
    result = proto_solver.solve_shape(math.radians(30.0), 0.0)
    sim.set_rest_lengths(result.rest_lengths, result.actuator_rest_lengths)
    rest = sim.rest_lengths()
    for act in robot.actuators:
        assert rest[act.name] == pytest.approx(result.actuator_rest_lengths[act.name])
    for cable in robot.cables:
        if robot.passive[cable.index]:
            assert rest[cable.name] == pytest.approx(result.rest_lengths[cable.name])
    with pytest.raises(KeyError):
        sim.set_rest_lengths(actuator_rest_lengths={'nope': 0.1})
    with pytest.raises(ValueError):
        sim.set_tendon_rest_length('a0', -1.0)


def test_timestep_is_stable(sim):
    dt, omega = estimate_timestep(sim.model, sim.data)
    assert 0 < dt <= 1e-3
    assert dt * omega <= 1.0 + 1e-12  # half the explicit limit omega dt < 2
    # The stiffest cable on the lightest body bounds omega from below.
    stiff = max(c.stiffness for c in sim.robot.cables)
    assert omega >= math.sqrt(stiff / body_inertial(sim.robot, 1)[0])
