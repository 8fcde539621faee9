"""
The demo's pictures (matplotlib, Agg backend; plain Python, no rclpy).

- :func:`configuration_png`: a 3D wireframe of the robot as in the paper's figures: bars red,
  cables blue, darker for more tension; optionally the gripper's jaws and the object.
- :func:`trajectory_png`: the end-effector's ground-truth path against the goals.
- :func:`cables_png`: actuator rest lengths and tensions over time.
"""

import math

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection  # noqa: E402,F401
import numpy as np  # noqa: E402

BAR_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))


def nodes_from_bar_points(points, n_bodies):
    """
    Recover the 4N node positions from a bar LINE_LIST (per body, pairs in BAR_PAIRS order).

    :param points: (12 N, 3) segment end points
    :return: (4 N, 3) node positions
    """
    pts = np.asarray(points, dtype=float).reshape(n_bodies, 12, 3)
    nodes = np.empty((n_bodies, 4, 3))
    nodes[:, 0] = pts[:, 0]    # (0,1): start
    nodes[:, 1] = pts[:, 1]    # (0,1): end
    nodes[:, 2] = pts[:, 3]    # (0,2): end
    nodes[:, 3] = pts[:, 5]    # (0,3): end
    return nodes.reshape(-1, 3)


def configuration_png(path, nodes, cable_nodes, tensions, title, tension_scale=None,
                      gripper=None, goal=None, trail=None):
    """
    Draw one configuration.

    :param nodes: (4N, 3) node positions, m
    :param cable_nodes: (C, 2) node indices of each cable
    :param tensions: (C,) cable tensions, N (NaN: unknown, drawn grey)
    :param tension_scale: N of the darkest blue (default: the largest tension)
    :param gripper: optional dict ``ee`` (3,), ``axis`` (3,), ``aperture`` m,
        ``object_radius`` m (0: none)
    :param goal: optional goal end-effector position (3,), drawn as a green cross
    :param trail: optional (T, 3) end-effector path, drawn as a thin green line
    """
    nodes = np.asarray(nodes, dtype=float)
    tensions = np.asarray(tensions, dtype=float)
    n_bodies = len(nodes) // 4
    fig = plt.figure(figsize=(5.2, 6.0), dpi=90)
    ax = fig.add_subplot(projection='3d')
    finite = tensions[np.isfinite(tensions)]
    top = tension_scale or (float(finite.max()) if finite.size else 1.0) or 1.0
    cmap = plt.get_cmap('Blues')
    for (a, b), t in zip(cable_nodes, tensions):
        colour = cmap(0.3 + 0.7 * min(1.0, max(0.0, t / top))) if math.isfinite(t) \
            else (0.6, 0.6, 0.6, 1.0)
        seg = nodes[[a, b]]
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=colour, linewidth=1.0)
    for k in range(n_bodies):
        for i, j in BAR_PAIRS:
            seg = nodes[[4 * k + i, 4 * k + j]]
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color='#c0141c', linewidth=2.2)
    if gripper is not None:
        _draw_gripper(ax, gripper)
    if trail is not None and len(trail) > 1:
        trail = np.asarray(trail, dtype=float)
        ax.plot(trail[:, 0], trail[:, 1], trail[:, 2], color='#1a9a2a', linewidth=0.8)
    if goal is not None:
        ax.scatter([goal[0]], [goal[1]], [goal[2]], color='#1a9a2a', marker='x', s=60,
                   label='goal')
    span = max(np.ptp(nodes[:, 0]), np.ptp(nodes[:, 1]), np.ptp(nodes[:, 2])) / 2 + 0.02
    centre = (nodes.max(axis=0) + nodes.min(axis=0)) / 2
    ax.set_xlim(centre[0] - span, centre[0] + span)
    ax.set_ylim(centre[1] - span, centre[1] + span)
    ax.set_zlim(max(0.0, centre[2] - span) - 0.02, max(0.0, centre[2] - span) + 2 * span)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_zlabel('z (m)')
    ax.view_init(elev=12, azim=-60)
    ax.set_title(title, fontsize=9)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, top))
    fig.colorbar(sm, ax=ax, shrink=0.55, pad=0.1, label='cable tension (N)')
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _draw_gripper(ax, gripper):
    ee = np.asarray(gripper['ee'], dtype=float)
    axis = np.asarray(gripper['axis'], dtype=float)
    axis = axis / np.linalg.norm(axis)
    u = np.cross(axis, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 1e-6:
        u = np.cross(axis, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    reach = 0.07
    aperture = gripper['aperture']
    radius = gripper.get('object_radius', 0.0)
    centre = ee + axis * (reach - radius if radius else reach)
    for k in range(3):
        ang = 2 * math.pi * k / 3
        radial = math.cos(ang) * u + math.sin(ang) * v
        root = ee + radial * 0.031
        tip = ee + axis * reach + radial * aperture
        seg = np.array([root, tip])
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color='#444444', linewidth=2.0)
    if radius:
        a = np.linspace(0, 2 * math.pi, 40)
        for basis in ((u, v), (u, axis), (v, axis)):
            ring = centre + radius * (np.cos(a)[:, None] * basis[0]
                                      + np.sin(a)[:, None] * basis[1])
            ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color='#e08a00', linewidth=0.8)


def trajectory_png(path, times, positions, goals, phase_marks=()):
    """
    End-effector ground truth against the goals: x, y, z over time and the top view.

    :param times: (T,) s
    :param positions: (T, 3) ground-truth positions, m
    :param goals: list of (t_start, t_end, (3,) goal position)
    :param phase_marks: list of (t, label) drawn as vertical lines
    """
    times = np.asarray(times, dtype=float)
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    fig = plt.figure(figsize=(10, 5.2), dpi=90)
    grid = fig.add_gridspec(3, 2, width_ratios=(1.7, 1))
    for i, name in enumerate('xyz'):
        ax = fig.add_subplot(grid[i, 0])
        ax.plot(times, positions[:, i] * 1e3, color='#1f4e9c', linewidth=1.2,
                label='achieved (simulation)')
        for k, (t0, t1, goal) in enumerate(goals):
            ax.plot([t0, t1], [goal[i] * 1e3] * 2, color='#1a9a2a', linewidth=2.0,
                    label='goal' if k == 0 else None)
        for t, label in phase_marks:
            ax.axvline(t, color='#999999', linewidth=0.6)
            if i == 0:
                ax.text(t, ax.get_ylim()[1], ' ' + label, fontsize=6, va='top', rotation=90)
        ax.set_ylabel(f'{name} (mm)')
        if i == 0:
            ax.legend(fontsize=7, loc='lower right')
        if i == 2:
            ax.set_xlabel('time (s)')
    ax = fig.add_subplot(grid[:, 1])
    ax.plot(positions[:, 0] * 1e3, positions[:, 1] * 1e3, color='#1f4e9c', linewidth=1.0,
            label='achieved')
    g = np.array([goal for _, _, goal in goals]).reshape(-1, 3)
    if len(g):
        ax.scatter(g[:, 0] * 1e3, g[:, 1] * 1e3, color='#1a9a2a', marker='x', s=40,
                   label='goals', zorder=3)
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x (mm)')
    ax.set_ylabel('y (mm)')
    ax.set_title('top view', fontsize=9)
    ax.legend(fontsize=7)
    fig.suptitle('End-effector: ground truth of the simulation against the goals', fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def cables_png(path, times, names, lengths, tensions, kinds=None, phase_marks=()):
    """
    Actuator rest lengths (driver's encoder reading) and tensions (from current) over time.

    :param names: actuator names
    :param lengths: (T, A) m
    :param tensions: (T, A) N
    :param kinds: optional per-actuator label used for colours (e.g. saddle / rim)
    """
    times = np.asarray(times, dtype=float)
    lengths = np.asarray(lengths, dtype=float)
    tensions = np.asarray(tensions, dtype=float)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), dpi=90, sharex=True)
    palette = {'saddle': '#c0141c', 'rim': '#1f4e9c', 'gripper': '#e08a00'}
    seen = set()
    for i, name in enumerate(names):
        kind = kinds[i] if kinds else name
        colour = palette.get(kind)
        label = kind if kind not in seen else None
        seen.add(kind)
        ax1.plot(times, lengths[:, i] * 1e3, color=colour, linewidth=0.7, label=label)
        ax2.plot(times, tensions[:, i], color=colour, linewidth=0.7, label=label)
    for ax in (ax1, ax2):
        for t, label in phase_marks:
            ax.axvline(t, color='#999999', linewidth=0.6)
    for t, label in phase_marks:
        ax1.text(t, ax1.get_ylim()[1], ' ' + label, fontsize=6, va='top', rotation=90)
    ax1.set_ylabel('rest length (mm)')
    ax2.set_ylabel('tension from motor current (N)')
    ax2.set_xlabel('time (s)')
    ax1.legend(fontsize=7, loc='upper right')
    ax1.set_title('Actuators: rest length (encoders) and tension (current) over time',
                  fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
