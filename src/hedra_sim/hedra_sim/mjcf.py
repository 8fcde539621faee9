"""
MuJoCo model of a HEDRA robot, generated from the IK's :class:`hedra_ik.model.RobotModel`.

The geometry, numbering, stiffnesses and loads all come from the ``RobotModel`` (the single
source of truth); this module only translates them to MJCF:

- body ``b0`` is welded to the world at ``hedra_base``; bodies ``b1 .. b{N-1}`` are free
  bodies whose frame is the spec's body frame (apex at the origin, top triangle at z = h);
- every node is a ``<site name="b{k}n{j}">``; bars are massless, contact-free capsules
  (for pictures only: the body is rigid);
- mass and inertia are exact: an explicit ``<inertial>`` from the spec's point masses
  (body mass / 4 at each node, plus payload / 3 at nodes 1, 2, 3 of body N-1);
- cables are tension-only spatial tendons: ``springlength="0 L0"`` (a dead band below the
  rest length, so ``f = K (l - l0)`` for ``l > l0`` and 0 otherwise) with ``stiffness K``;
- a clustered actuator is ONE tendon through its route's sites in order (frictionless via
  points, equal tension in every segment), stiffness ``K_a`` (segments in series) and rest
  length the clustered ``L0``; its route cables are not separate tendons;
- a passive cable and a single-cable actuator are one two-site tendon each;
- no contacts (``contype = conaffinity = 0`` and contacts disabled), gravity from the model.

Time step: the tendon springs are integrated explicitly (``implicitfast`` treats only the
velocity terms, i.e. the tendon damping, implicitly), so the step must resolve the highest
natural frequency.  :func:`estimate_timestep` linearises the taut network at a
configuration, ``K_q = sum_i K_i J_i^T J_i`` over the tendons (J the tendon Jacobian), takes
``omega_max^2 = max eig(M^-1 K_q)`` with MuJoCo's mass matrix and returns
``dt = safety * 2 / omega_max`` (symplectic Euler is stable for ``omega dt < 2``; default
safety 0.5, i.e. ``omega dt = 1``).  Damping: every tendon gets ``c_i = 2 zeta sqrt(K_i m)``
with ``m`` the lightest free body's mass (``zeta`` = ``damping_ratio``, default 0.5), and
:meth:`HedraSim.tune_body_damping` adds absolute body damping; damping does not move the
static equilibrium, it only makes the settle fast.
"""

import math

import mujoco
import numpy as np

from hedra_ik.kinematics import matrix_to_quat, quat_to_matrix, shape_configuration

DEFAULT_DAMPING_RATIO = 0.5
DEFAULT_SAFETY = 0.5
MAX_TIMESTEP = 1e-3


def _fmt(values):
    return ' '.join(f'{float(v):.17g}' for v in values)


def _wxyz(xyzw):
    x, y, z, w = xyzw
    return [w, x, y, z]


def _xyzw(wxyz):
    w, x, y, z = wxyz
    return [x, y, z, w]


def node_masses(robot, k):
    """Return the 4 point masses (kg) at the nodes of body ``k`` (body mass + payload)."""
    masses = np.full(4, robot.body_mass / 4.0)
    if k == robot.n_bodies - 1:
        masses[1:] += robot.payload_mass / 3.0
    return masses


def body_inertial(robot, k):
    """
    Return (mass, centre of mass (3,), inertia about the COM (3, 3)) of body ``k``.

    Exact for the spec's point masses at the 4 nodes, in the body frame.
    """
    masses = node_masses(robot, k)
    total = float(masses.sum())
    if total <= 0.0:
        raise ValueError(f'body b{k}: mass must be > 0 for a free body, got {total:g} kg')
    com = (masses[:, None] * robot.nodes_local).sum(axis=0) / total
    inertia = np.zeros((3, 3))
    for m, p in zip(masses, robot.nodes_local):
        d = p - com
        inertia += m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return total, com, inertia


def tendon_layout(robot):
    """
    Return the tendons of the physics model as ``[(name, sites, stiffness, cables)]``.

    One entry per passive cable (two sites) and one per actuator (its route's sites in
    order; the route's cables must chain end to start).

    :raises ValueError: when an actuator's route does not chain
    """
    layout = []
    actuated = set()
    for act in robot.actuators:
        cables = [robot.cables[i] for i in act.route_index]
        sites = [cables[0].a, cables[0].b]
        for prev, cab in zip(cables[:-1], cables[1:]):
            if tuple(cab.a) != tuple(prev.b):
                raise ValueError(f'actuator {act.name}: route cable {cab.name} does not start '
                                 f'where {prev.name} ends')
            sites.append(cab.b)
        layout.append((act.name, [f'b{b}n{n}' for b, n in sites], float(act.stiffness),
                       [c.name for c in cables]))
        actuated.update(c.name for c in cables)
    passive = [(c.name, [f'b{c.a[0]}n{c.a[1]}', f'b{c.b[0]}n{c.b[1]}'], float(c.stiffness),
                [c.name]) for c in robot.cables if c.name not in actuated]
    return passive + layout


def build_mjcf(robot, timestep=1e-4, damping_ratio=DEFAULT_DAMPING_RATIO,
               integrator='implicitfast', bar_radius=None):
    """
    Return the MJCF (XML string) of a robot.

    Bodies start in the reference configuration; rest lengths start at the reference
    lengths (zero tension) until set with :meth:`HedraSim.set_rest_lengths`.

    :param robot: :class:`hedra_ik.model.RobotModel`
    :param timestep: integration step, s (see :func:`estimate_timestep`)
    :param damping_ratio: tendon damping ``c = 2 zeta sqrt(K m_min)``
    :param integrator: MuJoCo integrator name
    :param bar_radius: radius of the (massless, contact-free) bar capsules, m
    """
    n = robot.n_bodies
    ref = shape_configuration(robot, 0.0, 0.0)
    bar_radius = bar_radius or 0.02 * robot.h
    masses = [body_inertial(robot, k)[0] for k in range(1, n)]
    m_min = min(masses)
    lines = [
        f'<mujoco model="hedra_{robot.name}">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{timestep:.9g}" integrator="{integrator}" '
        f'gravity="{_fmt(robot.gravity)}">',
        '    <flag contact="disable"/>',
        '  </option>',
        '  <default><geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>'
        '<site size="' + f'{1.5 * bar_radius:.6g}' + '" rgba="0.9 0.3 0.2 1"/></default>',
        '  <worldbody>',
    ]
    for k in range(n):
        pos = ref.positions[k]
        quat = _wxyz(matrix_to_quat(ref.rotations[k]))
        lines.append(f'    <body name="b{k}" pos="{_fmt(pos)}" quat="{_fmt(quat)}">')
        if k > 0:
            mass, com, inertia = body_inertial(robot, k)
            full = [inertia[0, 0], inertia[1, 1], inertia[2, 2],
                    inertia[0, 1], inertia[0, 2], inertia[1, 2]]
            lines.append(f'      <freejoint name="b{k}_free"/>')
            lines.append(f'      <inertial pos="{_fmt(com)}" mass="{mass:.17g}" '
                         f'fullinertia="{_fmt(full)}"/>')
        for j, p in enumerate(robot.nodes_local):
            lines.append(f'      <site name="b{k}n{j}" pos="{_fmt(p)}"/>')
        for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
            ends = list(robot.nodes_local[i]) + list(robot.nodes_local[j])
            lines.append(f'      <geom type="capsule" size="{bar_radius:.6g}" '
                         f'fromto="{_fmt(ends)}"/>')
        if k == n - 1:
            ee_quat = _wxyz(matrix_to_quat(robot.ee_orientation_local()))
            lines.append(f'      <site name="ee" pos="0 0 {robot.h:.17g}" '
                         f'quat="{_fmt(ee_quat)}" size="{2 * bar_radius:.6g}" '
                         'rgba="0.2 0.8 0.2 1"/>')
        lines.append('    </body>')
    lines.append('  </worldbody>')
    lines.append('  <tendon>')
    nodes = robot.node_positions(ref.rotations, ref.positions)
    for name, sites, stiffness, _ in tendon_layout(robot):
        idx = [4 * int(s[1:s.index('n')]) + int(s[s.index('n') + 1:]) for s in sites]
        length = sum(float(np.linalg.norm(nodes[a] - nodes[b]))
                     for a, b in zip(idx[:-1], idx[1:]))
        damping = 2.0 * damping_ratio * math.sqrt(stiffness * m_min)
        lines.append(f'    <spatial name="{name}" stiffness="{stiffness:.17g}" '
                     f'damping="{damping:.9g}" springlength="0 {length:.17g}" '
                     f'width="{0.5 * bar_radius:.6g}">')
        lines.extend(f'      <site site="{s}"/>' for s in sites)
        lines.append('    </spatial>')
    lines.append('  </tendon>')
    lines.append('</mujoco>')
    return '\n'.join(lines) + '\n'


def tendon_jacobian(model, data):
    """Return the dense tendon Jacobian (ntendon, nv) at the last ``mj_forward``."""
    jac = np.zeros((model.ntendon, model.nv))
    mujoco.mju_sparse2dense(jac, data.ten_J, model.ten_J_rownnz, model.ten_J_rowadr,
                            model.ten_J_colind)
    return jac


def estimate_timestep(model, data, safety=DEFAULT_SAFETY, max_step=MAX_TIMESTEP):
    """
    Return (dt, omega_max): a stable step for the taut tendon network at ``data.qpos``.

    ``K_q = sum_i K_i J_i^T J_i`` (every tendon counted taut, an upper bound), ``M`` from
    ``mj_fullM``; ``omega_max = sqrt(max eig(M^-1 K_q))``; ``dt = safety * 2 / omega_max``.
    """
    mujoco.mj_forward(model, data)
    nv = model.nv
    jac = tendon_jacobian(model, data)
    kq = (jac.T * model.tendon_stiffness) @ jac
    mass = np.zeros((nv, nv))
    mujoco.mj_fullM(model, data, mass)
    eig = np.linalg.eigvals(np.linalg.solve(mass, kq)).real
    omega = math.sqrt(max(float(eig.max()), 1e-12))
    return min(safety * 2.0 / omega, max_step), omega


class HedraSim:
    """A MuJoCo simulation of one robot, with the spec's names and frames."""

    def __init__(self, robot, timestep=None, damping_ratio=DEFAULT_DAMPING_RATIO,
                 integrator='implicitfast', safety=DEFAULT_SAFETY):
        """
        Build the MJCF from ``robot`` and compile it.

        :param robot: :class:`hedra_ik.model.RobotModel`
        :param timestep: integration step, s; None estimates it (:func:`estimate_timestep`)
        :param damping_ratio: tendon damping ratio (see the module docstring)
        :param integrator: MuJoCo integrator
        :param safety: fraction of the stability limit used when estimating the step
        """
        self.robot = robot
        self.n_bodies = robot.n_bodies
        self.layout = tendon_layout(robot)
        self.xml = build_mjcf(robot, timestep or 1e-4, damping_ratio, integrator)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.omega_max = None
        if timestep is None:
            timestep, self.omega_max = estimate_timestep(self.model, self.data, safety)
            self.model.opt.timestep = timestep
        self.timestep = float(self.model.opt.timestep)
        self.tendon_names = [t[0] for t in self.layout]
        self.tendon_id = {name: i for i, name in enumerate(self.tendon_names)}
        self.cable_tendon = {}
        for name, _, _, cables in self.layout:
            for cable in cables:
                self.cable_tendon[cable] = name
        self.clustered = {name for name, _, _, cables in self.layout if len(cables) > 1}
        self.body_id = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f'b{k}')
                        for k in range(self.n_bodies)]
        self.ee_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, 'ee')
        self._qadr = [None] + [int(self.model.jnt_qposadr[self.model.body_jntadr[b]])
                               for b in self.body_id[1:]]
        self._vadr = [None] + [int(self.model.jnt_dofadr[self.model.body_jntadr[b]])
                               for b in self.body_id[1:]]
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ rest lengths
    def rest_lengths(self):
        """Return the rest length of every tendon, ``{tendon name: m}``."""
        return {n: float(self.model.tendon_lengthspring[i, 1])
                for i, n in enumerate(self.tendon_names)}

    def set_tendon_rest_length(self, name, rest_length):
        """Set one tendon's rest length (a passive cable's or an actuator's), m."""
        if not rest_length > 0.0 or not math.isfinite(rest_length):
            raise ValueError(f'tendon {name}: rest length must be > 0, got {rest_length!r}')
        i = self.tendon_id[name]
        self.model.tendon_lengthspring[i, 0] = 0.0
        self.model.tendon_lengthspring[i, 1] = float(rest_length)

    def set_rest_lengths(self, cable_rest_lengths=None, actuator_rest_lengths=None):
        """
        Apply rest lengths: passive cables by cable name, actuators by actuator name.

        A single-cable actuator may be given either way (its rest length is its cable's);
        a clustered actuator only through ``actuator_rest_lengths`` (its route cables are
        not separate tendons, so their individual rest lengths are not used).

        Tendons not named keep their current rest length.

        :raises KeyError: for an unknown cable or actuator name
        :raises ValueError: for a rest length that is not a positive number
        """
        cable_rest_lengths = cable_rest_lengths or {}
        actuator_rest_lengths = actuator_rest_lengths or {}
        for name, value in cable_rest_lengths.items():
            tendon = self.cable_tendon[name]
            if tendon in self.clustered:
                continue
            self.set_tendon_rest_length(tendon, value)
        for name, value in actuator_rest_lengths.items():
            if name not in self.tendon_id:
                raise KeyError(f'unknown actuator {name!r}')
            self.set_tendon_rest_length(name, value)

    # ------------------------------------------------------------------ state
    def set_body_poses(self, positions, rotations):
        """
        Place the free bodies (spec frames) and zero every velocity.

        :param positions: (N, 3) body origins in hedra_base (body 0's is ignored)
        :param rotations: (N, 3, 3) body orientations
        """
        for k in range(1, self.n_bodies):
            adr = self._qadr[k]
            self.data.qpos[adr:adr + 3] = positions[k]
            self.data.qpos[adr + 3:adr + 7] = _wxyz(matrix_to_quat(rotations[k]))
        self.data.qvel[:] = 0.0
        self.data.time = 0.0
        mujoco.mj_forward(self.model, self.data)

    def set_body_poses_xyzw(self, poses):
        """Place the bodies from ``[{'position': [...], 'orientation_xyzw': [...]}]``."""
        positions = np.array([p['position'] for p in poses], dtype=float)
        rotations = np.array([quat_to_matrix(np.asarray(p['orientation_xyzw'], dtype=float)
                                             / np.linalg.norm(p['orientation_xyzw']))
                              for p in poses])
        self.set_body_poses(positions, rotations)

    def set_reference_pose(self):
        """Place the bodies in the reference (upright) configuration."""
        ref = shape_configuration(self.robot, 0.0, 0.0)
        self.set_body_poses(ref.positions, ref.rotations)

    def step(self, n=1):
        """Advance the physics by ``n`` steps."""
        mujoco.mj_step(self.model, self.data, nstep=int(n))

    def body_poses(self):
        """Return (positions (N, 3), rotations (N, 3, 3)) of every body's spec frame."""
        pos = np.array(self.data.xpos[self.body_id])
        rot = np.array(self.data.xmat[self.body_id]).reshape(-1, 3, 3)
        return pos, rot

    def ee_pose(self):
        """Return (position (3,), rotation (3, 3)) of the end-effector frame."""
        pos = np.array(self.data.site_xpos[self.ee_site])
        rot = np.array(self.data.site_xmat[self.ee_site]).reshape(3, 3)
        return pos, rot

    def ee_pose_xyzw(self):
        """Return (position list, quaternion ``[x, y, z, w]`` list) of the end-effector."""
        pos, rot = self.ee_pose()
        return [float(v) for v in pos], [float(v) for v in matrix_to_quat(rot)]

    def max_speeds(self):
        """Return (largest linear speed m/s, largest angular speed rad/s) of the bodies."""
        lin, ang = 0.0, 0.0
        for k in range(1, self.n_bodies):
            adr = self._vadr[k]
            lin = max(lin, float(np.linalg.norm(self.data.qvel[adr:adr + 3])))
            ang = max(ang, float(np.linalg.norm(self.data.qvel[adr + 3:adr + 6])))
        return lin, ang

    def stiffness_matrix(self, eps=1e-7):
        """
        Return the tangent stiffness (nv, nv) at the current state (finite differences).

        ``K = -d(qfrc_passive - qfrc_bias)/dq`` with velocities zero: the cables' elastic
        and geometric stiffness and gravity, as the physics sees them.
        """
        model, data = self.model, self.data
        nv = model.nv
        qpos0, qvel0 = data.qpos.copy(), data.qvel.copy()
        data.qvel[:] = 0.0
        kmat = np.zeros((nv, nv))
        for i in range(nv):
            forces = []
            for sign in (1.0, -1.0):
                data.qpos[:] = qpos0
                dq = np.zeros(nv)
                dq[i] = sign * eps
                mujoco.mj_integratePos(model, data.qpos, dq, 1.0)
                mujoco.mj_forward(model, data)
                forces.append(np.array(data.qfrc_passive - data.qfrc_bias))
            kmat[:, i] = -(forces[0] - forces[1]) / (2.0 * eps)
        data.qpos[:], data.qvel[:] = qpos0, qvel0
        mujoco.mj_forward(model, data)
        return 0.5 * (kmat + kmat.T)

    def natural_frequencies(self):
        """
        Return the undamped natural frequencies (rad/s, ascending) at the current state.

        Negative eigenvalues (an unstable state) are returned as negative numbers.
        """
        mass = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, mass)
        eig = np.sort(np.linalg.eigvals(np.linalg.solve(mass, self.stiffness_matrix())).real)
        return np.sign(eig) * np.sqrt(np.abs(eig))

    def set_body_damping(self, linear, angular):
        """
        Set absolute (world-frame) damping of every free body.

        :param linear: N-1 translational damping coefficients, N s/m
        :param angular: N-1 rotational damping coefficients, N m s/rad
        """
        for k in range(1, self.n_bodies):
            adr = self._vadr[k]
            self.model.dof_damping[adr:adr + 3] = linear[k - 1]
            self.model.dof_damping[adr + 3:adr + 6] = angular[k - 1]

    def tune_body_damping(self, zeta=1.0, omega=None):
        """
        Damp the free bodies so that the slowest mode gets a damping ratio near ``zeta``.

        Body k gets ``c = 2 zeta m_k omega`` and ``c_rot = 2 zeta I_k omega`` (I_k the
        mean principal inertia about its centre of mass), with ``omega`` the lowest natural
        frequency at the current state (set rest lengths and pose first).  This damping
        acts on absolute velocities, so it never moves a static equilibrium; it stands for
        the air and joint losses the cable model leaves out and makes settling fast.

        :return: the omega used, rad/s
        """
        if omega is None:
            freqs = self.natural_frequencies()
            positive = freqs[freqs > 1e-6]
            omega = float(positive[0]) if len(positive) else 1.0
        linear, angular = [], []
        for k in range(1, self.n_bodies):
            mass, _, inertia = body_inertial(self.robot, k)
            linear.append(2.0 * zeta * mass * omega)
            angular.append(2.0 * zeta * float(np.trace(inertia)) / 3.0 * omega)
        self.set_body_damping(linear, angular)
        return omega

    def tendon_lengths(self):
        """Return the current length of every tendon, ``{name: m}``."""
        return {n: float(self.data.ten_length[i]) for i, n in enumerate(self.tendon_names)}

    def tendon_tensions(self):
        """
        Return the spring tension of every tendon, ``{name: N}`` (0 when slack).

        The elastic part ``K (l - l0)+`` (the cable model), without the damping force.
        """
        stretch = np.maximum(self.data.ten_length - self.model.tendon_lengthspring[:, 1], 0.0)
        tension = self.model.tendon_stiffness * stretch
        return {n: float(tension[i]) for i, n in enumerate(self.tendon_names)}

    def cable_tensions(self):
        """Return the tension of every cable, ``{cable name: N}`` (a route shares its tendon's)."""
        tendon = self.tendon_tensions()
        return {cable: tendon[t] for cable, t in self.cable_tendon.items()}
